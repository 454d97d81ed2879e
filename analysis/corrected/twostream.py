"""``twostream``: a corrected method without a table, the scene slab's light field in closed form.

The diffuse field is the delta-Eddington two-stream solution of the slab (Joseph,
Wiscombe & Weinman 1976; the generic equations of Meador & Weaver 1980), in the scaled
optical depth ``tau' = (1 - w f) tau``, ``f = g^2``, ``w' = (1 - f) w / (1 - w f)``,
``g' = g / (1 + g)``::

    dF_up/dtau' = g1 F_up - g2 F_dn - w' g3 E0 exp(-tau'/mu0)
    dF_dn/dtau' = g2 F_up - g1 F_dn + w' g4 E0 exp(-tau'/mu0)
    g1 = (7 - w'(4 + 3g'))/4, g2 = -(1 - w'(4 - 3g'))/4, g3 = (2 - 3 g' mu0)/4, g4 = 1 - g3

with ``F_dn(0) = pi L_sky`` and a Lambertian ground ``F_up(T) = A (F_dn(T) + mu0 E0
exp(-T'/mu0))``: two modes ``exp(-k tau')`` and ``exp(-k (T' - tau'))``, ``k = sqrt(g1^2 -
g2^2)``, plus the particular solution ``exp(-tau'/mu0)`` (:func:`coefficients`). Its
Eddington radiance ``I0 + I1 mu`` (``I0 = (F_up + F_dn)/2pi``, ``I1 = 3 (F_up - F_dn)/4pi``)
scattered once more, the sun's exact single scattering (unscaled beam, full
Henyey-Greenstein phase function) and the forward-peak light (the scaled beam's excess
over the unscaled one) scattered once more as if collimated give the source along a view
ray ``w`` (unscaled extinction; derivation in docs/PHYSICS.md, 13.1)::

    J(tau) = w E0/4pi P_HG(s.w) [exp(-tau/mu0) + (exp(-tau'/mu0) - exp(-tau/mu0))]
             + w (I0 - g I1 w_z)

a sum of four exponentials in ``tau``, so the path integral ``int J exp(-t) dt`` along
the in-medium segment (:mod:`analysis.corrected.segments`) is closed form. A pixel is ``T L_bg +
int J e^-t dt``: ``L_bg`` a surface's ``albedo/pi E_n`` (``E_n = E0 exp(-tau'/mu0)
max(0, n.s) + F_up (1 - n_z)/2 + F_dn (1 + n_z)/2``), the sky above, or the ground at
infinity below. No free parameters; parameters from :class:`~analysis.corrected.physics.ScenePhysics`.
Near ``w = 1`` the slab's modes become parallel: the scaled albedo is capped at
:data:`MAX_ALBEDO`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.corrected.physics import ScenePhysics
from analysis.corrected.segments import FLAT_MU, pixel_inputs, segment_depths

#: Largest scaled single-scattering albedo (w' = 1 makes the two modes one) [1].
MAX_ALBEDO = 1.0 - 1e-6
#: |1/mu0^2 - k^2| mu0^2 below this: mu0 is moved off the resonance by RESONANCE_SHIFT [1].
RESONANCE = 1e-6
RESONANCE_SHIFT = 1e-4


@dataclass(frozen=True)
class TwoStream:
    """Per-channel (3,) float64 constants of one scene's two-stream solution."""

    scale: np.ndarray  #: s = 1 - w f, tau' = s tau [1]
    k: np.ndarray  #: mode rate in tau' [1]
    gamma1: np.ndarray
    gamma2: np.ndarray
    amp_top: np.ndarray  #: A of exp(-k tau') (F_up, F_dn) = A (g2, g1 + k) [E]
    amp_bottom: np.ndarray  #: B of exp(-k (T' - tau')) (F_up, F_dn) = B (g1 + k, g2) [E]
    c_up: np.ndarray  #: particular F_up = c_up exp(-tau'/mu0) [E]
    c_dn: np.ndarray  #: particular F_dn = c_dn exp(-tau'/mu0) [E]
    tau_scaled: np.ndarray  #: T' of the whole layer [1]
    tau_total: np.ndarray  #: T [1]
    mu0: float  #: cosine of the sun's zenith angle used [1]


