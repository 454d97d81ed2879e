"""``hazeslab``: a heterogeneous horizontal haze slab as a Python Mitsuba medium.

Extinction at a point ``p = (x, y, z)`` inside the box ``|x|, |y| <= extent``,
``zmin <= z <= zmax`` (see :func:`slab_box`)::

    sigma_t(p) = sigma_t0 * f(z) * (1 + A * n(p))      or      sigma_t0 * f(z) * d(p)

``sigma_t0`` [1/m] (RGB) is the extinction at the profile maximum (z = bottom),
``f`` a profile shape with ``f(bottom) = 1`` (:data:`PROFILES`), ``A`` in ``[0, 1)``
the noise amplitude and ``n`` a deterministic, seeded sum of plane waves bounded by
``|n| <= 1`` (:class:`Noise`); or ``d`` a 3-D density field from a ``.npy`` file
(``density_file``, spanning the box or tiled with ``density_period``, looked up
``density_filter`` = ``linear`` or ``nearest`` as Mitsuba's ``gridvolume``:
:mod:`plugins.density_field`). The field and the noise are not combined (refused: the
noise's bound ``(1 + A)`` and the field's coarse bounds would have to be multiplied, and no
study case needs both). Scattering ``sigma_s = albedo * sigma_t``; the phase
function is the nested ``<phase>`` (isotropic by default). Outside the box the
density is zero. Everything but the Mitsuba class is pure numpy in float64, so the
model, the report and the grid-medium comparison share ONE definition
(:func:`extinction_profile`, :func:`extinction_field`, :func:`optical_depth`).

Majorant. Mitsuba 3.9 (``src/render/medium.cpp``, ``Medium::sample_interaction``)
asks for one majorant per free-flight segment and calls, in this order,
``intersect_aabb(ray)``, ``get_majorant(mei)`` and ``get_scattering_coefficients(mei)``.
``mei`` holds only ``wi = -ray.d`` (its position is zero) when ``get_majorant`` runs,
so the segment origin is known only to ``intersect_aabb``; volpath restarts the
segment at each null collision (``ray.o = mei.p``). The medium therefore computes the
segment majorant in ``intersect_aabb`` -- the profile is non-increasing in z, so its
maximum over the part of the segment inside the box is ``f`` at the segment's lower
end -- keeps it, and hands the same value to ``get_majorant`` and to the null
coefficient ``sigma_n = majorant - sigma_t``. ``majorant="global"`` selects the
constant bound ``sigma_t0 (1 + A)`` instead (for benchmarks and cross-checks). With a
field both bounds are multiplied by the field's maximum (volpath sees one majorant per
segment; the ``haze`` integrator tracks a field against its coarse bounds instead,
:mod:`plugins.field_tracking`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis import constants as C

from .density_field import FILTERS, field_for_box, check_filter, load_density, parse_period

#: Profile names accepted by the ``profile`` property.
PROFILE_NAMES = ("uniform", "exponential", "soft_top")
#: Majorant strategies accepted by the ``majorant`` property.
MAJORANT_MODES = ("segment", "global")
#: soft_top's logistic scale and cut (shared with the library's closed forms).
SOFT_TOP_EDGE_SCALES, SOFT_TOP_CUT = C.SOFT_TOP_EDGE_SCALES, C.SOFT_TOP_CUT
#: Number of plane waves in the deterministic noise [1].
NOISE_COMPONENTS = 6
#: Relative head-room on the segment majorant against float32 rounding [1].
MAJORANT_SAFETY = 1e-3


# --- Profile shapes f(z), written once for numpy and Dr.Jit -----------------------
# ``xp`` is the array namespace (``numpy`` or ``drjit``); both provide ``exp``.
def _uniform(xp, z, p):
    return z * 0.0 + 1.0


def _exponential(xp, z, p):
    return xp.exp(-(z - p.bottom) / p.scale_height)


def _soft_top(xp, z, p):
    # Logistic edge, normalised so that f(bottom) = 1 exactly.
    s = p.edge_width / SOFT_TOP_EDGE_SCALES
    norm = 1.0 + math.exp(-(p.top - p.bottom) / s)
    return norm / (1.0 + xp.exp((z - p.top) / s))


#: name -> f(xp, z, params); each is non-increasing in z with f(bottom) = 1.
PROFILES = {"uniform": _uniform, "exponential": _exponential, "soft_top": _soft_top}


@dataclass(frozen=True)
class SlabParams:
    """Geometry and profile of the slab (lengths in metres)."""

    bottom: float = 0.0
    top: float = C.LAYER_TOP_M
    extent: float = C.LATERAL_EXTENT_M
    profile: str = C.PROFILE
    scale_height: float = C.SCALE_HEIGHT_M
    edge_width: float = C.EDGE_WIDTH_M

    def __post_init__(self):
        check_slab(self)


def check_slab(p: SlabParams) -> None:
    """Range checks; the error names the property and the bad value."""
    if p.profile not in PROFILES:
        raise ValueError(f"hazeslab: profile={p.profile!r} is not one of {PROFILE_NAMES}")
    for name in ("bottom", "top", "extent", "scale_height", "edge_width"):
        if not math.isfinite(getattr(p, name)):
            raise ValueError(f"hazeslab: {name}={getattr(p, name)!r} must be finite")
    if not p.top > p.bottom:
        raise ValueError(f"hazeslab: top={p.top!r} must exceed bottom={p.bottom!r}")
    if not p.extent > 0:
        raise ValueError(f"hazeslab: extent={p.extent!r} must be > 0")
    if not p.scale_height > 0:
        raise ValueError(f"hazeslab: scale_height={p.scale_height!r} must be > 0")
    if not p.edge_width > 0:
        raise ValueError(f"hazeslab: edge_width={p.edge_width!r} must be > 0")


def slab_box(bottom, top, extent, profile="uniform", edge_width=C.EDGE_WIDTH_M):
    """Vertical extent ``(zmin, zmax)`` [m] of the medium box.

    ``uniform`` and ``exponential`` stop at the nominal top ``top``. ``soft_top``
    extends the box above ``top`` until the logistic edge has fallen to
    :data:`SOFT_TOP_CUT` of its maximum: ``zmax = top + s ln(1/cut - 1)``
    with ``s = edge_width / SOFT_TOP_EDGE_SCALES``; the optical depth cut away above
    ``zmax`` is about ``sigma_t0 * s * cut`` (1e-6 of ``sigma_t0 * s``). ``extent``
    is validated but does not enter the vertical box.
    """
    p = SlabParams(bottom=float(bottom), top=float(top), extent=float(extent), profile=profile,
                   edge_width=float(edge_width))
    if p.profile == "soft_top":
        s = p.edge_width / SOFT_TOP_EDGE_SCALES
        return p.bottom, p.top + s * math.log(1.0 / SOFT_TOP_CUT - 1.0)
    return p.bottom, p.top


def _params(bottom, top, profile, scale_height, edge_width, extent=C.LATERAL_EXTENT_M):
    return SlabParams(bottom=float(bottom), top=float(top), extent=float(extent), profile=profile,
                      scale_height=float(scale_height), edge_width=float(edge_width))


def extinction_profile(z, sigma_t=1.0, bottom=0.0, top=C.LAYER_TOP_M, profile=C.PROFILE,
                       scale_height=C.SCALE_HEIGHT_M, edge_width=C.EDGE_WIDTH_M):
    """Smooth (noise-free) extinction ``sigma_t0 * f(z)`` [1/m], float64, 0 outside the box.

    ``z`` [m] any shape; ``sigma_t`` a float or an RGB triple (the result then has a
    trailing axis of 3). Same definition as the plugin.
    """
    p = _params(bottom, top, profile, scale_height, edge_width)
    zmin, zmax = slab_box(p.bottom, p.top, p.extent, p.profile, p.edge_width)
    z = np.asarray(z, dtype=np.float64)
    with np.errstate(over="ignore"):
        f = np.where((z >= zmin) & (z <= zmax), PROFILES[p.profile](np, z, p), 0.0)
    sig = np.asarray(sigma_t, dtype=np.float64)
    return f[..., None] * sig if sig.ndim else f * sig


def _antiderivative(z, p):
    """F with F' = f, for the analytic vertical optical depth."""
    if p.profile == "uniform":
        return z
    if p.profile == "exponential":
        return -p.scale_height * np.exp(-(z - p.bottom) / p.scale_height)
    s = p.edge_width / SOFT_TOP_EDGE_SCALES
    norm = 1.0 + math.exp(-(p.top - p.bottom) / s)
    # d/dz [-s log(1 + exp(-(z - top)/s))] = 1 / (1 + exp((z - top)/s))
    return -norm * s * np.logaddexp(0.0, -(z - p.top) / s)


