"""Bayesian calibration of the paper's model with emcee: lambda, delta, N0, a.

Data and likelihood
-------------------
A :class:`Dataset` is one scene: a reference image (mean radiance ``m`` and the
variance ``v`` of that mean, per pixel and channel) with its per-pixel
:class:`~analysis.model.Geometry`, or a light-profile probe (rows = depths ``dz`` below
the layer top). The log-likelihood is a sum of independent Gaussian terms:

* linear radiance, per pixel and channel, with variance
  ``v + (s * model)^2 + (CAL_VAR_FLOOR_REL * mean(m))^2``: the Monte Carlo variance
  plus a relative model-discrepancy scale ``s`` (a free parameter per scene). Image
  pixels are compared with :func:`analysis.model.radiance`, probe rows with eq. (6)
  ``N(dz) = N0 exp(-delta dz)``. This pins lambda, delta and N0.
* perceptual, for image scenes: the CIELAB difference vector between the model's
  Weber-Fechner display (eqs. 9/10, :func:`analysis.model.display`) and the reference,
  Gaussian per component with variance ``CAL_PERCEPTUAL_SIGMA_DE^2 + t^2`` (stated
  scale: one CIELAB unit, plus a free perceptual discrepancy ``t``). One frame per
  scene (:mod:`analysis.perception`): the scene white
  ``W = (E_sun sin(sun_elevation) + pi L_sky) / pi`` per channel
  (:func:`analysis.perception.scene_white`, the radiance of a white Lambertian
  surface under the scene's sun and sky above the layer), fixed by the scene and
  never by a fit parameter. The reference is ``Lab(m / W)``; the model display (in
  radiance units) is ``v = display / W``, decoded as ``L* = 100 v``. The fitted N0
  enters the display as the model's light at the layer top, never the frame (a frame
  that followed N0 let a fit move the white instead of matching the image). a enters
  only as ``a * delta``: this data pins a once the linear data pin delta.

A dataset with both kinds selected (the default for renders) puts the same reference
pixels into both terms. The perceptual scale is a stated tolerance, not the
reference's noise, so this term is a second, perceptual criterion on the same data,
not independent information.

Channels. A dataset whose three channels are copies of one (mean and variance equal
to ``CAL_GREY_RTOL``, :attr:`Dataset.is_grey`: a grey scene, whose renders carry the
same noise in R, G and B) is ONE observation per pixel, not three: the linear term
uses one channel (the model's channel mean, which in a grey fit is every channel),
the perceptual term L* only (a* = b* = 0 under a grey white). Counting three would
make the posterior sqrt(3) too narrow. A fit of grey datasets only is a grey fit:
one shared ``n0`` and one ``mfp`` (``map`` still reports ``n0`` and ``mfp`` as three
equal numbers). Coloured datasets keep three channels and three CIELAB components
per pixel with a diagonal noise covariance: the renders carry one variance per
channel and no cross-channel covariance. The channels of one path sampler share
their paths, so their errors are correlated; where that correlation is strong a
coloured posterior is too narrow (up to sqrt(3), as in the grey case). This is
not corrected here.

Reference N0. One definition: the scene white ``W`` above, per channel; it is the
start value of N0 and its value when the fit fixes it. N0 itself stays a free
parameter (the model's mean light at the layer top); the result reports
``n0_over_white`` = fitted N0 / W per channel, the number that transfers to other
lighting. (The probe's shallowest depth measures the mean radiance, fluence / 4 pi,
which is a different quantity.)

Priors (:mod:`hazestudy.constants`, ``CAL_*``): log-uniform lambda, delta, N0, s, t;
uniform a in [0, 1]. Sampling is in ``log`` of the log-uniform parameters.

Parameters the data cannot constrain are detected and fixed (``fixed: true`` with a
note), never silently fitted: (i) structurally (a probe says nothing about lambda or
a; an image in which no pixel enters the haze says nothing about lambda, delta, a;
perceptual data without linear data leave ``a * delta`` only, so delta is fixed at
its physical reference ``sigma_tr``); (ii) from the Fisher information at the MAP:
a parameter whose Laplace posterior sd (prior precision added) exceeds
``CAL_UNCONSTRAINED_RATIO`` of its prior sd is fixed at its reference value. A ratio
in ``physical`` of a parameter the fit fixed is None (``not_measured`` says why).
Every fitted parameter (discrepancy scales included) whose median lies within
``CAL_PRIOR_BOUND_FRACTION`` of a prior bound is flagged ``at_prior_bound``; pairs of
fitted parameters with posterior ``|rho| > CAL_DEGENERATE_RHO`` are listed in
``degenerate`` and both carry ``degenerate_with``.

Pixel subsampling (the only reduction of the data): at most ``max_pixels`` valid
pixels per scene, one per stratum of ``n_valid / max_pixels`` consecutive valid pixels
in raster order, jittered within the stratum by the calibration's seeded generator.
Each pixel keeps its own variance, so the posterior stays unbiased and only widens;
``tests/test_calibrate.py`` checks that full and subsampled medians agree.

Sampling: MAP by scipy.optimize (Powell with the prior box as a barrier, then
L-BFGS-B; :func:`_find_map`) from physical start values (N0 = W, delta = sigma_tr);
walkers started around it with the Laplace covariance; emcee ``EnsembleSampler``
with ``vectorize=True`` (the model is evaluated for each walker, each image at once);
its random state seeded explicitly from ``seed`` (recorded). Burn-in is discarded;
the chain runs until it is ``CAL_N_TAU`` integrated autocorrelation times long
(``get_autocorr_time(tol=CAL_N_TAU)``) or ``max_steps``, else ``converged: false``
and a warning.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import emcee
import numpy as np
from scipy import optimize

from hazestudy import constants as C
from . import perception

CHANNELS = ("r", "g", "b")
#: Scene parameters that must agree for a joint fit (shared lambda, delta, N0, a).
JOINT_SHARED_KEYS = ("h", "mfp", "albedo", "g", "sun_elevation", "sun_azimuth", "sun_irradiance",
                     "sky_radiance", "ground_albedo", "profile", "scale_height", "edge_width")
#: Order in which unconstrained physical parameters are fixed (one at a time).
FIX_PRIORITY = ("delta", "mfp", "mfp_r", "mfp_g", "mfp_b", "n0", "n0_r", "n0_g", "n0_b", "a")
#: Quantiles reported for every parameter [percent].
QUANTILES = {"p2.5": 2.5, "p16": 16.0, "median": 50.0, "p84": 84.0, "p97.5": 97.5}


# ============================================================ errors


class CalibrationInputError(ValueError):
    """Bad calibration input; ``.data`` holds what was wrong."""

    def __init__(self, message: str, **data):
        super().__init__(message)
        self.data = data


class MissingRenderError(CalibrationInputError):
    """A render file named for calibration does not exist or is unreadable."""


class MixedScenesError(CalibrationInputError):
    """Renders of different scenes (kind or parameters) under one key."""


class BadPixelsError(CalibrationInputError):
    """NaN/inf means, or negative/NaN variances."""


class ShapeMismatchError(CalibrationInputError):
    """Images, variances, geometry or depths of inconsistent shapes."""


# ============================================================ data


@dataclass(frozen=True)
class Dataset:
    """One scene's reference data (see the module docstring)."""

    key: str
    kind: str
    params: dict
    radiance: np.ndarray  #: (H, W, 3) mean radiance
    variance: np.ndarray  #: (H, W, 3) variance of that mean
    geometry: object = None  #: analysis.model.Geometry (images), None for probes
    depths: np.ndarray | None = None  #: (H,) depth below the layer top [m] (probes)
    inputs: tuple = ()
    linear: bool = True  #: use the linear radiance
    perceptual: bool = True  #: use the perceptual comparison (images only)
    valid: np.ndarray | None = field(default=None, repr=False)  #: (H, W) bool pixels to use

    def __post_init__(self):
        m = np.asarray(self.radiance, dtype=np.float64)
        v = np.asarray(self.variance, dtype=np.float64)
        object.__setattr__(self, "radiance", m)
        object.__setattr__(self, "variance", v)
        if m.ndim != 3 or m.shape[2] != 3 or v.shape != m.shape:
            raise ShapeMismatchError(f"{self.key}: radiance {m.shape} and variance {v.shape} must both be (H, W, 3)",
                                     key=self.key, radiance_shape=m.shape, variance_shape=v.shape)
        bad = ~np.isfinite(m) | ~np.isfinite(v) | (v < 0)
        if bad.any():
            where = np.argwhere(bad.any(axis=2))
            raise BadPixelsError(f"{self.key}: {len(where)} pixels with NaN/inf radiance or invalid variance "
                                 f"(first at row, col {tuple(where[0])})", key=self.key, pixels=where.tolist())
        if self.depths is not None:
            d = np.asarray(self.depths, dtype=np.float64).ravel()
            object.__setattr__(self, "depths", d)
            if d.shape != (m.shape[0],):
                raise ShapeMismatchError(f"{self.key}: {d.size} probe depths for {m.shape[0]} image rows",
                                         key=self.key, depths=d.tolist(), rows=m.shape[0])
            object.__setattr__(self, "perceptual", False)
        elif self.geometry is None:
            raise CalibrationInputError(f"{self.key}: an image dataset needs its geometry", key=self.key)
        else:
            g = np.shape(self.geometry.sin_phi)
            if g != m.shape[:2]:
                raise ShapeMismatchError(f"{self.key}: geometry {g} does not match the image {m.shape[:2]}",
                                         key=self.key, geometry_shape=g, image_shape=m.shape[:2])
        if not (self.linear or self.perceptual):
            raise CalibrationInputError(f"{self.key}: no data kind selected", key=self.key)

    @property
    def is_probe(self) -> bool:
        return self.depths is not None

    @property
    def is_grey(self) -> bool:
        """True when the three channels are copies of one (mean and variance equal to
        ``CAL_GREY_RTOL``): a grey scene, whose channels are one observation, not three."""
        return _channels_equal(self.radiance) and _channels_equal(self.variance)

    def valid_mask(self) -> np.ndarray:
        """Pixels to use: not flagged mixed by the geometry, and ``valid`` if given."""
        mask = np.ones(self.radiance.shape[:2], dtype=bool)
        if self.valid is not None:
            mask &= np.asarray(self.valid, dtype=bool)
        mixed = getattr(self.geometry, "mixed", None)
        if mixed is not None:
            mask &= ~np.asarray(mixed, dtype=bool)
        return mask

    def enters_haze(self) -> bool:
        """True when some pixel's ray reaches below the layer top (else no stray light)."""
        if self.is_probe:
            return True
        geo = self.geometry
        if geo.eye_z < geo.layer_top:
            return True
        sky = np.asarray(geo.sky, dtype=bool)
        with np.errstate(invalid="ignore"):
            below = np.asarray(geo.surface_z) < geo.layer_top
        return bool(np.any(~sky & below & self.valid_mask()))


