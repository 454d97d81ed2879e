"""The parameter space: lambda, delta, N0, a and the discrepancy scales, their priors,
transforms to the sampled coordinates, and their physical reference values."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import constants as C, perception
from ..model import HazeParams, diffusion_sigma_tr
from . import settings as S
from .datasets import CHANNELS


@dataclass(frozen=True)
class Param:
    name: str
    log: bool  #: sampled as log(value): log-uniform prior
    lo: float  #: prior bounds in natural units
    hi: float
    ref: float  #: physical reference value (start, and value when fixed)

    @property
    def bounds(self) -> tuple[float, float]:
        return (math.log(self.lo), math.log(self.hi)) if self.log else (self.lo, self.hi)

    @property
    def prior_sd(self) -> float:
        lo, hi = self.bounds
        return (hi - lo) / math.sqrt(12.0)

    def to_theta(self, value: float) -> float:
        lo, hi = self.bounds
        t = math.log(value) if self.log else float(value)
        return float(np.clip(t, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)))

    def to_value(self, theta):
        return np.exp(theta) if self.log else theta


def as_channels(value) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()


def sigma_tr(mfp, albedo, g: float) -> np.ndarray:
    """Diffusion decay constant of a scene with mean free path ``mfp`` [m] and albedo (per channel) [1/m]."""
    return diffusion_sigma_tr(1.0 / np.asarray(mfp, dtype=np.float64), albedo, g)


def scene_mfp(params: dict) -> np.ndarray:
    return as_channels(params.get("mfp", C.MEAN_FREE_PATH_M))


def reference_delta(params: dict) -> float:
    """sigma_tr of the scene (channel mean), or 1/h where it vanishes (albedo 1)."""
    st = float(np.mean(sigma_tr(scene_mfp(params), as_channels(params.get("albedo", C.ALBEDO)),
                                float(params.get("g", C.HG_G)))))
    h = float(params.get("h", C.LAYER_TOP_M))
    return float(np.clip(st if st > 0 else 1.0 / h, *S.CAL_DELTA_PRIOR_PER_M))


def reference_n0(params: dict) -> np.ndarray:
    """The one reference N0 of the calibration (start value, value when fixed): the scene
    white ``W`` (:func:`analysis.perception.scene_white`), per channel."""
    return perception.scene_white(params)


class Space:
    """Names, priors and layout of the parameter vector of one fit.

    ``grey``: one shared ``n0`` (and, with ``per_channel_mfp`` false, one ``mfp``) for a
    fit of grey datasets; else ``n0_r, n0_g, n0_b``.
    """

    def __init__(self, datasets, per_channel_mfp: bool, lin_groups: dict, perc_groups: dict, grey: bool = False):
        p0 = datasets[0].params
        mfp_ref = scene_mfp(p0)
        n0_ref = reference_n0(p0)
        ps = []
        if per_channel_mfp:
            ps += [Param(f"mfp_{c}", True, *S.CAL_MFP_PRIOR_M, mfp_ref[i]) for i, c in enumerate(CHANNELS)]
        else:
            ps.append(Param("mfp", True, *S.CAL_MFP_PRIOR_M, float(mfp_ref.mean())))
        ps.append(Param("delta", True, *S.CAL_DELTA_PRIOR_PER_M, reference_delta(p0)))
        if grey:
            ps.append(Param("n0", True, *S.CAL_N0_PRIOR, float(n0_ref.mean())))
        else:
            ps += [Param(f"n0_{c}", True, *S.CAL_N0_PRIOR, n0_ref[i]) for i, c in enumerate(CHANNELS)]
        ps.append(Param("a", False, *S.CAL_A_PRIOR, C.SIMULATOR_A))
        self.lin_groups = lin_groups  #: dataset key -> group name (one s per group)
        self.perc_groups = perc_groups
        for g in dict.fromkeys(lin_groups.values()):
            ps.append(Param(f"s[{g}]", True, *S.CAL_DISCREPANCY_PRIOR, 0.05))
        for g in dict.fromkeys(perc_groups.values()):
            ps.append(Param(f"t[{g}]", True, *S.CAL_PERCEPTUAL_DISCREPANCY_PRIOR_DE, 2.0))
        self.params = ps
        self.names = [p.name for p in ps]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.mfp_idx = [self.index[f"mfp_{c}"] for c in CHANNELS] if per_channel_mfp else [self.index["mfp"]] * 3
        self.n0_idx = [self.index["n0"]] * 3 if grey else [self.index[f"n0_{c}"] for c in CHANNELS]
        self.grey = grey
        lo, hi = np.array([p.bounds for p in ps]).T
        self.lo, self.hi = lo, hi
        self.physical = [n for n in self.names if not n.startswith(("s[", "t["))]

    def reference_theta(self) -> np.ndarray:
        return np.array([p.to_theta(p.ref) for p in self.params])

    def natural(self, theta: np.ndarray) -> np.ndarray:
        """theta (..., K) -> natural units (..., K)."""
        out = np.array(theta, dtype=np.float64, copy=True)
        logs = [p.log for p in self.params]
        out[..., logs] = np.exp(out[..., logs])
        return out

    def haze_params(self, theta_row: np.ndarray):
        nat = self.natural(theta_row)
        return HazeParams(mfp=nat[self.mfp_idx], delta=float(nat[self.index["delta"]]),
                          n0=nat[self.n0_idx], a=float(nat[self.index["a"]]))
