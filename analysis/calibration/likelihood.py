"""The likelihood: the model evaluated for many parameter sets at once on the subsampled
pixels, the linear and perceptual Gaussian terms, and the posterior."""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace

import numpy as np

from .. import perception
from . import settings as S
from .datasets import Dataset
from .parameters import Space


def subsample(mask: np.ndarray, max_pixels: int | None, rng: np.random.Generator) -> np.ndarray:
    """Flat indices of at most ``max_pixels`` valid pixels, one per stratum (jittered)."""
    idx = np.flatnonzero(mask.ravel())
    n = idx.size
    if max_pixels is None or n <= max_pixels:
        return idx
    edges = (np.arange(max_pixels + 1) * n) // max_pixels  # integer strata, each >= 1 pixel wide
    pick = edges[:-1] + (rng.random(max_pixels) * np.diff(edges)).astype(np.int64)
    return idx[pick]


def flat_geometry(geo, flat: np.ndarray | None = None):
    """The Geometry with every per-pixel field flattened to (n, ...): the pixels ``flat``
    (indices into the raster order) or all of them."""
    shape = np.shape(geo.sin_phi)
    changes = {}
    for f in fields(geo):
        value = getattr(geo, f.name)
        if isinstance(value, np.ndarray) and value.shape[:len(shape)] == shape:
            value = value.reshape((-1,) + value.shape[len(shape):])
            changes[f.name] = value if flat is None else value[flat]
    return replace(geo, **changes)


@dataclass(frozen=True)
class Batch:
    """Model parameters of a batch of walkers, shaped to broadcast against (n_pixels, 3)."""
    mfp: np.ndarray  #: (n_w, 1, 3)
    delta: np.ndarray  #: (n_w, 1, 1)
    n0: np.ndarray  #: (n_w, 1, 3)
    a: np.ndarray  #: (n_w, 1, 1)


class BatchModel:
    """:func:`analysis.model.radiance` and :func:`~analysis.model.display` for many walkers at once.

    The per-pixel path geometry (:func:`analysis.model.haze_segment`) depends on the
    geometry only and is computed once; the model's own :data:`~analysis.model.METHODS`
    evaluate the terms with the walkers on a leading axis. Same formulas as the
    model's image functions (``tests/test_calibrate.py`` checks they agree).
    """

    def __init__(self, geo, method: str, model):
        self.method = model.METHODS[method]
        self.model = model
        self.geo = flat_geometry(geo)
        self.seg = model.ray_segments(self.geo)

    def images(self, p: Batch, linear: bool, perceptual: bool):
        """(radiance, display) of shape (n_w, n_pixels, 3) each (None where not asked)."""
        m, model = self.method, self.model
        direct = model.direct_radiance(self.geo, p)
        lin = model.compose(m, self.seg, direct, p, m.stray_term) if linear else None
        disp = model.compose(m, self.seg, direct, p, m.display_term) if perceptual else None
        return lin, disp