def _channels_equal(x: np.ndarray) -> bool:
    """Whether every channel of ``x`` (..., 3) equals the first to ``CAL_GREY_RTOL`` (relative)."""
    ref = x[..., :1]
    tol = C.CAL_GREY_RTOL * np.maximum(np.abs(x), np.abs(ref))
    return bool(np.all(np.abs(x - ref) <= tol))


def combine_renders(items: list[tuple[dict, dict, str]], key: str):
    """Combine several renders ``(layers, meta, path)`` of one scene into one mean/variance.

    Weights are the sample counts ``spp * passes``; the variance of the weighted mean
    is ``sum(w_i^2 v_i) / (sum w_i)^2``. Raises :class:`MixedScenesError` when the
    scene kinds or parameters differ, :class:`ShapeMismatchError` on shapes.
    """
    if not items:
        raise MissingRenderError(f"{key}: no renders given", key=key)
    kinds = {meta.get("scene") for _, meta, _ in items}
    params0 = items[0][1].get("params", {})
    if len(kinds) > 1:
        raise MixedScenesError(f"{key}: renders of different scenes {sorted(map(str, kinds))} under one key",
                               key=key, kinds=sorted(map(str, kinds)), inputs=[p for _, _, p in items])
    for _, meta, path in items[1:]:
        diff = sorted(k for k in set(params0) | set(meta.get("params", {}))
                      if params0.get(k) != meta.get("params", {}).get(k))
        if diff:
            raise MixedScenesError(f"{key}: {path} differs from {items[0][2]} in scene parameters {diff}",
                                   key=key, differing=diff, inputs=[p for _, _, p in items])
    means, variances, weights = [], [], []
    for layers, meta, path in items:
        if "" not in layers or "var" not in layers:
            raise CalibrationInputError(f"{path}: needs layers '' (mean) and 'var'", key=key, path=path)
        if layers[""].shape != items[0][0][""].shape:
            raise ShapeMismatchError(f"{key}: {path} has shape {layers[''].shape}, "
                                     f"{items[0][2]} {items[0][0][''].shape}", key=key)
        means.append(layers[""])
        variances.append(layers["var"])
        weights.append(float(meta.get("spp", 1)) * float(meta.get("passes", 1)))
    w = np.asarray(weights) / np.sum(weights)
    mean = np.tensordot(w, np.stack(means), axes=1)
    var = np.tensordot(w**2, np.stack(variances), axes=1)
    return mean, var, items[0][1]