def coefficients(physics: ScenePhysics) -> TwoStream:
    """Solve the boundary-value problem of the module docstring per channel (float64)."""
    w, g = physics.albedo, physics.g
    f = g * g
    s = 1.0 - w * f
    ws = np.minimum((1.0 - f) * w / s, MAX_ALBEDO)
    gs = g / (1.0 + g)
    mu0 = math.sin(math.radians(physics.sun_elevation_deg))
    g1, g2 = (7.0 - ws * (4.0 + 3.0 * gs)) / 4.0, -(1.0 - ws * (4.0 - 3.0 * gs)) / 4.0
    k = np.sqrt(g1 * g1 - g2 * g2)
    if np.any(np.abs(1.0 / mu0 ** 2 - k * k) * mu0 ** 2 < RESONANCE):
        mu0 *= 1.0 - RESONANCE_SHIFT
    g3 = (2.0 - 3.0 * gs * mu0) / 4.0
    g4 = 1.0 - g3
    e0, det = physics.sun_irradiance, 1.0 / mu0 ** 2 - k * k
    c_up = -ws * e0 * (g3 * (g1 - 1.0 / mu0) + g2 * g4) / det
    c_dn = -ws * e0 * (g4 * (g1 + 1.0 / mu0) + g2 * g3) / det
    T = physics.tau_total()
    Ts = s * T
    ek, es = np.exp(-k * Ts), np.exp(-Ts / mu0)
    a_g = physics.ground_albedo
    # [top: F_dn(0) = pi L_sky; bottom: F_up(T') = a_g (F_dn(T') + mu0 E0 e^{-T'/mu0})]
    m11, m12, r1 = g1 + k, g2 * ek, math.pi * physics.sky_radiance - c_dn
    m21, m22 = ek * (g2 - a_g * (g1 + k)), (g1 + k) - a_g * g2
    r2 = (a_g * (c_dn + mu0 * e0) - c_up) * es
    dd = m11 * m22 - m12 * m21
    return TwoStream(scale=s, k=k, gamma1=g1, gamma2=g2, amp_top=(r1 * m22 - m12 * r2) / dd,
                     amp_bottom=(m11 * r2 - m21 * r1) / dd, c_up=c_up, c_dn=c_dn, tau_scaled=Ts, tau_total=T, mu0=mu0)


def _modes(ts: TwoStream, tau_s):
    """exp(-k tau'), exp(-k (T' - tau')), exp(-tau'/mu0) at scaled depths (n, 3)."""
    return np.exp(-ts.k * tau_s), np.exp(-ts.k * (ts.tau_scaled - tau_s)), np.exp(-tau_s / ts.mu0)


def fluxes(ts: TwoStream, tau) -> tuple:
    """Diffuse (F_up, F_dn) (n, 3) at optical depths ``tau`` (n, 3) (physical, unscaled) [E]."""
    dt = np.asarray(tau).dtype.type
    ea, eb, es = _modes(ts, dt(ts.scale) * tau)
    up = ts.amp_top * ts.gamma2 * ea + ts.amp_bottom * (ts.gamma1 + ts.k) * eb + ts.c_up * es
    dn = ts.amp_top * (ts.gamma1 + ts.k) * ea + ts.amp_bottom * ts.gamma2 * eb + ts.c_dn * es
    return up.astype(tau.dtype), dn.astype(tau.dtype)


def _path(a0, b, length):
    """``int_0^length exp(-a0 - b t) dt`` without overflow (``length`` may be inf where b > 0)."""
    x = np.abs(b) * length
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        seg = np.where(np.isinf(length), 1 / np.abs(b), length * np.where(x == 0, 1, -np.expm1(-x) / x))
        return np.exp(-a0 - np.where(np.isinf(length), 0, np.minimum(b, 0) * length)) * seg


