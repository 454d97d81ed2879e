"""Variants of the model that reproduce the paper's printed slips, for the report's
evidence (they are not methods a user should pick). docs/PHYSICS.md lists the slips."""

from __future__ import annotations

import types

import numpy as np
from scipy import stats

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

#: The model module with the slip variants added to its METHODS, for the calibration's
#: point fit (:func:`analysis.calibration.fit.map_fit` takes a ``model``): every other
#: attribute is :mod:`analysis.model`'s own.
MODEL_WITH_VARIANTS = types.SimpleNamespace(**{k: getattr(M, k) for k in dir(M) if not k.startswith("__")})
MODEL_WITH_VARIANTS.METHODS = {**M.METHODS, **VARIANTS}


def sign_test(worse: int, n: int) -> dict:
    """One-sided exact sign test of "the printed form is worse" over ``n`` scenes of which
    ``worse`` are: H0 each scene is worse with probability 1/2, independently;
    ``p_worse = P(K >= worse)``, ``p_better = P(K <= worse)`` for K ~ Binomial(n, 1/2).
    Ties count against the alternative (they are left in ``n``). With n scenes the
    smallest attainable p is ``2**-n`` (0.0625 for 4)."""
    if n == 0:
        return {"test": "sign test", "n": 0, "worse": 0, "p_worse": float("nan"), "p_better": float("nan"),
                "p_min": float("nan")}
    return {"test": "exact sign test, one-sided (binomial, p = 1/2)", "n": int(n), "worse": int(worse),
            "p_worse": float(stats.binomtest(worse, n, 0.5, alternative="greater").pvalue),
            "p_better": float(stats.binomtest(worse, n, 0.5, alternative="less").pvalue),
            "p_min": float(0.5**n)}
