"""The scene's physics, as the corrected methods need it (:mod:`analysis.corrected.methods`).

The paper's methods (:mod:`analysis.model`) see the haze through four fitted numbers
(:class:`~analysis.model.HazeParams`); the corrected ones need what the reference solves:
the extinction profile, single-scattering albedo, asymmetry, sun, sky and ground.
:class:`ScenePhysics` holds those (validated; ``ValueError`` names the bad field) and
gives the vertical optical depth of a height in closed form for the study's three
profiles (the same definitions as ``plugins.haze_medium``):

* ``uniform``: ``f(z) = 1`` on ``[0, h]``;
* ``exponential``: ``f(z) = exp(-z / H)`` on ``[0, h]``;
* ``soft_top``: ``f(z) = (1 + exp(-h/s)) / (1 + exp((z - h)/s))``, ``s = edge_width /
  SOFT_TOP_EDGE_SCALES``, on ``[0, z_max]`` with ``z_max = h + s ln(1/SOFT_TOP_CUT - 1)``.

Extinction ``sigma_t(z) = f(z) / mfp`` per channel (``mfp`` the mean free path at the
ground). Heights in metres, optical depths dimensionless. Functions compute in the
floating type of ``z`` (float32 in, float32 out), as the shaders do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from analysis import constants as C

#: Profiles with a closed-form optical depth here (the study's three).
PROFILES = ("uniform", "exponential", "soft_top")
#: soft_top's logistic scale s = edge_width / SOFT_TOP_EDGE_SCALES and its cut (the plugin's).
SOFT_TOP_EDGE_SCALES, SOFT_TOP_CUT = C.SOFT_TOP_EDGE_SCALES, C.SOFT_TOP_CUT
_RGB = ("mfp", "albedo", "sky_radiance", "ground_albedo")
_SCALAR = ("g", "layer_top", "scale_height", "edge_width", "sun_elevation_deg", "sun_azimuth_deg", "sun_irradiance")


@dataclass(frozen=True)
class ScenePhysics:
    """Physics of one plane-parallel scene (what :mod:`analysis.disort` solves).

    Per-channel fields are (3,) float64 arrays (a scalar broadcasts); validated on
    construction, ``ValueError`` names the field.
    """

    mfp: np.ndarray  #: (3,) mean free path 1/sigma_t at the ground [m], > 0
    albedo: np.ndarray  #: (3,) single-scattering albedo, in [0, 1]
    g: float  #: Henyey-Greenstein asymmetry, |g| < 1 [1]
    layer_top: float  #: h, nominal layer top [m], > 0
    sun_elevation_deg: float  #: sun elevation, in (0, 90] [deg]
    sun_irradiance: float  #: on a plane normal to the beam [W m^-2], >= 0
    sky_radiance: np.ndarray  #: (3,) isotropic sky on the layer top [W m^-2 sr^-1], >= 0
    ground_albedo: np.ndarray  #: (3,) Lambertian ground, in [0, 1]
    profile: str = "uniform"  #: one of :data:`PROFILES`
    scale_height: float = 50.0  #: H of the exponential profile [m], > 0
    edge_width: float = 5.0  #: soft_top edge width [m], > 0
    sun_azimuth_deg: float = 0.0  #: sun azimuth from +x toward +y [deg]

    def __post_init__(self):
        for name in _RGB:
            try:
                value = np.asarray(getattr(self, name), dtype=np.float64)
                value = np.broadcast_to(value, (3,)).copy()
            except (TypeError, ValueError):
                raise ValueError(f"ScenePhysics.{name} must be a scalar or 3 values, got "
                                 f"{getattr(self, name)!r}") from None
            object.__setattr__(self, name, value)
        for name in _SCALAR:
            value = getattr(self, name)
            try:
                if isinstance(value, (bool, str)) or not np.isscalar(value) and np.ndim(value) != 0:
                    raise TypeError
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"ScenePhysics.{name} must be a real number, got {value!r}") from None
            object.__setattr__(self, name, value)
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "profile" and not np.all(np.isfinite(v)):
                raise ValueError(f"ScenePhysics.{f.name} must be finite, got {np.asarray(v).tolist()}")
        checks = {
            "mfp": np.all(self.mfp > 0), "albedo": np.all((self.albedo >= 0) & (self.albedo <= 1)),
            "g": abs(self.g) < 1, "layer_top": self.layer_top > 0,
            "sun_elevation_deg": 0 < self.sun_elevation_deg <= 90, "sun_irradiance": self.sun_irradiance >= 0,
            "sky_radiance": np.all(self.sky_radiance >= 0),
            "ground_albedo": np.all((self.ground_albedo >= 0) & (self.ground_albedo <= 1)),
            "profile": self.profile in PROFILES, "scale_height": self.scale_height > 0, "edge_width": self.edge_width > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"ScenePhysics.{name}={_show(getattr(self, name))} is out of range")

    @classmethod
    def from_scene_params(cls, p: dict) -> "ScenePhysics":
        """From a scene's parameter dict (``hazestudy.scenes.resolve(kind).params`` or a
        render's metadata ``params``): keys ``mfp``, ``albedo``, ``g``, ``h``, ``profile``,
        ``scale_height``, ``edge_width``, ``sun_elevation``, ``sun_azimuth``,
        ``sun_irradiance``, ``sky_radiance``, ``ground_albedo``."""
        missing = [k for k in ("mfp", "albedo", "g", "h", "sun_elevation", "sun_irradiance", "sky_radiance",
                               "ground_albedo") if k not in p]
        if missing:
            raise ValueError(f"scene parameters lack {missing}")
        return cls(mfp=p["mfp"], albedo=p["albedo"], g=p["g"], layer_top=p["h"],
                   sun_elevation_deg=p["sun_elevation"], sun_irradiance=p["sun_irradiance"],
                   sky_radiance=p["sky_radiance"], ground_albedo=p["ground_albedo"],
                   profile=p.get("profile", "uniform"), scale_height=p.get("scale_height", 50.0),
                   edge_width=p.get("edge_width", 5.0), sun_azimuth_deg=p.get("sun_azimuth", 0.0))

    @property
    def soft_scale(self) -> float:
        """s, the logistic scale of the soft_top edge [m]."""
        return self.edge_width / SOFT_TOP_EDGE_SCALES

    @property
    def box_top(self) -> float:
        """Top of the medium [m]: ``h``, or ``z_max`` for soft_top."""
        if self.profile == "soft_top":
            return self.layer_top + self.soft_scale * math.log(1.0 / SOFT_TOP_CUT - 1.0)
        return self.layer_top

    @property
    def sun_dir(self) -> np.ndarray:
        """(3,) unit vector toward the sun (z up)."""
        e, a = math.radians(self.sun_elevation_deg), math.radians(self.sun_azimuth_deg)
        return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])

    def antiderivative(self, z):
        """``F(z)`` with ``F' = f`` (profile shape, 1 at the ground) [m], in the type of ``z``."""
        z = np.asarray(z)
        one = z.dtype.type(1) if np.issubdtype(z.dtype, np.floating) else 1.0
        if self.profile == "uniform":
            return z * one
        if self.profile == "exponential":
            return -self.scale_height * np.exp(-z * (one / self.scale_height)) * one
        s = self.soft_scale
        norm = 1.0 + math.exp(-self.layer_top / s)
        x = (self.layer_top - z) * (one / s)  # softplus(x) = max(x, 0) + log1p(exp(-|x|))
        return -norm * s * (np.maximum(x, 0) + np.log1p(np.exp(-np.abs(x)))) * one

    def antiderivative_step(self, z, delta):
        """``F(z + delta) - F(z)`` [m] without subtracting two values of ``F`` (``delta``
        of either sign; ``z`` and ``z + delta`` inside the medium), in the type of ``z``.

        The segment of a ray from an eye deep in a thick layer is a tiny difference of two
        large heights: ``F(z_end) - F(z_eye)`` in float32 keeps only ``ulp(z_eye) ~ 2e-4 m``
        of it at 3 km. Written from the lower end ``z_lo`` and the length ``D = |delta|``:
        uniform ``D``; exponential ``exp(-z_lo/H) D relexp(D/H)``; soft_top ``c s
        (sp(a) - sp(a - d))``, ``a = (h - z_lo)/s``, ``d = D/s``, ``sp`` = softplus, as
        ``log1p(sigma(a - d) expm1(d))`` for ``d < 1``, else ``d + sp(-a) - sp(d - a)``
        where ``a - d > 0``, else the plain difference (no cancellation there).
        ``tests/test_shader.py``'s deep layer is what needs it."""
        z, delta = np.asarray(z), np.asarray(delta)
        one = z.dtype.type(1) if np.issubdtype(z.dtype, np.floating) else 1.0
        d_abs = np.abs(delta) * one
        sign = np.where(delta < 0, -one, one)
        if self.profile == "uniform":
            return sign * d_abs
        z_lo = (z + np.minimum(delta, 0)) * one
        if self.profile == "exponential":
            x = d_abs * (one / self.scale_height)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.where(x == 0, one, -np.expm1(-x) / np.where(x == 0, one, x))
            return sign * np.exp(-z_lo * (one / self.scale_height)) * d_abs * rel
        s = self.soft_scale
        norm = 1.0 + math.exp(-self.layer_top / s)
        a, d = (self.layer_top - z_lo) * (one / s), d_abs * (one / s)
        b = a - d
        with np.errstate(over="ignore"):
            small = np.log1p(np.expm1(np.minimum(d, one)) / (1 + np.exp(-b)))
        diff = np.where(b > 0, d + _softplus(-a) - _softplus(-b), _softplus(a) - _softplus(b))
        return sign * (norm * s) * np.where(d < 1, small, diff) * one

    def tau_of_z(self, z, channel: int):
        """Vertical optical depth from height ``z`` [m] up to the top of the medium [1]
        (0 above it, the total at and below the ground), in the type of ``z``."""
        z = np.asarray(z)
        zc = np.clip(z, 0, self.box_top)
        mfp = zc.dtype.type(self.mfp[channel]) if np.issubdtype(zc.dtype, np.floating) else self.mfp[channel]
        return self.antiderivative_step(zc, np.asarray(self.box_top, zc.dtype) - zc) / mfp

    def relative_depth(self, z):
        """``x = tau(z) / tau(0)`` in [0, 1], the same for every channel (only ``mfp``
        differs between them), in the type of ``z``; both from :meth:`antiderivative_step`
        (an eye 3 m below the top of a 3 km exponential layer keeps its depth in float32)."""
        z = np.asarray(z)
        zc = np.clip(z, 0, self.box_top)
        zt = np.asarray(self.box_top, zc.dtype)
        return self.antiderivative_step(zc, zt - zc) / self.antiderivative_step(np.zeros((), zc.dtype), zt)

    def tau_total(self, dtype=np.float64) -> np.ndarray:
        """(3,) vertical optical depth of the whole layer per channel [1]."""
        z = np.zeros((), dtype)
        return np.asarray([self.tau_of_z(z, c) for c in range(3)], dtype)

    def extinction(self, z, channel: int):
        """Extinction ``sigma_t(z)`` [1/m] (0 outside the medium), in the type of ``z``."""
        z = np.asarray(z)
        one = z.dtype.type(1) if np.issubdtype(z.dtype, np.floating) else 1.0
        if self.profile == "uniform":
            f = np.ones_like(z * one)
        elif self.profile == "exponential":
            f = np.exp(-z * (one / self.scale_height))
        else:
            s = self.soft_scale
            f = (1.0 + math.exp(-self.layer_top / s)) / (1 + np.exp(np.minimum((z - self.layer_top) / s, 80)))
        inside = (z >= 0) & (z <= self.box_top)
        return np.where(inside, f * one, 0) / self.mfp[channel]

    def slab(self, channel: int, streams: int = 64):
        """The :class:`analysis.disort.Slab` of one channel (total tau from the profile)."""
        from analysis import disort

        return disort.Slab(tau=float(self.tau_of_z(0.0, channel)), albedo=float(self.albedo[channel]), g=self.g,
                           sun_elevation_deg=self.sun_elevation_deg, sun_irradiance=self.sun_irradiance,
                           sky_radiance=float(self.sky_radiance[channel]),
                           ground_albedo=float(self.ground_albedo[channel]), streams=streams)

    def key(self) -> tuple:
        """Hashable identity (for caches)."""
        return tuple((f.name, tuple(np.atleast_1d(getattr(self, f.name)).tolist())
                      if f.name in _RGB else getattr(self, f.name)) for f in fields(self))


def _softplus(x):
    """``log(1 + exp(x))`` without overflow, in the type of ``x``."""
    return np.maximum(x, 0) + np.log1p(np.exp(-np.abs(x)))


def _show(v):
    return np.asarray(v).tolist() if isinstance(v, np.ndarray) else repr(v)