# ============================================================ parameters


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


def _per_channel(value) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (3,)).copy()


def sigma_tr(mfp, albedo, g: float) -> np.ndarray:
    """Diffusion decay constant of a scene with mean free path ``mfp`` [m] and albedo (per channel) [1/m]."""
    from .model import diffusion_sigma_tr

    return diffusion_sigma_tr(1.0 / np.asarray(mfp, dtype=np.float64), albedo, g)


def _scene_mfp(params: dict) -> np.ndarray:
    return _per_channel(params.get("mfp", C.MEAN_FREE_PATH_M))


def _reference_delta(params: dict) -> float:
    """sigma_tr of the scene (channel mean), or 1/h where it vanishes (albedo 1)."""
    st = float(np.mean(sigma_tr(_scene_mfp(params), _per_channel(params.get("albedo", C.ALBEDO)),
                                float(params.get("g", C.HG_G)))))
    h = float(params.get("h", C.LAYER_TOP_M))
    return float(np.clip(st if st > 0 else 1.0 / h, *C.CAL_DELTA_PRIOR_PER_M))


def _reference_n0(params: dict) -> np.ndarray:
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
        mfp_ref = _scene_mfp(p0)
        n0_ref = _reference_n0(p0)
        ps = []
        if per_channel_mfp:
            ps += [Param(f"mfp_{c}", True, *C.CAL_MFP_PRIOR_M, mfp_ref[i]) for i, c in enumerate(CHANNELS)]
        else:
            ps.append(Param("mfp", True, *C.CAL_MFP_PRIOR_M, float(mfp_ref.mean())))
        ps.append(Param("delta", True, *C.CAL_DELTA_PRIOR_PER_M, _reference_delta(p0)))
        if grey:
            ps.append(Param("n0", True, *C.CAL_N0_PRIOR, float(n0_ref.mean())))
        else:
            ps += [Param(f"n0_{c}", True, *C.CAL_N0_PRIOR, n0_ref[i]) for i, c in enumerate(CHANNELS)]
        ps.append(Param("a", False, *C.CAL_A_PRIOR, C.SIMULATOR_A))
        self.lin_groups = lin_groups  #: dataset key -> group name (one s per group)
        self.perc_groups = perc_groups
        for g in dict.fromkeys(lin_groups.values()):
            ps.append(Param(f"s[{g}]", True, *C.CAL_DISCREPANCY_PRIOR, 0.05))
        for g in dict.fromkeys(perc_groups.values()):
            ps.append(Param(f"t[{g}]", True, *C.CAL_PERCEPTUAL_DISCREPANCY_PRIOR_DE, 2.0))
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
        from .model import HazeParams

        nat = self.natural(theta_row)
        return HazeParams(mfp=nat[self.mfp_idx], delta=float(nat[self.index["delta"]]),
                          n0=nat[self.n0_idx], a=float(nat[self.index["a"]]))


# ============================================================ likelihood


def _subsample(mask: np.ndarray, max_pixels: int | None, rng: np.random.Generator) -> np.ndarray:
    """Flat indices of at most ``max_pixels`` valid pixels, one per stratum (jittered)."""
    idx = np.flatnonzero(mask.ravel())
    n = idx.size
    if max_pixels is None or n <= max_pixels:
        return idx
    edges = (np.arange(max_pixels + 1) * n) // max_pixels  # integer strata, each >= 1 pixel wide
    pick = edges[:-1] + (rng.random(max_pixels) * np.diff(edges)).astype(np.int64)
    return idx[pick]


def _sub_geometry(geo, flat: np.ndarray, shape):
    """The Geometry of the selected pixels as a (1, n) image (every (H, W, ...) field)."""
    h, w = shape
    changes = {}
    for f in fields(geo):
        value = getattr(geo, f.name)
        if isinstance(value, np.ndarray) and value.shape[:2] == (h, w):
            changes[f.name] = value.reshape((h * w,) + value.shape[2:])[flat][None, ...]
    return replace(geo, **changes)


@dataclass(frozen=True)
class _Batch:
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
        g = geo
        self.sky = np.asarray(g.sky, dtype=bool).ravel()
        self.sky_radiance = np.asarray(g.sky_radiance, dtype=np.float64)
        self.albedo = np.asarray(g.albedo, dtype=np.float64).reshape(-1, 3)
        self.dz_surface = np.where(self.sky, 0.0, g.layer_top - np.nan_to_num(np.asarray(g.surface_z).ravel()))
        seg = model.haze_segment(g.eye_z, np.asarray(g.sin_phi).ravel(), np.asarray(g.distance).ravel(),
                                 g.layer_top)
        self.entered = seg.entered
        self.seg = model.Segment(seg.entered, *(x[:, None] for x in (seg.length, seg.dz0, seg.dz_end,
                                                                     seg.sin_phi)))

    def _direct(self, p: _Batch) -> np.ndarray:
        lit = self.albedo * self.model.light_profile(self.dz_surface[:, None], p.n0, p.delta)
        return np.where(self.sky[:, None], self.sky_radiance, lit)

    def images(self, p: _Batch, linear: bool, perceptual: bool):
        """(radiance, display) of shape (n_w, n_pixels, 3) each (None where not asked)."""
        m, seg, e = self.method, self.seg, self.entered
        direct = self._direct(p)
        t = m.transmission(seg, p)
        lin = disp = None
        if linear:
            lin = direct.copy()
            lin[:, e] = t * direct[:, e] + m.stray_term(seg, p, t)
        if perceptual:
            disp = direct.copy()
            disp[:, e] = t * direct[:, e] + m.display_term(seg, p, t)
        return lin, disp


