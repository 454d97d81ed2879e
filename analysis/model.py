"""Renk (2011), "Rendering light propagation in an optically thick medium": the model.

CONTRACT (shared by calibration, model images and the report). Pure, vectorised
numpy functions of any array shape; they compute in the floating type of their inputs
(float64 normally; float32 works and is tested). Equation numbers are the paper's.
Lengths in metres, radiance in the scene's units.

Physical sign convention: ``dz(t) = (h - z_eye) - t * sin(phi)`` at distance ``t``
along a ray of elevation ``phi`` (positive looking up): looking up brings a point
nearer the layer top. The paper prints ``+`` (section 4); that is a slip.

The layer is the slab ``0 <= z <= h``, laterally infinite. A ray meets it on one
interval ``[t0, t1]`` (:func:`haze_interval`); only that part attenuates (2) and
gathers stray light (7)/(8). Rays that never enter it (eye above looking up, or a
surface hit before the layer) are the optically thin limit: pixel = direct, and no
haze term is evaluated for them (boolean masks).

Stability: the closed form of (7) is written with ``relexp(x) = (1 - e^-x)/x`` through
``expm1`` (exact as ``k = 1/lambda - delta sin(phi) -> 0``), and in log space where
the exponential grows (``k < 0``: the exponent is then ``-delta dz_end - d/lambda``,
a sum of two non-positive terms, so nothing overflows or cancels). ``d = inf`` (a
horizontal ray in the layer with no surface) gives ``T = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis import constants as C

from .layer import (  # noqa: F401 - the model's closed forms, re-exported as model.*
    Segment,
    as_float,
    haze_interval,
    haze_segment,
    inscattered,
    light_profile,
    relexp,
    transmission,
)
from .layer import log_inscatter, log_one_minus_t


@dataclass(frozen=True)
class Geometry:
    """Per-pixel view geometry of one scene and camera (arrays of shape (H, W)).

    Produced once per scene by :mod:`hazestudy.engines.geometry` (Mitsuba ray casts that pass
    through null-BSDF medium boxes) and reused for every parameter set a fit tries.
    Any array shape ``S`` works in place of (H, W); ``albedo`` is ``S + (3,)``.
    """

    layer_top: float  #: h, height of the layer top [m]
    eye_z: float  #: eye height above ground [m]
    sin_phi: np.ndarray  #: (H, W) sine of the view elevation, + looking up
    distance: np.ndarray  #: (H, W) distance to the first real surface [m]; inf for sky
    surface_z: np.ndarray  #: (H, W) height of that surface [m]; nan for sky
    albedo: np.ndarray  #: (H, W, 3) Lambertian albedo of that surface; 0 for sky
    sky: np.ndarray  #: (H, W) bool, the ray leaves the scene
    sky_radiance: np.ndarray  #: (3,) radiance of the sky dome
    #: (H, W) bool or None: the pixel footprint straddles an edge (sub-pixel rays
    #: disagree); calibration should leave these pixels out.
    mixed: np.ndarray | None = field(default=None, compare=False)
    #: Optional, for the corrected methods (:mod:`analysis.corrected.methods`): (H, W, 3) unit view
    #: direction (z up), (H, W, 3) unit surface normal (0 for sky), (3,) unit vector to the sun.
    view_dir: np.ndarray | None = field(default=None, compare=False)
    normal: np.ndarray | None = field(default=None, compare=False)
    sun_dir: np.ndarray | None = field(default=None, compare=False)


@dataclass(frozen=True)
class HazeParams:
    """Parameters of the model (what calibration infers).

    Validated on construction: ``ValueError`` names the bad parameter. Float arrays
    keep their type (float32 parameters give a float32 evaluation).
    """

    mfp: np.ndarray  #: (3,) lambda, mean free path per RGB channel [m], > 0
    delta: float  #: decay constant of the light profile (6) [1/m], >= 0
    n0: np.ndarray  #: (3,) mean radiance at the layer top (and above it), >= 0
    a: float  #: Weber-Fechner parameter (9) [1], >= 0

    def __post_init__(self):
        for name, shape in (("mfp", (3,)), ("n0", (3,)), ("delta", ()), ("a", ())):
            value = as_float(getattr(self, name))
            try:
                value = np.broadcast_to(value, shape).copy()
            except ValueError:
                raise ValueError(f"HazeParams.{name} must have shape {shape}, not {value.shape}") from None
            if not np.all(np.isfinite(value)):
                raise ValueError(f"HazeParams.{name} must be finite, got {value.tolist()}")
            object.__setattr__(self, name, value)
        if np.any(self.mfp <= 0):
            raise ValueError(f"HazeParams.mfp (lambda) must be > 0, got {self.mfp.tolist()}")
        for name in ("n0", "delta", "a"):
            if np.any(getattr(self, name) < 0):
                raise ValueError(f"HazeParams.{name} must be >= 0, got {getattr(self, name).tolist()}")

    @classmethod
    def from_dict(cls, d: dict) -> "HazeParams":
        """The inverse of :meth:`as_dict` (scalars broadcast to the channels; validated)."""
        missing = {"mfp", "delta", "n0", "a"} - set(d)
        if missing:
            raise ValueError(f"HazeParams needs {sorted(missing)}; got keys {sorted(d)}")
        return cls(mfp=d["mfp"], delta=d["delta"], n0=d["n0"], a=d["a"])

    def as_dict(self) -> dict:
        """JSON-ready ``{"mfp": [r, g, b], "delta": x, "n0": [r, g, b], "a": x}``."""
        return {"mfp": self.mfp.tolist(), "delta": float(self.delta), "n0": self.n0.tolist(), "a": float(self.a)}


# --- Methods -----------------------------------------------------------------------------


class Method:
    """One way to evaluate a pixel that enters the haze; subclasses change the terms.

    Arrays are (n, 1) per ray and (3,) per channel, giving (n, 3). ``seg`` holds
    (n, 1) columns of a :class:`Segment`.
    """

    name = ""
    #: Lower clamp of the Weber-Fechner factor (9).
    wf_clamp = 0.0

    def transmission(self, seg, p):
        return transmission(seg.length, p.mfp)

    def log_stray_ratio(self, seg, p):
        """``ln(N_stray / N0)`` per channel."""
        raise NotImplementedError

    def stray_term(self, seg, p, t):
        """The additive linear term ``(1 - T) N_stray``."""
        with np.errstate(over="ignore"):
            return (1 - t) * p.n0 * np.exp(self.log_stray_ratio(seg, p))

    def a(self, p):
        return p.a

    def display_term(self, seg, p, t):
        """The additive term of the display, ``(1 - T) S_shown`` (docs/PHYSICS.md, 3.6): the
        haze colour (9) ``N0 max(1 + a ln(N_stray/N0), clamp)`` shown as the stray radiance
        it stands for on the Weber-Fechner scale it was written on."""
        return (1 - t) * p.n0 * np.exp(self.shown_log_ratio(self.log_stray_ratio(seg, p), p))

    def wf_factor(self, log_ratio, p):
        """Eq. (9): ``max(1 + a ln(N_stray/N0), clamp)``; never negative."""
        # ln(N_stray/N0) = -inf (light underflowed) with a = 0 is a factor of 1, not NaN
        log_ratio = np.maximum(log_ratio, -np.finfo(np.result_type(log_ratio)).max)
        return np.maximum(1 + self.a(p) * log_ratio, self.wf_clamp)

    def shown_log_ratio(self, log_ratio, p):
        """``ln(S_shown/N0)``: the haze colour (9) read back on its own Weber-Fechner scale,
        ``(max(1 + a ln r, clamp) - 1) / a = max(ln r, (clamp - 1) / a)`` (exact in this
        form; ``a -> 0`` is its limit ``ln r``). ``a`` acts only through the clamp's floor."""
        a = np.asarray(self.a(p), dtype=np.result_type(log_ratio))
        with np.errstate(divide="ignore", over="ignore"):  # a subnormal a: the floor is -inf
            floor = np.where(a > 0, (self.wf_clamp - 1.0) / np.where(a > 0, a, 1.0), -np.inf)
        return np.maximum(log_ratio, floor)