def optical_depth(z0, z1, sigma_t=1.0, bottom=0.0, top=C.LAYER_TOP_M, profile=C.PROFILE,
                  scale_height=C.SCALE_HEIGHT_M, edge_width=C.EDGE_WIDTH_M):
    """Vertical optical depth ``|int_{z0}^{z1} sigma_t0 f(z) dz|`` [1] of the smooth slab.

    The integral is clipped to the box (:func:`slab_box`); along a ray of elevation
    ``phi`` divide by ``|sin phi|``. Broadcasts ``z0``, ``z1``; RGB ``sigma_t`` adds a
    trailing axis of 3.
    """
    p = _params(bottom, top, profile, scale_height, edge_width)
    zmin, zmax = slab_box(p.bottom, p.top, p.extent, p.profile, p.edge_width)
    lo = np.clip(np.minimum(z0, z1), zmin, zmax).astype(np.float64)
    hi = np.clip(np.maximum(z0, z1), zmin, zmax).astype(np.float64)
    tau = _antiderivative(hi, p) - _antiderivative(lo, p)
    sig = np.asarray(sigma_t, dtype=np.float64)
    return tau[..., None] * sig if sig.ndim else tau * sig


# --- Deterministic 3-D noise --------------------------------------------------------
class Noise:
    """``n(p) = (1/K) sum_k sin(k_k . p + phi_k)``, ``|n| <= 1``, mean 0 over space.

    ``K`` = :data:`NOISE_COMPONENTS` plane waves with isotropic
    random directions, wavelengths ``scale / u`` with ``u ~ U[0.5, 2]`` and random
    phases, drawn from ``numpy.random.default_rng(seed)``: the same seed gives the
    same field in numpy (float64) and in the plugin (float32).
    """

    def __init__(self, scale: float, seed: int):
        rng = np.random.default_rng(int(seed))
        k = NOISE_COMPONENTS
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        self.wavevectors = d * (2.0 * math.pi / scale) * rng.uniform(0.5, 2.0, size=(k, 1))
        self.phases = rng.uniform(0.0, 2.0 * math.pi, size=k)

    def __call__(self, xp, x, y, z):
        total = 0.0
        for (kx, ky, kz), phi in zip(self.wavevectors.tolist(), self.phases.tolist()):
            total = total + xp.sin(kx * x + ky * y + kz * z + phi)
        return total * (1.0 / len(self.phases))