class _Term:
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
        floor = (C.CAL_VAR_FLOOR_REL * max(float(np.mean(np.abs(ds.radiance))), 1e-300)) ** 2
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
            self.batch_model = BatchModel(_sub_geometry(ds.geometry, flat, (h, w)), method, model)
        self.space = space
        self.n_values = self.m.size * (int(ds.linear) + int(ds.perceptual))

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
        p = _Batch(mfp=nat[:, sp.mfp_idx][:, None, :], delta=nat[:, [sp.index["delta"]]][:, None, :],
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
                # one frame: the model display (radiance units) over the scene white W,
                # decoded as L* = 100 v; the reference is m / W (precomputed)
                lab_m = perception.display_lab(disp / self.white)[..., :self.channels]
                var = C.CAL_PERCEPTUAL_SIGMA_DE**2 + nat[:, self.t_idx][:, None, None] ** 2
                out["perceptual"] = (perception.lab_residual(lab_m, self.lab_ref[None], 1.0), var)
        return out

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Log-likelihood of walkers ``theta`` (n, K) -> (n,)."""
        out = np.zeros(len(theta))
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for res, var in self.residuals(theta).values():
                if var.shape[1:] == (1, 1):  # one variance per walker (perceptual)
                    var = var[:, 0, 0]
                    out += -0.5 * (np.sum(res**2, axis=(1, 2)) / var + res[0].size * np.log(2 * np.pi * var))
                else:
                    out += -0.5 * np.sum(res**2 / var + np.log(2 * np.pi * var), axis=(1, 2))
        return np.where(np.isfinite(out), out, -np.inf)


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


# ============================================================ fitting steps


def _find_map(post: Posterior, x0: np.ndarray) -> np.ndarray:
    """MAP: Powell with the prior box as a barrier, then an L-BFGS-B polish; the best
    point seen, the start included.

    Powell runs without scipy's ``bounds``: its unbounded line searches bracket from the
    current point and never end worse than they began. With ``bounds`` every line is
    searched over the whole prior interval and a narrow peak can be missed: measured on
    the known-answer problem, bounded Powell started AT the truth ended far below it
    (log-posterior 1575 against 2165 at the start; the optimum is 2216).
    """
    lo, hi = post.space.lo[post.free], post.space.hi[post.free]
    bounds = list(zip(lo + 1e-9, hi - 1e-9))

    def f(x):
        v = post(x)[0]
        return -v if np.isfinite(v) else 1e300

    x0 = np.asarray(x0, dtype=np.float64)
    best = optimize.minimize(f, x0, method="Powell", options={"xtol": 1e-6, "ftol": 1e-10, "maxfev": 20000})
    start = np.clip(best.x, lo + 1e-9, hi - 1e-9)
    polish = optimize.minimize(f, start, method="L-BFGS-B", bounds=bounds)
    cands = [(f(x0), 0, x0), (best.fun, 1, best.x), (polish.fun, 2, polish.x)]
    return min(cands, key=lambda c: (c[0], -c[1]))[2]


def _hessian(post: Posterior, x: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """Hessian of the log-likelihood at x (central differences, one batched call)."""
    k = len(x)
    e = np.eye(k) * step
    pts = [x]
    for i in range(k):
        for j in range(i, k):
            pts += [x + e[i] + e[j], x + e[i] - e[j], x - e[i] + e[j], x - e[i] - e[j]]
    vals = post.loglike(np.array(pts))
    hess = np.zeros((k, k))
    it = iter(range(1, len(pts), 4))
    for i in range(k):
        for j in range(i, k):
            n = next(it)
            hess[i, j] = hess[j, i] = (vals[n] - vals[n + 1] - vals[n + 2] + vals[n + 3]) / (4 * step * step)
    return -hess  # Fisher information (observed)


def _laplace(fisher: np.ndarray, prior_sd: np.ndarray) -> np.ndarray:
    """Laplace covariance with the uniform priors' precision added (always invertible)."""
    fisher = 0.5 * (fisher + fisher.T)
    w, v = np.linalg.eigh(fisher)
    fisher = (v * np.maximum(w, 0.0)) @ v.T  # the MAP may sit on a bound: drop negative curvature
    return np.linalg.inv(fisher + np.diag(1.0 / prior_sd**2))


def _structural_fixes(datasets, space: Space) -> dict[str, str]:
    """Parameters no dataset of this fit can inform, with the reason."""
    notes = {}
    images = [d for d in datasets if not d.is_probe]
    informs_mfp = any(d.enters_haze() for d in images)
    if not informs_mfp:
        reason = "no image pixel enters the haze" if images else "a probe does not see lambda"
        for n in space.physical:
            if n.startswith("mfp"):
                notes[n] = f"not constrained: {reason}; fixed at the scene's mean free path"
    if not any(d.perceptual and d.enters_haze() for d in images):
        notes["a"] = ("not constrained: no perceptual data inside the haze; fixed at the simulator's "
                      f"a = {C.SIMULATOR_A}")
    if not any(d.linear and d.enters_haze() for d in datasets):
        if any(d.perceptual and d.enters_haze() for d in images):
            notes["delta"] = ("degenerate: perceptual data alone constrain only a * delta; delta fixed at "
                              "the diffusion sigma_tr of the scene, a is conditional on it")
        else:
            notes["delta"] = "not constrained: no pixel enters the haze; fixed at the diffusion sigma_tr"
    return notes


def _fisher_fixes(post: Posterior, x_map: np.ndarray, already: dict) -> tuple[dict[str, str], dict]:
    """Fix, one at a time, physical parameters the Fisher information leaves near the prior."""
    sp = post.space
    fisher = _hessian(post, x_map)
    free = [sp.names[i] for i in post.free]
    prior_sd = np.array([sp.params[i].prior_sd for i in post.free])
    keep = list(range(len(free)))
    notes, ratios = {}, {}
    while True:
        cov = _laplace(fisher[np.ix_(keep, keep)], prior_sd[keep])
        r = np.sqrt(np.diag(cov)) / prior_sd[keep]
        ratios = {free[k]: float(x) for k, x in zip(keep, r)}
        cands = [free[k] for k, x in zip(keep, r) if x > C.CAL_UNCONSTRAINED_RATIO and free[k] in sp.physical]
        if not cands:
            return notes, ratios
        name = min(cands, key=lambda n: FIX_PRIORITY.index(n) if n in FIX_PRIORITY else 99)
        notes[name] = (f"not constrained: Fisher posterior sd / prior sd = {ratios[name]:.2f} > "
                       f"{C.CAL_UNCONSTRAINED_RATIO}; fixed at its reference value")
        keep.remove(free.index(name))


def _at_prior_bound(p: Param, value: float) -> bool:
    """Whether ``value`` lies within CAL_PRIOR_BOUND_FRACTION of the prior range of a bound."""
    lo, hi = p.bounds
    t = math.log(value) if p.log else float(value)
    return min(t - lo, hi - t) < C.CAL_PRIOR_BOUND_FRACTION * (hi - lo)


def _bound_note(p: Param, space: Space) -> str:
    """Why a posterior median at a prior bound matters, for a physical parameter or a
    discrepancy scale."""
    if p.name in space.physical:
        return (f"posterior median at the prior bound [{p.lo:g}, {p.hi:g}]: the data do not constrain it here "
                "(a degenerate combination with other parameters)")
    side = "floor" if p.name.startswith(("s[", "t[")) else "bound"
    return (f"posterior median at the prior {side} [{p.lo:g}, {p.hi:g}]: no model discrepancy is detected above "
            "the noise (or the stated perceptual scale); the value is the prior's, not a measurement")


def _summaries(space: Space, post: Posterior, chain: np.ndarray, x_map: np.ndarray, notes: dict) -> dict:
    """Quantiles, MAP and flags of every parameter (fixed, at_prior_bound) plus ``a_delta``."""
    out = {}
    nat_chain = space.natural(post.full(chain))
    nat_map = space.natural(post.full(x_map))[0]
    for i, p in enumerate(space.params):
        if p.name in post.fixed:
            v = float(nat_map[i])
            entry = {q: v for q in QUANTILES} | {"map": v, "fixed": True}
        else:
            qs = np.percentile(nat_chain[:, i], list(QUANTILES.values()))
            entry = {q: float(v) for q, v in zip(QUANTILES, qs)} | {"map": float(nat_map[i]), "fixed": False}
        entry["note"] = notes.get(p.name, "")
        # every fitted parameter, the discrepancy scales s[..] and t[..] included
        if not entry["fixed"] and _at_prior_bound(p, entry["median"]):
            entry["at_prior_bound"] = True
            entry["note"] = (entry["note"] + "; " if entry["note"] else "") + _bound_note(p, space)
        out[p.name] = entry
    # derived: the product a perceptual data constrain
    prod = nat_chain[:, space.index["a"]] * nat_chain[:, space.index["delta"]]
    qs = np.percentile(prod, list(QUANTILES.values()))
    out["a_delta"] = {q: float(v) for q, v in zip(QUANTILES, qs)} | {
        "map": float(nat_map[space.index["a"]] * nat_map[space.index["delta"]]), "fixed": False,
        "note": "derived: a * delta, the combination perceptual data constrain [1/m]"}
    return out


def _degeneracies(names: list[str], corr: np.ndarray, summ: dict) -> list[dict]:
    """Pairs of fitted parameters with posterior ``|rho| > CAL_DEGENERATE_RHO`` (sampled,
    log or linear, coordinates); marks both entries of ``summ`` with ``degenerate_with``."""
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            rho = float(corr[i, j])
            if abs(rho) > C.CAL_DEGENERATE_RHO:
                out.append({"params": [names[i], names[j]], "rho": rho})
                for a, b in ((names[i], names[j]), (names[j], names[i])):
                    summ[a].setdefault("degenerate_with", []).append(b)
    for name, entry in summ.items():
        if entry.get("degenerate_with"):
            others = ", ".join(entry["degenerate_with"])
            entry["note"] = (entry["note"] + "; " if entry["note"] else "") + (
                f"degenerate with {others} (|posterior correlation| > {C.CAL_DEGENERATE_RHO}): only a "
                "combination is measured, the marginal interval includes that trade-off")
    return out


def _n0_over_white(space: Space, summ: dict, white: np.ndarray) -> dict:
    """Fitted N0 / W per channel (quantiles); None for a channel whose N0 was fixed (at W)."""
    names = [space.names[i] for i in space.n0_idx]
    return {q: [None if summ[n]["fixed"] else summ[n][q] / float(w) for n, w in zip(names, white)]
            for q in ("median", "p16", "p84", "map")}


def _physical(space: Space, summ: dict, params: dict, white: np.ndarray) -> dict:
    """The fitted physical parameters against the scene's physics (posterior medians).

    A ratio whose fitted parameter was fixed by the fit (``fixed: true``) would only
    restate the reference it was fixed at: it is None and ``not_measured`` says why.
    """
    mfp_scene = _scene_mfp(params)
    st = sigma_tr(mfp_scene, _per_channel(params.get("albedo", C.ALBEDO)), float(params.get("g", C.HG_G)))
    mfp_names = [space.names[i] for i in space.mfp_idx]
    mfp_fixed = any(summ[n]["fixed"] for n in mfp_names)
    delta_fixed = bool(summ["delta"]["fixed"])
    n0_fixed = any(summ[space.names[i]]["fixed"] for i in space.n0_idx)
    mfp_fit = np.array([summ[n]["median"] for n in mfp_names])
    delta = summ["delta"]["median"]
    st_mean = float(np.mean(st))
    not_measured = {}
    if mfp_fixed:
        not_measured["ratio_mfp"] = "lambda fixed by the fit (at the scene's mean free path): not measured"
    if delta_fixed:
        not_measured["ratio_delta_to_sigma_tr"] = ("delta fixed by the fit (at its reference, the scene's sigma_tr): "
                                                   "not measured")
        not_measured["ratio_delta_to_inv_mfp"] = "delta fixed by the fit: not measured"
    elif mfp_fixed:
        not_measured["ratio_delta_to_inv_mfp"] = ("lambda fixed by the fit: delta * lambda would use the scene's "
                                                  "lambda, not a fitted one")
    if st_mean <= 0:
        not_measured.setdefault("ratio_delta_to_sigma_tr", "sigma_tr = 0 (albedo 1): no ratio")
    ratios = {
        "ratio_mfp": (mfp_fit / mfp_scene).tolist(),
        "ratio_delta_to_sigma_tr": delta / st_mean if st_mean > 0 else None,
        "ratio_delta_to_inv_mfp": float(delta * np.mean(mfp_fit)),
    }
    ratios = {k: (None if k in not_measured else v) for k, v in ratios.items()}
    return {
        "inv_sigma_t": mfp_scene.tolist(),
        "sigma_tr": st_mean,
        "sigma_tr_per_channel": st.tolist(),
        **ratios,
        "fixed": {"mfp": mfp_fixed, "delta": delta_fixed, "n0": n0_fixed},
        "not_measured": not_measured,
        "white_per_channel": [float(w) for w in white],
        "note": "sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s (1 - g))) of the scene, channel mean; "
                "ratios use posterior medians; ratio_delta_to_inv_mfp = delta * mean fitted lambda; a ratio "
                "of a parameter the fit fixed is None (not_measured); white = (E_sun sin(elev) + pi L_sky)/pi",
    }


def _run_chain(post: Posterior, x_map: np.ndarray, cov: np.ndarray, rng: np.random.Generator, *,
               burn: int, max_steps: int, n_tau: float, check_every: int, progress):
    k = len(x_map)
    nwalkers = max(C.CAL_MIN_WALKERS, 2 * k + 2)
    nwalkers += nwalkers % 2
    lo, hi = post.space.lo[post.free], post.space.hi[post.free]
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(k))
    p0 = x_map + 0.5 * rng.standard_normal((nwalkers, k)) @ chol.T
    span = hi - lo
    p0 = np.clip(p0, lo + 1e-6 * span, hi - 1e-6 * span)
    # differential-evolution moves mix faster than the stretch move on these near-Gaussian,
    # strongly correlated posteriors (measured: tau about half)
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(nwalkers, k, post, vectorize=True, moves=moves)
    emcee_seed = int(rng.integers(2**32 - 1))
    state = np.random.RandomState(emcee_seed).get_state()
    sampler.random_state = state
    if not np.array_equal(sampler.random_state[1], state[1]):  # emcee's setter swallows errors
        raise RuntimeError("could not seed emcee's random state")
    st = sampler.run_mcmc(p0, burn, progress=False)
    sampler.reset()
    steps, tau = 0, np.full(k, np.nan)
    converged = False
    while steps < max_steps:
        n = min(check_every, max_steps - steps)
        st = sampler.run_mcmc(st, n, progress=False)
        steps += n
        # a walker that has not moved yet has a zero autocovariance: emcee returns NaN for
        # tau (and warns) without raising; that is not convergence
        with np.errstate(invalid="ignore", divide="ignore"):
            try:
                tau = sampler.get_autocorr_time(tol=n_tau)
                converged = bool(np.all(np.isfinite(tau)))
            except emcee.autocorr.AutocorrError as err:
                tau = err.tau
        tau_max = float(np.max(tau[np.isfinite(tau)])) if np.any(np.isfinite(tau)) else math.inf
        if progress:
            progress(f"    {steps} steps, tau_max {tau_max:.1f}, n/tau {steps / tau_max:.0f} (need {n_tau})")
        if converged:
            break
    acc = float(np.mean(sampler.acceptance_fraction))
    thin = max(1, int(np.min(tau) / 2)) if np.all(np.isfinite(tau)) else 1
    chain = sampler.get_chain(flat=True, thin=thin)
    conv = {"tau": [float(t) for t in tau], "n_steps": steps, "n_burn": burn, "n_walkers": nwalkers,
            "n_tau": float(steps / tau_max), "n_tau_required": n_tau, "acceptance": acc,
            "converged": bool(converged and C.CAL_ACCEPTANCE_RANGE[0] <= acc <= C.CAL_ACCEPTANCE_RANGE[1]),
            "emcee_seed": emcee_seed, "thin": thin}
    return chain, conv