def hg_phase(cos_theta, g: float):
    """Henyey-Greenstein phase function, normalised to 1 over the sphere / 4 pi [1]."""
    one = np.asarray(cos_theta).dtype.type(1)
    return (one - g * g) / (one + g * g - 2 * g * cos_theta) ** 1.5


def path_radiance(physics: ScenePhysics, ts: TwoStream, tau_a, mu, cos_sun, length, rate=1.0):
    """``int_0^length J(tau_a - mu t) exp(-rate t) dt`` (n, 3): the light scattered toward the
    eye along the in-medium segment that starts at optical depth ``tau_a`` (n, 3) and runs
    ``length`` (n, 3) slant optical depths with view cosine ``mu`` (n,). ``rate`` (scalar or
    (n, 3)) is the view ray's attenuation per slant optical depth of the source: 1 for the
    plane-parallel slab (this method); the ``effective`` method
    (:mod:`analysis.corrected.patchy`) integrates its piecewise-exponential transmittance with it."""
    dt = np.asarray(tau_a).dtype.type
    w, g = physics.albedo.astype(dt), physics.g
    mu = mu[:, None]
    p, q = w / dt(2 * math.pi) * (1 - dt(1.5 * g) * mu), w / dt(2 * math.pi) * (1 + dt(1.5 * g) * mu)
    s, k, g1, g2 = (np.asarray(v, dt) for v in (ts.scale, ts.k, ts.gamma1, ts.gamma2))
    single, peak = sun_terms(physics, ts, tau_a, mu, cos_sun, length, rate)
    a_sun = p * dt(1) * ts.c_up.astype(dt) + q * ts.c_dn.astype(dt)
    a_top = ts.amp_top.astype(dt) * (p * g2 + q * (g1 + k))
    a_bot = ts.amp_bottom.astype(dt) * (p * (g1 + k) + q * g2)
    mu0 = dt(ts.mu0)
    r = np.asarray(rate, dt)
    return (single + peak + a_sun * _path(s * tau_a / mu0, r - s * mu / mu0, length)
            + a_top * _path(k * s * tau_a, r - k * s * mu, length)
            + a_bot * _path(k * (np.asarray(ts.tau_scaled, dt) - s * tau_a), r + k * s * mu, length))


def sun_terms(physics: ScenePhysics, ts: TwoStream, tau_a, mu, cos_sun, length, rate=1.0) -> tuple:
    """The sun's two terms of :func:`path_radiance` (n, 3) each (arguments as there,
    ``mu`` (n, 1)): ``single``, the exact single scattering of the unscaled beam,
    ``int w E0/4pi P_HG exp(-tau/mu0) e^-t dt`` with ``tau = tau_a - mu t``; and ``peak``,
    the forward-peak light ``E0 (exp(-tau'/mu0) - exp(-tau/mu0))`` (the scaled beam's excess
    over the unscaled one: light the delta-Eddington field carries in the beam) scattered
    once more with the full phase function as if collimated (docs/PHYSICS.md, 13.1);
    ``rate`` as in :func:`path_radiance`."""
    dt = np.asarray(tau_a).dtype.type
    w, g, s, mu0 = physics.albedo.astype(dt), physics.g, np.asarray(ts.scale, dt), dt(ts.mu0)
    r = np.asarray(rate, dt)
    a_ss = w * dt(physics.sun_irradiance / (4 * math.pi)) * hg_phase(cos_sun, g)[:, None]
    exact = _path(tau_a / mu0, r - mu / mu0, length)
    return a_ss * exact, a_ss * (_path(s * tau_a / mu0, r - s * mu / mu0, length) - exact)


