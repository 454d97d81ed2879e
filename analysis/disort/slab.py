"""The slab DISORT solves, and the closed forms added at each pixel's own direction: the
Henyey-Greenstein phase function and the single-scattered sun."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Discrete-ordinate streams (docs/PHYSICS.md: 32 were off by 0.46 % at exact backscatter with
#: g = 0.85, 64 agreed with 128 to 7e-6) [1].
DEFAULT_STREAMS = 64


#: HG Legendre moments ``g^l`` are passed while ``|g|^l`` exceeds this; they give the
#: solver's TMS/IMS correction its exact phase function [1].
MOMENT_TOL = 1e-12


#: Upper bound on the number of phase moments (``|g| < 0.993`` stays below it) [1].
MAX_MOMENTS = 4096


@dataclass(frozen=True)
class Slab:
    """One homogeneous plane-parallel layer and its lighting (validated on construction).

    ``ValueError`` names the bad field and its value.
    """

    tau: float  #: total vertical optical depth, top tau = 0 to ground tau = tau [1]
    albedo: float  #: single-scattering albedo w in [0, 1] (1 allowed) [1]
    g: float  #: Henyey-Greenstein asymmetry, |g| < 1 [1]
    sun_elevation_deg: float  #: sun elevation above the horizon, (0, 90] [deg]
    sun_irradiance: float  #: E on a plane normal to the beam (Mitsuba ``directional``) [W m^-2]
    sky_radiance: float  #: isotropic radiance on the layer top from above (Mitsuba ``constant``) [W m^-2 sr^-1]
    ground_albedo: float  #: Lambertian ground below the layer, in [0, 1] [1]
    streams: int = DEFAULT_STREAMS  #: discrete-ordinate streams, even and >= 4 [1]

    def __post_init__(self):
        def bad(name, why):
            raise ValueError(f"Slab.{name}={getattr(self, name)!r}: {why}")

        for name in ("tau", "albedo", "g", "sun_elevation_deg", "sun_irradiance", "sky_radiance",
                     "ground_albedo"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                bad(name, "must be a real number")
            if not math.isfinite(v):
                bad(name, "must be finite")
        if self.tau < 0:
            bad("tau", "must be >= 0")
        if not 0.0 <= self.albedo <= 1.0:
            bad("albedo", "must lie in [0, 1]")
        if not abs(self.g) < 1.0:
            bad("g", "must satisfy |g| < 1")
        if not 0.0 < self.sun_elevation_deg <= 90.0:
            bad("sun_elevation_deg", "must lie in (0, 90]")
        for name in ("sun_irradiance", "sky_radiance"):
            if getattr(self, name) < 0:
                bad(name, "must be >= 0")
        if not 0.0 <= self.ground_albedo <= 1.0:
            bad("ground_albedo", "must lie in [0, 1]")
        if isinstance(self.streams, bool) or not isinstance(self.streams, (int, np.integer)):
            bad("streams", "must be an integer")
        if self.streams < 4 or self.streams % 2:
            bad("streams", "must be even and >= 4")

    @property
    def mu0(self) -> float:
        """Cosine of the sun's zenith angle, ``sin(elevation)`` [1]."""
        return math.sin(math.radians(self.sun_elevation_deg))


def hg_phase(cos_theta, g: float) -> np.ndarray:
    """Henyey-Greenstein phase function normalised to 1 over the sphere [sr^-1]:
    ``p = (1 - g^2) / (4 pi (1 + g^2 - 2 g cos Theta)^1.5)``."""
    c = np.asarray(cos_theta, dtype=np.float64)
    return (1.0 - g * g) / (4.0 * math.pi * (1.0 + g * g - 2.0 * g * c) ** 1.5)


def _relexp(x: np.ndarray) -> np.ndarray:
    """``(1 - exp(-x)) / x`` for x >= 0, exact as x -> 0."""
    x = np.asarray(x, dtype=np.float64)
    small = x < 1e-300
    safe = np.where(small, 1.0, x)
    return np.where(small, 1.0, -np.expm1(-safe) / safe)


def beam_path_factor(tau, total, mu_d, mu0: float) -> np.ndarray:
    """Depth integral of the attenuated beam along the line of sight [1]:
    ``G = int exp(-t/mu0) exp(-|tau - t|/|mu_d|) dt/|mu_d|`` over the upstream path.

    Upward propagation (``mu_d > 0``, from the ground ``total`` up to ``tau``):
    ``G = mu0/(mu0 + mu) (exp(-tau/mu0) - exp(-total/mu0 - (total - tau)/mu))``.
    Downward (``mu_d < 0``, from the top): ``G = (exp(-tau/mu0) - exp(-tau/|mu|)) /
    (1 - |mu|/mu0)``, written as ``tau/|mu| exp(-min(1/mu0, 1/|mu|) tau) relexp(|1/|mu| -
    1/mu0| tau)`` so that ``|mu| -> mu0`` and ``|mu| -> 0`` (limit ``exp(-tau/mu0)``) are exact.
    """
    tau, total, mu_d = (np.asarray(a, dtype=np.float64) for a in (tau, total, mu_d))
    a = 1.0 / mu0
    m = np.maximum(np.abs(mu_d), 1e-300)
    b = 1.0 / m
    with np.errstate(over="ignore"):
        up = mu0 / (mu0 + m) * (np.exp(-tau * a) - np.exp(-total * a - (total - tau) * b))
        down = b * tau * np.exp(-np.minimum(a, b) * tau) * _relexp(np.abs(b - a) * tau)
    return np.where(mu_d > 0, up, down)


def single_scatter(slab: Slab, tau, mu_d, phi_deg, scale: float = 0.0) -> np.ndarray:
    """Sun light scattered once, at depth ``tau`` propagating along ``(mu_d, phi)``:
    ``I1 = E w / (1 - f w) p(Theta) G(tau', mu_d)`` with ``tau' = (1 - f w) tau``
    (:func:`beam_path_factor`), ``cos Theta = -mu0 mu_d + sqrt(1 - mu0^2)
    sqrt(1 - mu_d^2) cos phi`` and ``f = scale`` the delta-M forward fraction. ``f = 0`` is
    the exact single scattering; ``f = g^streams`` is the solver's TMS term (Nakajima and
    Tanaka 1988), which this module subtracts from and adds back to the solver's table.
    Units of E per steradian."""
    s = slab
    mu0 = s.mu0
    mu_d = np.asarray(mu_d, dtype=np.float64)
    shrink = 1.0 - scale * s.albedo
    cos_t = (-mu0 * mu_d + math.sqrt(max(0.0, 1.0 - mu0 * mu0)) * np.sqrt(np.clip(1.0 - mu_d * mu_d, 0.0, 1.0))
             * np.cos(np.radians(phi_deg)))
    G = beam_path_factor(shrink * np.asarray(tau, dtype=np.float64), shrink * s.tau, mu_d, mu0)
    return s.sun_irradiance * s.albedo / shrink * hg_phase(cos_t, s.g) * G