def extinction_field(x, y, z, sigma_t=1.0, bottom=0.0, top=C.LAYER_TOP_M, extent=C.LATERAL_EXTENT_M,
                     profile=C.PROFILE, scale_height=C.SCALE_HEIGHT_M, edge_width=C.EDGE_WIDTH_M,
                     noise_amplitude=C.NOISE_AMPLITUDE, noise_scale=C.NOISE_SCALE_M, noise_seed=0, density=None):
    """Full 3-D extinction [1/m] with noise or with the field ``density`` (a
    :class:`plugins.density_field.DensityField`), float64, 0 outside the box (the plugin's)."""
    x, y, z = (np.asarray(a, dtype=np.float64) for a in np.broadcast_arrays(x, y, z))
    smooth = extinction_profile(z, 1.0, bottom, top, profile, scale_height, edge_width)
    inside = (np.abs(x) <= extent) & (np.abs(y) <= extent)
    f = np.where(inside, smooth, 0.0)
    if noise_amplitude:
        f = f * (1.0 + noise_amplitude * Noise(noise_scale, noise_seed)(np, x, y, z))
    if density is not None:
        f = f * density.lookup(np, x, y, z)
    sig = np.asarray(sigma_t, dtype=np.float64)
    return f[..., None] * sig if sig.ndim else f * sig


# --- The Mitsuba plugin ------------------------------------------------------------
def _color(props, name, default):
    """Read a float or an RGB property as a 3-tuple of floats."""
    if name not in props:
        return (float(default),) * 3
    value = props[name]
    if isinstance(value, (int, float)):
        return (float(value),) * 3
    try:
        rgb = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"hazeslab: {name}={value!r} must be a float or an RGB value") from exc
    if len(rgb) != 3:
        raise ValueError(f"hazeslab: {name}={value!r} must have 3 channels")
    return rgb