# ============================================================ the fit


def fit(datasets, *, method: str = "paper", seed: int, max_pixels: int | None = C.CAL_MAX_PIXELS,
        joint_groups: bool = False, burn: int = C.CAL_BURN_STEPS, max_steps: int = C.CAL_MAX_STEPS,
        n_tau: float = C.CAL_N_TAU, check_every: int = C.CAL_CHECK_EVERY, model=None, progress=None,
        name: str = "") -> dict:
    """Calibrate one set of datasets with shared lambda, delta, N0, a (one result dict).

    ``joint_groups``: one discrepancy scale ``s`` for all image scenes and one for the
    probes, one ``t`` for all perceptual data (the joint fit); otherwise one per dataset.
    ``model``: module with ``radiance``/``display`` (default :mod:`analysis.model`).
    Returns the per-key dict of ``calibration.json`` plus ``"samples"`` (natural units,
    free parameters) for plots.
    """
    if model is None:
        from . import model
    t_start = time.perf_counter()
    datasets = list(datasets)
    if not datasets:
        raise CalibrationInputError(f"{name or 'fit'}: no datasets", key=name)
    rng = np.random.default_rng(seed)
    # N0 is shared by the datasets of a fit: they must share the light above the layer
    white = perception.scene_white(datasets[0].params)
    for d in datasets[1:]:
        w = perception.scene_white(d.params)
        if not np.allclose(w, white, rtol=1e-12, atol=0.0):
            raise MixedScenesError(f"{name or 'fit'}: {d.key} has the scene white {w.tolist()}, "
                                   f"{datasets[0].key} {white.tolist()}: a shared N0 needs the same sun and sky",
                                   key=name, whites={datasets[0].key: white.tolist(), d.key: w.tolist()})
    # a grey fit (every dataset's channels are copies of one): one shared n0 and lambda
    grey = all(d.is_grey for d in datasets)
    per_channel = not grey and any(len(set(_scene_mfp(d.params).tolist())) > 1 for d in datasets)
    group = (lambda d: "probe" if d.is_probe else "images") if joint_groups else (lambda d: d.key)
    space = Space(datasets, per_channel,
                  lin_groups={d.key: group(d) for d in datasets if d.linear},
                  perc_groups={d.key: group(d) for d in datasets if d.perceptual}, grey=grey)
    terms = []
    n_pixels = {}
    for d in datasets:
        flat = _subsample(d.valid_mask(), max_pixels, rng)
        if flat.size == 0:
            raise CalibrationInputError(f"{d.key}: no valid pixels", key=d.key)
        n_pixels[d.key] = {"used": int(flat.size), "valid": int(d.valid_mask().sum())}
        terms.append(_Term(d, flat, space, method, model))

    # structural degeneracies first, then the Fisher information at the MAP
    notes = _structural_fixes(datasets, space)
    post = Posterior(terms, space, {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref)
                                    for n in notes})
    if progress:
        progress(f"  {name}: {len(space.names)} parameters, fixed {sorted(notes)}, pixels "
                 f"{ {k: v['used'] for k, v in n_pixels.items()} }; finding the MAP")
    x_map = _find_map(post, post.base[post.free])
    more, ratios = _fisher_fixes(post, x_map, notes)
    if more:
        full_map = post.full(x_map)[0]
        notes |= more
        post.set_fixed(post.fixed | {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref)
                                     for n in more})
        if progress:
            progress(f"  {name}: Fisher information fixes {sorted(more)}; MAP again")
        x_map = _find_map(post, full_map[post.free])
    for n, note in notes.items():
        warnings.warn(f"calibration {name}: {n} {note}", CalibrationWarning, stacklevel=2)
    fisher = _hessian(post, x_map)
    prior_sd = np.array([space.params[i].prior_sd for i in post.free])
    cov = _laplace(fisher, prior_sd)

    if progress:
        progress(f"  {name}: sampling {len(post.free)} free parameters")
    chain, conv = _run_chain(post, x_map, cov, rng, burn=burn, max_steps=max_steps, n_tau=n_tau,
                             check_every=check_every, progress=progress)
    if not conv["converged"]:
        warnings.warn(f"calibration {name}: chain not converged (n/tau = {conv['n_tau']:.1f}, need {n_tau}; "
                      f"acceptance {conv['acceptance']:.2f})", CalibrationWarning, stacklevel=2)
    summ = _summaries(space, post, chain, x_map, notes)
    nat_map = space.natural(post.full(x_map))[0]
    free_names = [space.names[i] for i in post.free]
    corr = np.corrcoef(chain.T) if len(free_names) > 1 else np.ones((1, 1))
    degenerate = _degeneracies(free_names, corr, summ)
    n0_w = _n0_over_white(space, summ, white)
    wall = time.perf_counter() - t_start
    return {
        "kind": "+".join(sorted({d.kind for d in datasets})),
        "inputs": [p for d in datasets for p in d.inputs],
        "method": method,
        "seed": seed,
        "params": summ,
        "map": {"mfp": nat_map[space.mfp_idx].tolist(), "delta": float(nat_map[space.index["delta"]]),
                "n0": nat_map[space.n0_idx].tolist(), "a": float(nat_map[space.index["a"]])},
        "fixed": sorted(notes),
        "fisher_ratio": ratios,
        "correlation": {"names": free_names, "matrix": corr.tolist()},
        "degenerate": degenerate,
        "convergence": conv,
        "white": white.tolist(),
        "n0_over_white": n0_w["median"],
        "n0_over_white_interval": {q: n0_w[q] for q in ("p16", "p84", "map")},
        "physical": _physical(space, summ, datasets[0].params, white),
        "pixels": n_pixels,
        "subsample": "stratified: one pixel per run of n_valid/max_pixels valid pixels (raster order), "
                     "jittered by the seeded generator",
        "likelihood": {"linear": "Gaussian, var = MC var + (s * model)^2 + floor; one channel for a grey "
                                 "dataset, else three with a diagonal covariance",
                       "perceptual": f"Gaussian per CIELAB component (L* only for a grey dataset), var = "
                                     f"{C.CAL_PERCEPTUAL_SIGMA_DE}^2 + t^2 (CIELAB units); frame: the scene "
                                     "white W for the reference (m / W) and the model display (display / W, "
                                     "L* = 100 v)",
                       "grey": {d.key: d.is_grey for d in datasets},
                       "n_values": int(sum(t.n_values for t in terms))},
        "log_prob_evals_per_s": post.n_evals / post.eval_time if post.eval_time > 0 else None,
        "wall_time_s": wall,
        "samples": {"names": free_names, "values": space.natural(post.full(chain))[:, post.free]},
    }