class Exact(Method):
    """Closed form of (7) with the 1/lambda weight; pixel = ``T direct + I``."""

    name = "exact"

    def log_stray_ratio(self, seg, p):
        # ln(I / (N0 (1 - T))); d > 0 on entered rays, so 1 - T > 0
        log_i = log_inscatter(seg.dz0, seg.dz_end, seg.length, seg.sin_phi, p.mfp, p.delta)
        return log_i - log_one_minus_t(seg.length, p.mfp)

    def stray_term(self, seg, p, t):
        return inscattered(seg.dz0, seg.dz_end, seg.length, seg.sin_phi, p.mfp, p.delta, p.n0)


class Paper(Method):
    """Approximation (8): ``N_stray = N`` at one lambda along the in-haze path, or at
    its end (layer edge or terrain) whichever comes first; pixel =
    ``T direct + (1 - T) N_stray``."""

    name = "paper"

    def log_stray_ratio(self, seg, p):
        # where the path ends first, its end depth is known exactly (0 at the top)
        dz = np.where(p.mfp < seg.length, seg.dz0 - seg.sin_phi * p.mfp, seg.dz_end)
        return -p.delta * np.maximum(dz, 0)

class Simulator(Paper):
    """The flight simulator's shaders (docs/PHYSICS.md): (8) for the stray light, transmission
    ``exp(-t - t^4)`` with ``t = SIMULATOR_T_FACTOR d / V``, ``V = KOSCHMIEDER lambda``,
    and the Weber-Fechner factor with the hard-coded ``a = SIMULATOR_A`` (``params.a``
    is ignored) clamped below at ``SIMULATOR_WF_CLAMP``."""

    name = "simulator"
    wf_clamp = C.SIMULATOR_WF_CLAMP
    t_factor, koschmieder = C.SIMULATOR_T_FACTOR, C.KOSCHMIEDER

    def transmission(self, seg, p):
        with np.errstate(over="ignore"):  # t -> inf is T = 0
            t = self.t_factor * seg.length / (self.koschmieder * p.mfp)
            return np.exp(-t - t**4)

    def a(self, p):
        return C.SIMULATOR_A


