"""The calibration's data: one :class:`Dataset` per scene (a reference image with its
geometry, or a light-profile probe), read from renders and checked."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import perception
from ..profile import probe_profile
from ..exr import ExrError, read_exr
from . import settings as S
from .errors import BadPixelsError, CalibrationInputError, MissingRenderError, MixedScenesError, ShapeMismatchError

CHANNELS = ("r", "g", "b")


#: Scene parameters that must agree for a joint fit (shared lambda, delta, N0, a).
JOINT_SHARED_KEYS = ("h", "mfp", "albedo", "g", "sun_elevation", "sun_azimuth", "sun_irradiance",
                     "sky_radiance", "ground_albedo", "profile", "scale_height", "edge_width")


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
        return channels_equal(self.radiance) and channels_equal(self.variance)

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


def channels_equal(x: np.ndarray) -> bool:
    """Whether every channel of ``x`` (..., 3) equals the first to ``CAL_GREY_RTOL`` (relative)."""
    ref = x[..., :1]
    tol = S.CAL_GREY_RTOL * np.maximum(np.abs(x), np.abs(ref))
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


def load_dataset(key: str, files, *, geometry=None, linear: bool = True, perceptual: bool = True) -> Dataset:
    """Read the renders ``files`` of one scene into a :class:`Dataset`.

    Several files (same scene, other seeds) are combined by :func:`combine_renders`.
    Probe renders (``scene == "probe"``) become one value per depth through
    :func:`analysis.profile.probe_profile` (the row-block mean, its variance, plus the
    analytic direct sun the probe cannot see). Image renders need ``geometry``
    (:mod:`hazestudy.engines.geometry`, computed by the caller).
    """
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