class CalibrationWarning(UserWarning):
    """A parameter fixed for lack of information, or a chain that did not converge."""


def joint_compatible(datasets) -> list[str]:
    """Scene parameters (``JOINT_SHARED_KEYS``) on which the datasets disagree, and
    ``"white"`` when their scene whites differ (a key one dataset leaves at its default)."""
    diff = []
    for k in JOINT_SHARED_KEYS:
        vals = {json.dumps(d.params[k], sort_keys=True) for d in datasets if k in d.params}
        if len(vals) > 1:
            diff.append(k)
    whites = [perception.scene_white(d.params) for d in datasets]
    if any(not np.allclose(w, whites[0], rtol=1e-12, atol=0.0) for w in whites[1:]):
        diff.append("white")
    return diff


def calibrate(datasets, *, method: str = "paper", seed: int, joint: bool = True, progress=None,
              max_pixels: int | None = None, figures_dir=None, **kwargs) -> dict:
    """Fit every dataset on its own and (when they share the haze) all jointly.

    Returns the JSON-ready ``{"method", "seed", "scenes": {key: result}, "joint": result}``
    of ``calibration.json``. ``max_pixels``: pixels per scene (None: ``CAL_MAX_PIXELS``,
    0: all). ``figures_dir``: where corner plots go (``corner_<key>.png``; None: no
    plots). Per-scene fits use seeds ``seed + i``, the joint fit ``seed + len(datasets)``.
    Other keywords go to :func:`fit`.
    """
    datasets = list(datasets)
    if max_pixels is None:
        max_pixels = C.CAL_MAX_PIXELS
    kwargs["max_pixels"] = max_pixels if max_pixels > 0 else None
    keys = [d.key for d in datasets]
    if len(set(keys)) != len(keys):
        raise MixedScenesError(f"duplicate dataset keys {keys}", keys=keys)
    out = {"method": method, "seed": seed, "scenes": {}, "joint": None}
    for i, d in enumerate(datasets):
        if progress:
            progress(f"calibrate {d.key} ({d.kind}, {i + 1}/{len(datasets)})")
        out["scenes"][d.key] = fit([d], method=method, seed=seed + i, progress=progress, name=d.key, **kwargs)
    if joint and len(datasets) > 1:
        diff = joint_compatible(datasets)
        if diff:
            out["joint"] = {"skipped": f"scenes differ in {diff}: no shared lambda, delta, N0"}
        else:
            if progress:
                progress(f"calibrate jointly over {keys}")
            out["joint"] = fit(datasets, method=method, seed=seed + len(datasets), joint_groups=True,
                               progress=progress, name="joint", **kwargs)
    for key, res in list(out["scenes"].items()) + [("joint", out["joint"])]:
        if res and "samples" in res:
            samples = res.pop("samples")
            if figures_dir is not None:
                res["corner_plot"] = str(corner_plot(samples, Path(figures_dir) / f"corner_{key}.png", title=key))
    return out