#: Method name -> implementation; iterate for the names (``"exact" in METHODS``).
#: The paper's family (HazeParams; calibration and the report iterate it).
METHODS: dict[str, Method] = {m.name: m for m in (Exact(), Paper(), Simulator())}
# the corrected methods need the classes above only by name (no import cycle)
from analysis.corrected.methods import CORRECTED_METHODS  # noqa: E402
from analysis.corrected.patchy import PATCHY_METHODS  # noqa: E402

#: Every method :func:`radiance` accepts: the paper's and the corrected ones.
ALL_METHODS: dict = {**METHODS, **CORRECTED_METHODS}


def _method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        if name in CORRECTED_METHODS or name in PATCHY_METHODS:
            raise ValueError(f"method {name!r} has only radiance(), with ScenePhysics or PatchyPhysics params") from None
        raise ValueError(f"unknown method {name!r}; choose from {sorted(ALL_METHODS)}") from None


# --- Images ----------------------------------------------------------------------------


def direct_radiance(geometry: Geometry, params: HazeParams) -> np.ndarray:
    """Radiance of what each pixel sees before the haze acts on it (S + (3,)).

    The model knows only its own light field: a Lambertian surface at height ``z`` in
    a diffuse field of mean radiance ``N`` receives irradiance ``pi N`` and reflects
    ``albedo * N(z)``, with ``N`` from (6) inside the layer and ``N0`` above it; a sky
    pixel gives ``sky_radiance``. (A real surface above the layer, lit by sun and sky,
    reflects ``albedo (E_sun sin(elev) + pi L_sky)/pi``, which is ``albedo * N0`` for the
    physical N0 of :func:`physical_params`.)
    """
    g = geometry
    dz = np.where(g.sky, 0, g.layer_top - np.nan_to_num(g.surface_z))
    lit = g.albedo * light_profile(dz[..., None], params.n0, params.delta)
    return np.where(g.sky[..., None], np.asarray(g.sky_radiance, dtype=lit.dtype), lit)


def _validate(geometry: Geometry):
    g = geometry
    if not (np.isfinite(g.layer_top) and g.layer_top > 0):
        raise ValueError(f"Geometry.layer_top must be finite and > 0, got {g.layer_top}")
    if not (np.isfinite(g.eye_z) and g.eye_z >= 0):
        raise ValueError(f"Geometry.eye_z must be finite and >= 0, got {g.eye_z}")
    if np.isnan(g.sin_phi).any() or np.any(np.abs(g.sin_phi) > 1):
        raise ValueError("Geometry.sin_phi must lie in [-1, 1] (no NaN)")
    if np.isnan(g.distance).any() or np.any(g.distance < 0):
        raise ValueError("Geometry.distance must be >= 0 (inf for sky, no NaN)")