class Term:
    """The selected data of one dataset and its log-likelihood for a batch of walkers.

    A grey dataset (:attr:`Dataset.is_grey`) keeps one channel: its three channels are
    one observation (same mean, same noise), so the linear term compares the model's
    channel mean (the value of every channel in a grey fit) with channel 0, and the
    perceptual term compares L* only (a* = b* = 0 in the reference under a grey white,
    no independent information). Coloured datasets keep all three channels (linear)
    and all three CIELAB components (perceptual), with a diagonal noise covariance.
    """

    def __init__(self, ds: Dataset, flat: np.ndarray, space: Space, method: str, model):
        self.ds = ds
        h, w = ds.radiance.shape[:2]
        self.grey = ds.is_grey
        self.channels = 1 if self.grey else 3
        m = ds.radiance.reshape(-1, 3)[flat]
        floor = (S.CAL_VAR_FLOOR_REL * max(float(np.mean(np.abs(ds.radiance))), 1e-300)) ** 2
        v = ds.variance.reshape(-1, 3)[flat] + floor
        self.m, self.v = m[:, :self.channels], v[:, :self.channels]
        #: the scene's perceptual frame, fixed by the scene (never by a fit parameter)
        self.white = perception.scene_white(ds.params)
        self.s_idx = space.index[f"s[{space.lin_groups[ds.key]}]"] if ds.linear else None
        self.t_idx = space.index[f"t[{space.perc_groups[ds.key]}]"] if ds.perceptual else None
        if ds.perceptual:
            self.lab_ref = perception.reference_lab(m, self.white)[:, :self.channels]
        if ds.is_probe:
            self.dz = np.repeat(ds.depths, w)[flat][:, None]
        else:
            self.batch_model = BatchModel(flat_geometry(ds.geometry, flat), method, model)
        self.space = space
        self.flat = flat
        self.n_values = self.m.size * (int(ds.linear) + int(ds.perceptual))
        #: tempering factor of each kind's log-likelihood (:mod:`.correlation`): n_eff / n_used,
        #: 1 for independent pixels
        self.weights = {"linear": 1.0, "perceptual": 1.0}

    def _one_channel(self, x):
        return x.mean(axis=2, keepdims=True) if self.grey else x

    def residuals(self, theta: np.ndarray) -> dict:
        """Residuals and their likelihood variances for walkers ``theta`` (n, K).

        ``{"linear": (model - m, var), "perceptual": (Lab_model - Lab_ref, var)}``, each
        array (n, n_pixels, channels) (perceptual variance (n, 1, 1)); a kind the dataset
        does not use is absent. ``channels`` is 1 for a grey dataset.
        """
        sp = self.space
        nat = sp.natural(theta)
        p = Batch(mfp=nat[:, sp.mfp_idx][:, None, :], delta=nat[:, [sp.index["delta"]]][:, None, :],
                   n0=nat[:, sp.n0_idx][:, None, :], a=nat[:, [sp.index["a"]]][:, None, :])
        out = {}
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if self.ds.is_probe:
                lin, disp = p.n0 * np.exp(-p.delta * self.dz[None]), None  # eq. (6)
            else:
                lin, disp = self.batch_model.images(p, self.ds.linear, self.ds.perceptual)
            if lin is not None:
                lin = self._one_channel(lin)
                var = self.v[None] + (nat[:, self.s_idx][:, None, None] * lin) ** 2
                out["linear"] = (lin - self.m[None], var)
            if disp is not None:
                # one display model: the radiance the model's display shows, in the scene
                # white's CIELAB, as the reference m / W (precomputed)
                lab_m = perception.shown_lab(disp, self.white)[..., :self.channels]
                var = S.CAL_PERCEPTUAL_SIGMA_DE**2 + nat[:, self.t_idx][:, None, None] ** 2
                out["perceptual"] = (perception.lab_residual(lab_m, self.lab_ref[None], 1.0), var)
        return out

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Log-likelihood of walkers ``theta`` (n, K) -> (n,)."""
        out = np.zeros(len(theta))
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for kind, (res, var) in self.residuals(theta).items():
                w = self.weights[kind]
                if var.shape[1:] == (1, 1):  # one variance per walker (perceptual)
                    var = var[:, 0, 0]
                    out += -0.5 * w * (np.sum(res**2, axis=(1, 2)) / var + res[0].size * np.log(2 * np.pi * var))
                else:
                    out += -0.5 * w * np.sum(res**2 / var + np.log(2 * np.pi * var), axis=(1, 2))
        return np.where(np.isfinite(out), out, -np.inf)

    def standardized_fields(self, theta: np.ndarray) -> dict:
        """``{kind: (H, W, channels)}``: the residual / sqrt(variance) of one parameter set
        ``theta`` (K,) on the image grid, NaN at pixels this term does not use."""
        h, w = self.ds.radiance.shape[:2]
        out = {}
        for kind, (res, var) in self.residuals(np.atleast_2d(theta)[:1]).items():
            z = res[0] / np.sqrt(np.broadcast_to(var[0], res[0].shape))
            grid = np.full((h * w, z.shape[1]), np.nan)
            grid[self.flat] = z
            out[kind] = grid.reshape(h, w, z.shape[1])
        return out


class Posterior:
    """Vectorised log-posterior over the free parameters, others held fixed."""
    def __init__(self, terms, space: Space, fixed: dict[str, float]):
        self.terms, self.space = terms, space
        self.set_fixed(fixed)
        self.n_evals = 0
        self.eval_time = 0.0

    def set_fixed(self, fixed: dict[str, float]):
        self.fixed = dict(fixed)
        self.free = [i for i, n in enumerate(self.space.names) if n not in self.fixed]
        self.base = self.space.reference_theta()
        for n, t in self.fixed.items():
            self.base[self.space.index[n]] = t

    def full(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        theta = np.repeat(self.base[None], len(x), axis=0)
        theta[:, self.free] = x
        return theta

    def loglike(self, x: np.ndarray) -> np.ndarray:
        theta = self.full(x)
        t0 = time.perf_counter()
        out = sum(term(theta) for term in self.terms)
        self.eval_time += time.perf_counter() - t0
        self.n_evals += len(theta)
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        lo, hi = self.space.lo[self.free], self.space.hi[self.free]
        inside = np.all((x > lo) & (x < hi), axis=1)
        out = np.full(len(x), -np.inf)
        if inside.any():
            out[inside] = self.loglike(x[inside])
        return out
