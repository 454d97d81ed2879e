"""Variants of the model that reproduce the paper's printed slips, for the report's
evidence (they are not methods a user should pick). docs/PHYSICS.md lists the slips."""

from __future__ import annotations

import numpy as np

from . import model as M


class PrintedSign(M.Paper):
    """(8) with the paper's printed sign, ``dz = (h - alt) + d sin(phi)``: looking up
    would take the sample point deeper into the layer."""

    name = "paper, printed sign"

    def log_stray_ratio(self, seg, p):
        dz = seg.dz0 + seg.sin_phi * np.minimum(p.mfp, seg.length)
        return -p.delta * np.clip(dz, 0, None)


class Unweighted(M.Exact):
    """(7) as printed, without the ``1/lambda`` weight: the integral has units of
    length, so the stray term comes out ``lambda`` (in metres) times too large."""

    name = "exact, no 1/lambda weight"

    def stray_term(self, seg, p, t):
        return p.mfp * super().stray_term(seg, p, t)


VARIANTS = {v.name: v for v in (PrintedSign(), Unweighted())}