@dataclass(frozen=True)
class Components:
    """The terms of each pixel: ``pixel = T * direct + (1 - T) * stray``."""

    direct: np.ndarray  #: S + (3,) radiance of the object or sky
    transmission: np.ndarray  #: S + (3,) T of the in-haze part (1 where not entered)
    stray: np.ndarray  #: S + (3,) N_stray, the average stray light (0 where not entered)
    log_stray_ratio: np.ndarray  #: S + (3,) ln(N_stray/N0) (0 where not entered)
    entered: np.ndarray  #: S bool


def components(geometry: Geometry, params: HazeParams, method: str = "exact") -> Components:
    """All terms of :func:`radiance` for inspection (and the report's error maps)."""
    m = _method(method)
    _validate(geometry)
    direct = direct_radiance(geometry, params)
    seg = ray_segments(geometry)
    t = m.transmission(seg, params)
    log_r = m.log_stray_ratio(seg, params)
    shape = direct.shape
    out_t = np.ones(shape, direct.dtype)
    out_s = np.zeros(shape, direct.dtype)
    out_l = np.zeros(shape, direct.dtype)
    out_t[seg.entered] = t
    with np.errstate(over="ignore"):
        out_s[seg.entered] = params.n0 * np.exp(log_r)
    out_l[seg.entered] = log_r
    return Components(direct, out_t, out_s, out_l, seg.entered)


def _columns(seg: Segment) -> Segment:
    return Segment(seg.entered, *(x[:, None] for x in (seg.length, seg.dz0, seg.dz_end, seg.sin_phi)))


def radiance(geometry: Geometry, params, method: str = "exact") -> np.ndarray:
    """Linear radiance image S + (3,): ``T * direct + (1 - T) * N_stray`` (section 4).

    ``exact``: ``T * direct + I`` with ``I`` from (7) (:func:`inscattered`); ``paper``:
    (8); ``simulator``: see :class:`Simulator`. Pixels that never enter the haze are
    ``direct`` and cost no haze terms. The corrected methods of :data:`CORRECTED_METHODS`
    (``table``, ``twostream``) take an :class:`analysis.corrected.physics.ScenePhysics` as ``params`` instead,
    those of :data:`PATCHY_METHODS` (``effective``, ``column``) an
    :class:`analysis.corrected.patchy.PatchyPhysics`.
    """
    if method in CORRECTED_METHODS or method in PATCHY_METHODS:
        m = CORRECTED_METHODS.get(method) or PATCHY_METHODS[method]
        if not isinstance(params, m.params_type):
            raise ValueError(f"method {method!r} takes {m.params_type.__name__} params, not {type(params).__name__}")
        return m.radiance(geometry, params)
    return method_radiance(_method(method), geometry, params)


def _pixels(m: Method, geometry: Geometry, params: HazeParams, haze_term) -> np.ndarray:
    """The image of one parameter set: :func:`compose` on the geometry's segments."""
    _validate(geometry)
    g = geometry
    seg = ray_segments(g)
    return compose(m, seg, direct_radiance(g, params), params, haze_term)


def ray_segments(geometry: Geometry) -> Segment:
    """The in-haze segments of a geometry's rays as (n, 1) columns (what the methods take);
    they depend on the geometry only, so a caller evaluating many parameter sets (the
    calibration) computes them once."""
    g = geometry
    return _columns(haze_segment(g.eye_z, g.sin_phi, g.distance, g.layer_top))


def compose(m: Method, seg: Segment, direct: np.ndarray, params, haze_term) -> np.ndarray:
    """The pixel body of every image: ``T * direct + haze_term(seg, params, T)`` on the rays
    that enter the haze, ``direct`` elsewhere (no haze term evaluated there).

    ``direct`` is ``(..., S, 3)``: leading axes (the calibration's walkers) broadcast with
    ``params`` arrays shaped ``(..., 1, 3)``; ``seg.entered`` has the shape ``S``."""
    t = m.transmission(seg, params)
    out = direct.copy()
    e = seg.entered
    out[..., e, :] = t * direct[..., e, :] + haze_term(seg, params, t)
    return out


def method_radiance(m: Method, geometry: Geometry, params: HazeParams) -> np.ndarray:
    """:func:`radiance` for a :class:`Method` object (also one outside :data:`METHODS`)."""
    return _pixels(m, geometry, params, m.stray_term)