def surface_irradiance(physics: ScenePhysics, ts: TwoStream, tau, n, sun):
    """``E_n`` (n, 3) on planes of unit normal ``n`` (n, 3) at optical depths ``tau`` (n, 3) [E]."""
    dt = np.asarray(tau).dtype.type
    up, dn = fluxes(ts, tau)
    nz = n[:, 2:3]
    direct = dt(physics.sun_irradiance) * np.exp(-dt(1) * np.asarray(ts.scale, dt) * tau / dt(ts.mu0))
    return direct * np.maximum(n @ sun.astype(dt), 0)[:, None] + up * (1 - nz) / 2 + dn * (1 + nz) / 2


def view_terms(q: dict, physics: ScenePhysics, ts: TwoStream) -> dict:
    """What a pixel's view ray needs beside the path integral, from :func:`~analysis.corrected.segments.pixel_inputs`
    ``q``: ``bg`` (n, 3) the background's radiance (surface, sky above, ground at infinity
    below), ``length`` (n, 3) the in-medium segment's slant optical depth, ``tau_eye`` (n, 3)
    the vertical optical depth where the segment starts, ``mu`` (n,) and ``cos_sun`` (n,)."""
    d, dt = q["d"], q["d"].dtype
    T = physics.tau_total(dt)
    mu = np.clip(d[:, 2], -1, 1)
    sky, surf = q["sky"], ~q["sky"]
    x_eye = np.full(mu.shape, physics.relative_depth(q["eye_z"]), dt)
    x_end = np.where(mu > 0, dt.type(0), np.where(mu < 0, dt.type(1), x_eye)).astype(dt)
    tau_v = np.abs(x_end - x_eye)[:, None] * T
    inside = 0 <= q["eye_z"] <= physics.box_top
    bg = np.zeros(d.shape, dt)
    bg[sky & (mu >= 0)] = physics.sky_radiance.astype(dt)
    e_ground = surface_irradiance(physics, ts, T[None], np.array([[0, 0, 1]], dt), q["sun"])
    bg[sky & (mu < 0)] = (physics.ground_albedo.astype(dt) / dt.type(math.pi)) * e_ground
    if np.any(surf):
        x_end[surf], tau_v[surf] = segment_depths(physics, q["eye_z"], x_eye[surf], q["dist"][surf], mu[surf])
        n = q["n"][surf]
        n = np.where((np.sum(n * d[surf], axis=-1) > 0)[:, None], -n, n)  # the side facing the eye
        e = surface_irradiance(physics, ts, x_end[surf][:, None] * T, n, q["sun"])
        bg[surf] = q["albedo"][surf] * dt.type(1 / math.pi) * e
    flat = np.abs(mu) < FLAT_MU
    local = np.stack([physics.extinction(np.full(mu.shape, q["eye_z"], dt), c) for c in range(3)], -1)
    dist = np.where(sky, np.inf if inside else 0, q["dist"]).astype(dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        length = np.where(flat[:, None], local * np.where(local > 0, dist[:, None], 0),
                          tau_v / np.where(flat, 1, np.abs(mu))[:, None]).astype(dt)
    return {"bg": bg, "length": length, "tau_eye": x_eye[:, None] * T, "mu": mu, "cos_sun": d @ q["sun"].astype(dt)}


def twostream_radiance(geometry, physics: ScenePhysics) -> np.ndarray:
    """``twostream`` method's image S + (3,) (module docstring)."""
    q = pixel_inputs(geometry, physics)
    ts = coefficients(physics)
    v = view_terms(q, physics, ts)
    path = path_radiance(physics, ts, v["tau_eye"], v["mu"], v["cos_sun"], v["length"])
    out = np.exp(-v["length"]) * v["bg"] + path
    return out.reshape(q["shape"] + (3,))


class TwoStreamMethod:
    """``twostream``: delta-Eddington two-stream field, the sun's exact single scattering and
    its forward-peak light, closed-form path."""

    name = "twostream"
    params_type = ScenePhysics

    def radiance(self, geometry, physics: ScenePhysics) -> np.ndarray:
        """Linear radiance image S + (3,) of ``geometry`` (needs ``view_dir``, ``normal``)."""
        return twostream_radiance(geometry, physics)