def _float(props, name, default):
    return float(props[name]) if name in props else float(default)


def _string(props, name, default=""):
    return str(props[name]).strip() if name in props else default


def density_from_props(props, extent, zmin, zmax, noise_amplitude):
    """The :class:`~plugins.density_field.DensityField` that the properties
    ``density_file`` (empty: none), ``density_period`` (``"PX, PY"`` [m], empty: the field
    spans the box) and ``density_filter`` ask for, or None; ValueError in one line."""
    path = _string(props, "density_file")
    period = parse_period(_string(props, "density_period"))
    filt = check_filter(_string(props, "density_filter", FILTERS[0]))
    if not path:
        if period is not None:
            raise ValueError(f"hazeslab: density_period={period} needs a density_file")
        return None
    if noise_amplitude:
        raise ValueError(f"hazeslab: density_file with noise_amplitude={noise_amplitude:g}: give the field or "
                         "the noise, not both")
    return field_for_box(load_density(path), extent, zmin, zmax, period, filt)


def _make_class(mi):
    """The ``hazeslab`` class for the Mitsuba module ``mi`` (its variant already set).

    Longer than this code base's 80 lines on purpose: the class must be defined inside a
    function, because its base ``mi.Medium`` exists only once the variant is set; its
    methods are short and each delegates to the module-level profile functions."""
    import drjit as dr  # noqa: PLC0415 - Dr.Jit is loaded once mi's variant is set

    class HazeSlab(mi.Medium):
        """See the module docstring; properties as in ``docs/DESIGN.md``."""

        def __init__(self, props):
            mi.Medium.__init__(self, props)
            self.sigma_t0 = _color(props, "sigma_t", 1.0 / C.MEAN_FREE_PATH_M)
            self.albedo = _color(props, "albedo", C.ALBEDO)
            if any(not (math.isfinite(s) and s >= 0) for s in self.sigma_t0):
                raise ValueError(f"hazeslab: sigma_t={self.sigma_t0!r} must be finite and >= 0")
            if any(not (0.0 <= a <= 1.0) for a in self.albedo):
                raise ValueError(f"hazeslab: albedo={self.albedo!r} must lie in [0, 1]")
            self.slab = SlabParams(
                bottom=_float(props, "bottom", 0.0),
                top=_float(props, "top", C.LAYER_TOP_M),
                extent=_float(props, "extent", C.LATERAL_EXTENT_M),
                profile=props["profile"] if "profile" in props else C.PROFILE,
                scale_height=_float(props, "scale_height", C.SCALE_HEIGHT_M),
                edge_width=_float(props, "edge_width", C.EDGE_WIDTH_M),
            )
            self.noise_amplitude = _float(props, "noise_amplitude", C.NOISE_AMPLITUDE)
            if not 0.0 <= self.noise_amplitude < 1.0:
                raise ValueError(f"hazeslab: noise_amplitude={self.noise_amplitude!r} must lie in [0, 1)")
            self.noise_scale = _float(props, "noise_scale", C.NOISE_SCALE_M)
            if not (math.isfinite(self.noise_scale) and self.noise_scale > 0):
                raise ValueError(f"hazeslab: noise_scale={self.noise_scale!r} must be > 0")
            self.noise_seed = int(props["noise_seed"]) if "noise_seed" in props else 0
            if self.noise_seed < 0:
                raise ValueError(f"hazeslab: noise_seed={self.noise_seed!r} must be >= 0")
            self.majorant_mode = props["majorant"] if "majorant" in props else "segment"
            if self.majorant_mode not in MAJORANT_MODES:
                raise ValueError(f"hazeslab: majorant={self.majorant_mode!r} is not one of {MAJORANT_MODES}")
            self.noise = Noise(self.noise_scale, self.noise_seed)
            self.zmin, self.zmax = slab_box(self.slab.bottom, self.slab.top, self.slab.extent,
                                            self.slab.profile, self.slab.edge_width)
            e = self.slab.extent
            self.bbox = mi.BoundingBox3f(mi.ScalarPoint3f(-e, -e, self.zmin), mi.ScalarPoint3f(e, e, self.zmax))
            self._shape = PROFILES[self.slab.profile]
            # (1 + A) bounds the noise factor; MAJORANT_SAFETY absorbs float32 rounding.
            self.field = density_from_props(props, e, self.zmin, self.zmax, self.noise_amplitude)
            self.bound = (1.0 + self.noise_amplitude) * (1.0 + MAJORANT_SAFETY)
            if self.field is not None:  # the voxels as Dr.Jit gathers them; the bound times max d
                self.field_flat = mi.Float(self.field.flat.astype(np.float32))
                self.bound *= self.field.max
            self.m_is_homogeneous = False
            self.m_has_spectral_extinction = len(set(self.sigma_t0)) > 1
            self._segment_shape = None  # set by intersect_aabb, read by the next two calls

        # --- geometry: a tight box, and the segment majorant ----------------------
        def intersect_aabb(self, ray):
            hit, mint, maxt = self.bbox.ray_intersect(ray)
            if self.majorant_mode == "segment":
                t0 = dr.maximum(mint, 0.0)
                t1 = dr.minimum(maxt, ray.maxt)
                z0 = ray.o.z + t0 * ray.d.z
                z1 = ray.o.z + t1 * ray.d.z
                z_low = dr.select(ray.d.z >= 0.0, z0, z1)
                z_low = dr.select(dr.isfinite(z_low), z_low, self.zmin)
                z_low = dr.clip(z_low, self.zmin, self.zmax)
                self._segment_shape = self._shape(dr, z_low, self.slab) * self.bound
            return hit, mint, maxt

        def _majorant_shape(self):
            if self.majorant_mode == "segment" and self._segment_shape is not None:
                return self._segment_shape
            return mi.Float(self.bound)

        def get_majorant(self, mei, active=True):
            return mi.UnpolarizedSpectrum(self.sigma_t0) * self._majorant_shape()

        # --- local coefficients --------------------------------------------------
        def density(self, p, active=True):
            """Relative density ``f(z) (1 + A n(p))`` or ``f(z) d(p)`` at points ``p`` (Dr.Jit)."""
            f = self._shape(dr, p.z, self.slab)
            if self.noise_amplitude:
                f = f * (1.0 + self.noise_amplitude * self.noise(dr, p.x, p.y, p.z))
            if self.field is not None:
                f = f * self.field_value(p, active)
            return f

        def field_value(self, p, active=True):
            """The field ``d(p)`` at points ``p`` (Dr.Jit; the module's one lookup)."""
            return self.field.lookup(dr, p.x, p.y, p.z, self.field_flat, active)

        def get_scattering_coefficients(self, mei, active=True):
            sigma_t0 = mi.UnpolarizedSpectrum(self.sigma_t0)
            sigma_t = sigma_t0 * self.density(mei.p, active)
            sigma_s = sigma_t * mi.UnpolarizedSpectrum(self.albedo)
            sigma_n = sigma_t0 * self._majorant_shape() - sigma_t
            return sigma_s, sigma_n, sigma_t

        def _field_text(self):
            f = self.field
            if f is None:
                return "none"
            lay = f"period {f.size[0]:g} x {f.size[1]:g} m" if f.periodic else "spanning the box"
            return f"{f.shape_xyz} voxels (x, y, z), {lay}, {f.filter}, max {f.max:g}"

        def traverse(self, callback):
            pass

        def parameters_changed(self, keys=None):
            pass

        def to_string(self):
            s = self.slab
            return (
                "HazeSlab[\n"
                f"  sigma_t = {self.sigma_t0} 1/m at z = bottom,\n"
                f"  albedo = {self.albedo},\n"
                f"  bottom = {s.bottom} m, top = {s.top} m, box z = [{self.zmin}, {self.zmax}] m,\n"
                f"  extent = {s.extent} m,\n"
                f"  profile = {s.profile!r}, scale_height = {s.scale_height} m, edge_width = {s.edge_width} m,\n"
                f"  noise_amplitude = {self.noise_amplitude}, noise_scale = {self.noise_scale} m, "
                f"noise_seed = {self.noise_seed},\n"
                f"  density field = {self._field_text()},\n"
                f"  majorant = {self.majorant_mode!r},\n"
                f"  phase = {self.phase_function()}\n"
                "]"
            )

    return HazeSlab


_CLASS = None


def register(mi) -> None:
    """Register ``hazeslab`` with the Mitsuba module ``mi`` (its variant set; called by
    :func:`plugins.register_all`)."""
    global _CLASS
    if _CLASS is None:
        _CLASS = _make_class(mi)
    mi.register_medium("hazeslab", lambda props: _CLASS(props))