def display(geometry: Geometry, params: HazeParams, method: str = "exact") -> np.ndarray:
    """The radiance the Weber-Fechner display (eqs. 9/10) shows, S + (3,): the one display
    model of docs/PHYSICS.md (3.6), in the units of ``N0``.

    Pixel ``T * direct + (1 - T) * S_shown``: the transmitted direct term is a radiance and
    is shown as one; the haze colour ``N0 max(1 + a ln(N_stray/N0), clamp)`` (clamp 0 for
    ``exact`` and ``paper``, ``SIMULATOR_WF_CLAMP`` for ``simulator``) is a value on the
    Weber-Fechner lightness scale anchored at ``N0`` and shows the stray radiance it stands
    for there, ``S_shown = max(N_stray, N0 e^((clamp - 1)/a))``. So the display equals
    :func:`radiance` wherever the factor is not clamped, and ``a`` acts only through the
    clamp's floor. ``N_stray`` is the path average ``I/(1 - T)`` for ``exact`` and (8)
    otherwise; with (6), ``ln(N_stray/N0) = -delta dz``, so the haze colour is (10) with
    ``a delta`` in place of the paper's ``a / lambda``.
    """
    m = _method(method)
    return _pixels(m, geometry, params, m.display_term)


# --- Physical defaults ----------------------------------------------------------------------


def diffusion_sigma_tr(sigma_t, albedo, g):
    """Diffusion theory's attenuation ``sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s (1 - g)))``.

    ``sigma_t`` [1/m] extinction, ``albedo`` single-scattering albedo in [0, 1], ``g``
    Henyey-Greenstein asymmetry in (-1, 1); ``sigma_a = (1 - albedo) sigma_t``,
    ``sigma_s = albedo sigma_t``. Deep in a thick layer the light falls off as
    ``exp(-sigma_tr dz)`` (docs/PHYSICS.md); 0 for albedo 1 (the profile turns linear).
    """
    sigma_t, albedo, g = (as_float(x) for x in (sigma_t, albedo, g))
    if np.any(~np.isfinite(sigma_t) | (sigma_t < 0)):
        raise ValueError(f"sigma_t must be finite and >= 0, got {sigma_t}")
    if np.any(~(albedo >= 0) | ~(albedo <= 1)):
        raise ValueError(f"albedo must lie in [0, 1], got {albedo}")
    if np.any(~(g > -1) | ~(g < 1)):
        raise ValueError(f"g must lie in (-1, 1), got {g}")
    sigma_a = (1 - albedo) * sigma_t
    sigma_s = albedo * sigma_t
    return np.sqrt(3 * sigma_a * (sigma_a + sigma_s * (1 - g)))


#: Keys of a scene's parameter dict that :func:`physical_params` reads, with the
#: default used when a key is absent.
PHYSICAL_KEYS = {
    "mfp": C.MEAN_FREE_PATH_M,
    "sun_elevation": C.SUN_ELEVATION_DEG,
    "sun_irradiance": C.SUN_IRRADIANCE,
    "sky_radiance": C.SKY_RADIANCE,
}


def physical_params(scene_params: dict | None = None) -> HazeParams:
    """The model's parameters from the scene's physics, before any calibration.

    ``lambda = mfp`` (per channel if the scene gives three), ``delta = 1/lambda`` of
    the first (red) channel (the paper's suggestion; a scalar), ``a = SIMULATOR_A``,
    and ``N0`` = radiance of a white Lambertian surface at the layer top lit by sun and
    sky, ``(E_sun sin(sun_elev) + pi L_sky) / pi``. Missing keys take the defaults of
    :data:`PHYSICAL_KEYS` (from :mod:`analysis.constants`).
    """
    p = dict(PHYSICAL_KEYS)
    p.update({k: v for k, v in (scene_params or {}).items() if k in PHYSICAL_KEYS})
    mfp = np.broadcast_to(np.asarray(p["mfp"], dtype=np.float64), (3,))
    sky = np.broadcast_to(np.asarray(p["sky_radiance"], dtype=np.float64), (3,))
    e_sun = np.broadcast_to(np.asarray(p["sun_irradiance"], dtype=np.float64), (3,))
    elev = np.radians(float(p["sun_elevation"]))
    n0 = (e_sun * max(np.sin(elev), 0.0) + np.pi * sky) / np.pi
    return HazeParams(mfp=mfp, delta=1.0 / float(mfp[0]), n0=n0, a=C.SIMULATOR_A)