# ============================================================ files and plots


def write_calibration(result: dict, out=None) -> Path:
    """Write ``calibration.json`` atomically (``hazestudy.paths.calibration_file``)."""
    from hazestudy import paths

    from .jsonio import write_json

    return write_json(paths.calibration_file(out), result)


def corner_plot(samples: dict, path, title: str = "") -> Path:
    """Corner plot (matplotlib): 1-D histograms on the diagonal, 2-D below; log axes for
    positive parameters spanning more than a factor 3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, x = samples["names"], np.asarray(samples["values"])
    k = len(names)
    logs = [bool(np.all(x[:, i] > 0) and x[:, i].max() > 3 * x[:, i].min()) for i in range(k)]
    y = np.where(logs, np.log10(np.where(x > 0, x, 1.0)), x)
    fig, axes = plt.subplots(k, k, figsize=(1.6 * k + 1, 1.6 * k + 1), squeeze=False)
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(y[:, i], bins=40, color="0.3", histtype="step")
                ax.set_yticks([])
            else:
                ax.hist2d(y[:, j], y[:, i], bins=30, cmap="Greys")
            if i == k - 1:
                ax.set_xlabel(("log10 " if logs[j] else "") + names[j], fontsize=7)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(("log10 " if logs[i] else "") + names[i], fontsize=7)
            elif j > 0:
                ax.set_yticklabels([])
            ax.tick_params(labelsize=6)
    fig.suptitle(f"posterior {title} (analysis/calibrate.py)", fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# ============================================================ loading renders


def load_dataset(key: str, files, *, geometry=None, linear: bool = True, perceptual: bool = True) -> Dataset:
    """Read the renders ``files`` of one scene into a :class:`Dataset`.

    Several files (same scene, other seeds) are combined by :func:`combine_renders`.
    Probe renders (``scene == "probe"``) become one value per depth through
    :func:`hazestudy.scenes.probe_profile` (the row-block mean, its variance, plus the
    analytic direct sun the probe cannot see). Image renders need ``geometry``
    (:mod:`analysis.geometry`, computed by the caller).
    """
    from .exr import ExrError, read_exr

    files = [str(f) for f in ([files] if isinstance(files, (str, Path)) else files)]
    items = []
    for f in files:
        try:
            layers, meta = read_exr(f)
        except (ExrError, OSError) as exc:
            raise MissingRenderError(f"{key}: cannot read render {f}: {exc}", key=key, path=f) from exc
        items.append((layers, meta, f))
    mean, var, meta = combine_renders(items, key)
    params = meta.get("params", {})
    if meta.get("scene") == "probe":
        from hazestudy.scenes import probe_profile

        try:
            prof = probe_profile({"": mean, "var": var}, meta)
        except (KeyError, ValueError) as exc:
            raise CalibrationInputError(f"{key}: not a readable probe render ({exc})", key=key) from exc
        return Dataset(key, "probe", params, np.asarray(prof["N_total"])[:, None, :],
                       np.asarray(prof["N_var"])[:, None, :], depths=np.asarray(prof["depth"]),
                       inputs=tuple(files), linear=linear)
    if geometry is None:
        raise CalibrationInputError(f"{key}: image renders need their geometry", key=key)
    return Dataset(key, str(meta.get("scene")), params, mean, var, geometry=geometry, inputs=tuple(files),
                   linear=linear, perceptual=perceptual)


def dataset_from_render(path, *, key: str, geometry=None) -> Dataset:
    """One render file as a :class:`Dataset` (the pipeline's entry point)."""
    return load_dataset(key, [path], geometry=geometry)


# ============================================================ command line


def add_arguments(parser):
    parser.add_argument("--scenes", nargs="+", metavar="KEY=FILE[,FILE...]",
                        help="renders to calibrate, one key per scene (default: every render in "
                             "results/renders, keyed by file stem)")
    parser.add_argument("--method", default="paper", help="model method (analysis.model.METHODS)")
    parser.add_argument("--seed", type=int, default=C.BASE_SEED, help="seed of subsampling and emcee")
    parser.add_argument("--max-pixels", type=int, default=C.CAL_MAX_PIXELS, help="pixels per scene (0: all)")
    parser.add_argument("--max-steps", type=int, default=C.CAL_MAX_STEPS, help="most production steps")
    parser.add_argument("--no-joint", action="store_true", help="skip the joint fit")
    parser.add_argument("--no-plots", action="store_true", help="skip corner plots")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--out", default=None, help="results folder (default: results/)")


def _geometry_for(meta: dict, out):
    from analysis.geometry import compute_geometry
    from hazestudy import paths
    from hazestudy.scenes import resolve

    spec = resolve(meta["scene"], {k: (",".join(map(str, v)) if isinstance(v, list) else str(v))
                                   for k, v in meta.get("params", {}).items()})
    return compute_geometry(spec, cache_dir=paths.cache_dir(out))


def main(args) -> int:
    from hazestudy import paths
    from hazestudy.errors import UsageError
    from .exr import read_meta
    from .model import METHODS

    if args.method not in METHODS:
        raise UsageError(f"--method must be one of {METHODS}, not {args.method!r}")
    if args.max_pixels < 0:
        raise UsageError(f"--max-pixels must be >= 0 (0: all pixels), not {args.max_pixels}")
    groups: dict[str, list[str]] = {}
    if args.scenes:
        for item in args.scenes:
            key, sep, files = item.partition("=")
            if not sep or not files:
                raise UsageError(f"--scenes wants KEY=FILE[,FILE...], not {item!r}")
            groups.setdefault(key, []).extend(files.split(","))
    else:
        for f in sorted(paths.renders_dir(args.out).glob("*.exr")):
            groups.setdefault(f.stem, []).append(str(f))
        if not groups:
            raise UsageError(f"no renders in {paths.renders_dir(args.out)}; render first or pass --scenes")

    def say(msg):
        print(msg, file=sys.stderr, flush=True)

    try:
        datasets = []
        for key, files in groups.items():
            missing = [f for f in files if not Path(f).is_file()]
            if missing:
                raise MissingRenderError(f"{key}: missing renders {missing}", key=key, missing=missing)
            meta = read_meta(files[0])
            geo = None if meta.get("scene") == "probe" else _geometry_for(meta, args.out)
            datasets.append(load_dataset(key, files, geometry=geo))
        result = calibrate(datasets, method=args.method, seed=args.seed, joint=not args.no_joint,
                           progress=None if args.quiet else say, max_pixels=args.max_pixels,
                           max_steps=args.max_steps,
                           figures_dir=None if args.no_plots else paths.results_dir(args.out) / "calibration")
    except CalibrationInputError as exc:
        raise UsageError(str(exc)) from exc
    path = write_calibration(result, args.out)
    for key, res in list(result["scenes"].items()) + [("joint", result["joint"])]:
        if not res or "params" not in res:
            continue
        p = res["params"]
        say(f"{key}: delta {p['delta']['median']:.4g} [{p['delta']['p16']:.3g}, {p['delta']['p84']:.3g}] 1/m, "
            f"a {p['a']['median']:.3g}, converged {res['convergence']['converged']}, "
            f"{res['wall_time_s']:.1f} s")
    print(path)
    return 0
