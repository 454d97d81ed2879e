"""Discrete-ordinates reference for the plane-parallel haze slab (DISORT via ``disortpp``).

A homogeneous layer of vertical optical depth ``T`` (top ``tau = 0``, ground
``tau = T``), single-scattering albedo ``w`` and Henyey-Greenstein asymmetry ``g``,
lit by a sun of irradiance ``E`` (on a plane normal to the beam) at elevation ``h``
(``mu0 = sin h``), an isotropic sky of radiance ``L_sky`` on the layer top, and a
Lambertian ground of albedo ``A``. The transfer equation solved is

    mu dI/dtau = I - w int p(w_in . w_out) I dOmega' - w E p(Theta) exp(-tau / mu0),

``p`` the HG phase function normalised to 1 over the sphere (Mitsuba's convention),
``p(c) = (1 - g^2) / (4 pi (1 + g^2 - 2 g c)^1.5)``. All radiances are in the units of
``E`` per steradian (equivalently of ``L_sky``); no factor pi anywhere.

Conventions of this module (the caller's, not DISORT's). A *view direction* ``v`` is
where an eye looks; the radiance it sees propagates along ``-v``. ``mu_view = v_z``
(positive looking up); ``phi_view`` is the azimuth of ``v`` measured from the azimuth
of the sun's *position* (0 = looking toward the sun), in degrees. Irradiance normals
use a frame with x toward the sun's azimuth and z up. Internally DISORT works with the
propagation cosine ``mu_d = -mu_view`` and relative azimuth ``phi_d - phi_beam``, which
equals ``phi_view``; the scattering angle is
``cos Theta = mu_view mu0 + sqrt(1 - mu_view^2) sqrt(1 - mu0^2) cos phi_view``.

How a pixel's value is made (measured in ``tests/test_disort.py``):

* DISORT (``disortpp``, delta-M, Nakajima-Tanaka TMS/IMS intensity correction) gives the
  diffuse intensity on a table of propagation cosines (``MU_*``: log-spaced down to
  ``MU_MIN`` and then uniform) times ``streams + 1`` azimuths in [0, 180] deg, at each
  optical depth asked for.
* From the table the closed-form, sharp parts are subtracted: the TMS single scattering
  of the sun (exact HG, delta-M-scaled depth, see :func:`single_scatter`; it equals the
  solver's own TMS term to 1e-11), the uncollided sky ``L_sky exp(-tau'/|mu|)`` and the
  uncollided ground ``I_g exp(-(T' - tau')/mu)``. What remains is the delta-M multiple
  scattering (plus the solver's small IMS term): a cosine series of degree
  ``streams - 1`` in azimuth, recovered exactly by a DCT-I of the ``streams + 1``
  azimuths, and smooth in ``s(|mu|)`` once divided by ``B = 1 - exp(-d'/|mu|)`` (``d'``
  the scaled optical distance to the boundary the light comes from): a cubic spline in
  ``s`` per Fourier term. The closed-form parts are added back at the pixel's own
  direction. Against the solver asked for the exact directions: <= 2e-5 relative
  (``MU_STEP`` 0.5: 2e-6, 1.0: 9e-5), boundaries and grazing angles included.
* Depths are never interpolated: every depth asked for is solved for (one DISORT run
  for all new depths of a call) and its table cached. Interpolating in depth to 1e-4
  would need nodes closer than ~3 % of the distance to the nearer boundary (the
  solver's fast modes ``exp(-k tau)``, ``k`` up to ~1/mu_min, die out only over a few
  ``1/k``), i.e. hundreds of depths, each as costly as an exact one.

Horizontal views: DISORT forbids ``mu = 0``; the table stops at ``MU_MIN = 1e-8`` and
``|mu| < MU_MIN`` uses it (the field is linear in ``mu`` there, so the error is about
``MU_MIN |dI/dmu| / I``: 1e-8 inside, ~1e-8 / d at an optical distance d from a
boundary). Inside the layer ``mu_view = 0`` is the mean of the two limits (they agree).
On a boundary it belongs to the outside: at the top (``tau = 0``) a view with
``mu_view >= 0`` never enters the layer and sees ``L_sky``; at the ground (``tau = T``)
a view with ``mu_view <= 0`` sees the ground's radiance ``I_g = A/pi (F_dir + F_down)``.

Albedo 1 is passed to DISORT as 1: the solver dithers it internally (measured: albedo 1
and ``1 - 1e-12`` agree to 1e-8 relative at ``T = 1000``; ``R + T = 1`` to 1e-8).
A sun cosine equal to a quadrature cosine is handled by the solver (continuous to 1e-7).

Streams: 64 is enough for ``|g| <= 0.9`` (against 128: 8e-6); ``g = 0.95`` needs 128
(64 is off by 1.5 % in the aureole at ``tau = 0.5``).

Why ``disortpp``: measured here against ``nanodisort`` 0.3.0 (cdisort bindings) and
``PythonicDISORT`` 1.8 on one slab (tau 10, albedo 0.99, g 0.85, 64 streams, against 128):
disortpp and nanodisort agree with each other to 2e-11 and with 128 streams to 3.6e-7
(6e-6 at tau 1000, albedo 1); PythonicDISORT's cosine interpolation is off by 8e-3
(1.5e-3 at tau 1000). disortpp solved in 0.17 s against nanodisort's 0.31 s, accepts
albedo exactly 1 (dithered internally) and a sun cosine equal to a quadrature cosine
(nanodisort stops with an error there); PythonicDISORT refuses albedo 1. Licences:
disortpp and nanodisort GPL-3.0-or-later, PythonicDISORT MIT. ``pydisort`` 1.8.13 was
not tried (it needs a torch download of several GB). disortpp applies an intensity
correction only with ``intensity_corr_buras=True``; with ``intensity_corr_nakajima=True``
and no phase-function table that is the older Nakajima-Tanaka correction, which works
(with the nakajima flag alone nothing is corrected and the aureole is off by 1.4e-3).
"""

from __future__ import annotations

import importlib.metadata
import math
from dataclasses import dataclass

import disortpp
import numpy as np
from numpy.polynomial import chebyshev
from scipy import fft
from scipy.interpolate import CubicSpline

#: Discrete-ordinate streams (docs/PHYSICS.md: 32 were off by 0.46 % at exact backscatter with
#: g = 0.85, 64 agreed with 128 to 7e-6) [1].
DEFAULT_STREAMS = 64
#: HG Legendre moments ``g^l`` are passed while ``|g|^l`` exceeds this; they give the
#: solver's TMS/IMS correction its exact phase function [1].
MOMENT_TOL = 1e-12
#: Upper bound on the number of phase moments (``|g| < 0.993`` stays below it) [1].
MAX_MOMENTS = 4096
#: DISORT's azimuthal convergence criterion (stop after two Fourier terms below it) [1].
FOURIER_ACCURACY = 1e-7
#: Smallest tabulated |propagation cosine|; smaller |mu| (horizontal views) use it [1].
MU_MIN = 1e-8
#: Knee of the cosine grid: nodes are uniform in ``s = ln mu + asin(mu) / MU_KNEE``, i.e.
#: log-spaced below the knee and uniform in polar angle above it (step ``MU_KNEE *
#: MU_STEP`` rad), where the Fourier terms go as ``sin(theta)^m``: smooth in theta [1].
MU_KNEE = 0.02
#: Step of the cosine grid in ``s`` [1].
MU_STEP = 0.75
#: Depth tables kept per solution (about 70 kB each; the oldest are dropped, the two
#: boundaries never) [1].
MAX_TABLES = 4096
#: Splines (two per depth, ~0.3 MB each) kept per solution [1].
SPLINES = 64
#: Directions evaluated per block (bounds the memory of one radiance call) [1].
BLOCK = 65536
#: Gauss-Legendre order of the irradiance quadrature per segment (see :meth:`Solution.irradiance`) [1].
IRRADIANCE_ORDER = 24


# ----------------------------------------------------------------- the slab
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


# ----------------------------------------------------------------- closed forms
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


# ----------------------------------------------------------------- grids
def _mu_nodes() -> np.ndarray:
    """|propagation cosine| nodes in [MU_MIN, 1], uniform in ``s = ln mu + asin(mu) / MU_KNEE``."""
    s0, s1 = _mu_s(MU_MIN), _mu_s(1.0)
    s = np.linspace(s0, s1, int(math.ceil((s1 - s0) / MU_STEP)) + 1)
    # invert s(mu) by bisection in ln mu (s is increasing; 60 halvings reach float precision)
    lo, hi = np.full(s.shape, math.log(MU_MIN)), np.zeros(s.shape)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = _mu_s(np.exp(mid)) < s
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    mu = np.exp(0.5 * (lo + hi))
    mu[0], mu[-1] = MU_MIN, 1.0
    return mu


def _mu_s(mu):
    mu = np.asarray(mu, dtype=np.float64)
    return np.log(mu) + np.arcsin(np.minimum(mu, 1.0)) / MU_KNEE


def _nmom(slab: Slab) -> int:
    if slab.g == 0.0:
        return slab.streams
    n = math.ceil(math.log(MOMENT_TOL) / math.log(abs(slab.g)))
    return int(min(max(n, slab.streams + 1), MAX_MOMENTS))


# ----------------------------------------------------------------- the solution
class Solution:
    """A solved slab: radiance, mean intensity and irradiance at any depth.

    DISORT runs lazily: each new depth is solved for once (all new depths of a call in
    one run) and its table kept. Use :func:`solve`, which caches one per slab.
    """

    def __init__(self, slab: Slab):
        self.slab = slab
        s = slab
        self.nmom = _nmom(s)
        # delta-M is on whenever the moment at index `streams` is non-zero
        self.f = s.g ** s.streams if self.nmom > s.streams else 0.0
        self.shrink = 1.0 - self.f * s.albedo  # tau' = shrink * tau
        self.mu_nodes = _mu_nodes()
        self._mu_s_nodes = _mu_s(self.mu_nodes)
        n = len(self.mu_nodes)
        self.umu = np.concatenate([-self.mu_nodes[::-1], self.mu_nodes])  # ascending (DISORT)
        self.phi = np.linspace(0.0, 180.0, s.streams + 1)
        self._down, self._up = slice(0, n), slice(n, 2 * n)
        self._tables: dict[float, dict] = {}
        self._splines: dict[tuple, CubicSpline] = {}
        self.runs = 0
        first = self._run(np.array([0.0, s.tau]))
        # ground radiance: Lambertian A/pi times the total (direct + diffuse) downward flux
        self.ground_radiance = s.ground_albedo / math.pi * (first["fdir"][-1] + first["fdn"][-1])
        self._store(first)

    # ------------------------------------------------------------- DISORT
    def _run(self, taus: np.ndarray) -> dict:
        """One DISORT run at depths ``taus`` (sorted, unique) on the (mu, phi) table."""
        s = self.slab
        cfg = disortpp.DisortConfig(1, s.streams, self.nmom)
        fl = cfg.flags
        fl.use_lambertian_surface = True
        fl.use_user_tau = True
        fl.use_user_mu = True
        fl.comp_only_fluxes = False
        # disortpp applies any intensity correction only with intensity_corr_buras; with
        # intensity_corr_nakajima (and no phase table) it is the Nakajima-Tanaka TMS/IMS one.
        fl.intensity_corr_buras = True
        fl.intensity_corr_nakajima = True
        cfg.num_user_tau, cfg.num_user_mu, cfg.num_phi = len(taus), len(self.umu), len(self.phi)
        cfg.allocate()
        cfg.delta_tau = [float(s.tau)]
        cfg.single_scat_albedo = [float(s.albedo)]
        cfg.set_henyey_greenstein(float(s.g))
        cfg.tau_user = [float(t) for t in taus]
        cfg.mu_user = self.umu.tolist()
        cfg.phi_user = self.phi.tolist()
        cfg.accuracy_fourier_series = FOURIER_ACCURACY
        bc = cfg.bc
        bc.direct_beam_flux = float(s.sun_irradiance)
        bc.direct_beam_mu = s.mu0
        bc.direct_beam_phi = 0.0
        bc.isotropic_flux_top = float(s.sky_radiance)
        bc.surface_albedo = float(s.ground_albedo)
        r = disortpp.DisortSolver().solve(cfg)
        self.runs += 1
        return {"tau": taus, "I": np.asarray(r.intensity, dtype=np.float64),
                "fdir": np.asarray(r.flux_direct_beam), "fdn": np.asarray(r.flux_down),
                "fup": np.asarray(r.flux_up), "uavg": np.asarray(r.mean_intensity)}

    def _closed_form(self, tau, mu_d, phi) -> np.ndarray:
        """The sharp parts removed from the table: TMS single scattering, uncollided sky
        (downward) and uncollided ground (upward), at the delta-M-scaled depths."""
        s = self.slab
        tau = np.asarray(tau, dtype=np.float64)
        m = np.maximum(np.abs(mu_d), 1e-300)
        tp, Tp = self.shrink * tau, self.shrink * s.tau
        with np.errstate(over="ignore"):
            sky = s.sky_radiance * np.exp(-tp / m)
            ground = self.ground_radiance * np.exp(-(Tp - tp) / m)
        return single_scatter(s, tau, mu_d, phi, self.f) + np.where(mu_d < 0, sky, ground)

    def _coefficients(self, run: dict) -> np.ndarray:
        """Cosine-series coefficients (ntau, nmu, streams + 1) of the remainder."""
        tau = run["tau"][:, None, None]
        rem = run["I"] - self._closed_form(tau, self.umu[None, :, None], self.phi[None, None, :])
        N = len(self.phi) - 1
        c = fft.dct(rem, type=1, axis=-1) / N
        c[..., 0] *= 0.5
        c[..., -1] *= 0.5
        return c

    def _store(self, run: dict):
        # Near a boundary the remainder goes as B = 1 - exp(-d'/|mu|) (light that has crossed
        # the optical distance d' from the boundary); C / B is smooth in mu. Where d' = 0 the
        # remainder of that hemisphere is zero and B = 1 is used instead.
        coef = self._coefficients(run)
        B = self._boundary_factor(run["tau"][:, None], self.umu[None, :])
        coef = coef / np.where(B > 0, B, 1.0)[..., None]
        # float32 nodes scaled per depth (7 digits, far below the 1e-4 goal, and no underflow
        # deep in a thick layer) keep a depth's table at ~70 kB
        for i, t in enumerate(run["tau"]):
            scale = max(float(np.max(np.abs(coef[i]))), 1e-300)
            nodes = (coef[i] / scale).astype(np.float32)
            self._tables.pop(float(t), None)
            for h in ("up", "down"):
                self._splines.pop((float(t), h), None)
            self._tables[float(t)] = {
                "fdir": run["fdir"][i], "fdn": run["fdn"][i], "fup": run["fup"][i], "uavg": run["uavg"][i],
                "scale": scale, "down": nodes[self._down][::-1], "up": nodes[self._up]}
        while len(self._tables) > MAX_TABLES:  # oldest first; the boundaries stay
            old = next(t for t in self._tables if t not in (0.0, float(self.slab.tau)))
            del self._tables[old]

    def prepare(self, tau) -> None:
        """Solve exactly at every depth in ``tau`` not tabulated yet (one DISORT run)."""
        t = np.unique(self._check_tau(tau))
        new = np.array([x for x in t if float(x) not in self._tables])
        if new.size:
            self._store(self._run(new))

    def _check_tau(self, tau) -> np.ndarray:
        t = np.asarray(tau, dtype=np.float64)
        if not np.all(np.isfinite(t)) or np.any(t < 0) or np.any(t > self.slab.tau):
            bad = t[~(np.isfinite(t) & (t >= 0) & (t <= self.slab.tau))].ravel()[0]
            raise ValueError(f"tau={bad!r}: optical depth must be finite and within [0, {self.slab.tau}]")
        return t

    def _boundary_factor(self, tau, mu_d):
        """``B = 1 - exp(-d'/|mu|)``, ``d'`` the scaled optical distance to the boundary the
        light propagating along ``mu_d`` comes from (the top for ``mu_d < 0``)."""
        d = np.where(mu_d < 0, tau, self.slab.tau - tau) * self.shrink
        return -np.expm1(-d / np.maximum(np.abs(mu_d), 1e-300))

    # ------------------------------------------------------------- evaluation
    def _coef(self, tau, mu_d) -> np.ndarray:
        """Azimuthal cosine-series coefficients (n, streams + 1) of the remainder at depths
        ``tau`` and propagation cosines ``mu_d`` (flat arrays): spline in ``s(|mu|)`` of
        ``C / B``, times ``B``."""
        out = np.empty(tau.shape + (len(self.phi),))
        up = mu_d >= 0
        # group the points by (depth, hemisphere): one spline call per group
        order = np.lexsort((up, tau))
        key = np.stack([tau[order], up[order]], axis=1)
        bounds = np.flatnonzero(np.any(key[1:] != key[:-1], axis=1)) + 1
        self.prepare(np.unique(tau))
        for idx in np.split(order, bounds):
            if idx.size == 0:
                continue
            t = float(tau[idx[0]])
            m = np.clip(np.abs(mu_d[idx]), MU_MIN, 1.0)
            B = self._boundary_factor(np.full(m.shape, t), mu_d[idx])
            spline = self._spline(t, "up" if up[idx[0]] else "down")
            out[idx] = spline(_mu_s(m)) * np.where(B > 0, B, 1.0)[:, None]
        return out

    def _spline(self, tau: float, hemisphere: str) -> CubicSpline:
        """Cubic spline in ``s(|mu|)`` of a depth's ``C / B`` (the last ``SPLINES`` kept)."""
        key = (tau, hemisphere)
        sp = self._splines.pop(key, None)
        if sp is None:
            tab = self._tables[tau]
            sp = CubicSpline(self._mu_s_nodes, tab[hemisphere].astype(np.float64) * tab["scale"], axis=0)
        self._splines[key] = sp
        while len(self._splines) > SPLINES:
            del self._splines[next(iter(self._splines))]
        return sp

    def _diffuse(self, tau, mu_d, phi) -> np.ndarray:
        """Diffuse intensity propagating along (mu_d, phi) at depth tau (flat arrays)."""
        self.prepare(tau)
        out = np.empty(tau.shape)
        for lo in range(0, tau.size, BLOCK):
            sl = slice(lo, lo + BLOCK)
            c = self._coef(tau[sl], mu_d[sl])
            out[sl] = chebyshev.chebval(np.cos(np.radians(phi[sl])), c.T, tensor=False)
        return out + self._closed_form(tau, mu_d, phi)

    def radiance(self, tau, mu_view, phi_view_deg) -> np.ndarray:
        """Diffuse radiance arriving at depth ``tau`` from view direction ``v``: ``I(tau, -v)``
        [units of E per sr]; the delta sun is never included.

        ``mu_view = v_z`` (+ looking up), ``phi_view_deg`` from the sun's azimuth (0 =
        looking toward the sun). Arguments broadcast. At the top (``tau = 0``) a view with
        ``mu_view >= 0`` sees ``sky_radiance``; at the ground (``tau = T``) a view with
        ``mu_view <= 0`` sees the ground's radiance ``A/pi (F_dir + F_down)``; inside, a
        horizontal view is the mean of its two limits (module docstring).

        Cost: the depths not tabulated yet are solved for in one DISORT run per call (about
        50-75 ms per new depth at 64 streams on one core); at tabulated depths a direction
        costs ~3 us.
        """
        tau, mu_v, phi = np.broadcast_arrays(self._check_tau(tau), np.asarray(mu_view, np.float64),
                                             np.asarray(phi_view_deg, np.float64))
        shape = tau.shape
        tau, mu_v, phi = (np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (tau, mu_v, phi))
        if not np.all(np.isfinite(mu_v)) or np.any(np.abs(mu_v) > 1.0 + 1e-9):
            raise ValueError(f"mu_view={mu_v[~(np.abs(mu_v) <= 1.0 + 1e-9)][0]!r}: must lie in [-1, 1]")
        if not np.all(np.isfinite(phi)):
            raise ValueError("phi_view_deg: must be finite")
        mu_v = np.clip(mu_v, -1.0, 1.0)
        T = self.slab.tau
        out = np.empty(tau.shape)
        sky = (tau == 0) & (mu_v >= 0)
        ground = (tau == T) & (mu_v <= 0) & ~sky
        flat = (mu_v == 0) & ~sky & ~ground
        rest = ~(sky | ground | flat)
        out[sky] = self.slab.sky_radiance
        out[ground] = self.ground_radiance
        if np.any(rest):
            out[rest] = self._diffuse(tau[rest], -mu_v[rest], phi[rest])
        if np.any(flat):
            t, p = tau[flat], phi[flat]
            both = self._diffuse(np.concatenate([t, t]), np.concatenate([np.full(t.shape, -MU_MIN),
                                 np.full(t.shape, MU_MIN)]), np.concatenate([p, p]))
            out[flat] = 0.5 * (both[: t.size] + both[t.size:])
        return out.reshape(shape)

    def direct(self, tau) -> np.ndarray:
        """Exact (unscaled) direct sun on a plane normal to the beam: ``E exp(-tau/mu0)``."""
        return self.slab.sun_irradiance * np.exp(-self._check_tau(tau) / self.slab.mu0)

    def mean_intensity(self, tau) -> tuple:
        """Mean intensity ``N = fluence / (4 pi)`` at ``tau``: (diffuse, total) [E per sr].

        ``total = uavg`` (DISORT's, which includes its delta-M-scaled direct beam; the sum
        does not depend on that split); ``diffuse = total - E exp(-tau/mu0) / (4 pi)`` with
        the exact direct beam, so light scattered into the forward peak counts as diffuse.
        """
        t = self._check_tau(tau)
        flat = t.ravel()
        self.prepare(flat)
        total = np.array([self._tables[float(x)]["uavg"] for x in flat]).reshape(t.shape)
        return np.asarray(total - self.direct(t) / (4.0 * math.pi)), total

    def fluxes(self, tau) -> dict:
        """Hemispheric fluxes at ``tau`` [E]: ``direct`` (exact, on a horizontal plane),
        ``down`` (diffuse), ``up``."""
        t = self._check_tau(tau)
        flat = t.ravel()
        self.prepare(flat)
        get = lambda k: np.array([self._tables[float(x)][k] for x in flat]).reshape(t.shape)  # noqa: E731
        # DISORT's flux_down excludes only the unscaled direct beam, which it reports exactly
        return {"direct": self.slab.mu0 * self.direct(t), "down": get("fdn"), "up": get("fup")}

    def irradiance(self, tau, normal, order: int = IRRADIANCE_ORDER) -> np.ndarray:
        """Irradiance on a surface element at depth ``tau`` with unit ``normal`` (x toward
        the sun's azimuth, z up; shape (..., 3)) [E]:

        ``E_n = E exp(-tau/mu0) max(0, n.s) + int_{n.v > 0} L(tau, v) (n.v) dOmega``.

        The diffuse integral runs over the two world hemispheres separately (the field is
        discontinuous at the horizon on a boundary); in each, over cosines split at the
        tangency ``|mu| = |n_xy|`` (and at the sun's ``mu0``) by ``order``-point
        Gauss-Legendre. At each cosine the azimuths with ``n.v > 0`` form one arc or the
        full circle: the remainder's cosine series and the isotropic sky and ground terms
        are integrated over it in closed form (:func:`_lobe_cosine_moments`), the sharp
        single-scattering term by ``order``-point Gauss-Legendre on each side of the sun's
        azimuth. Order ``n`` and ``2 n`` agree to 1e-4 (``n = IRRADIANCE_ORDER``, tested);
        the error falls as ``n^-3`` (the square-root edge at the tangency).
        """
        n = np.asarray(normal, dtype=np.float64)
        if n.shape[-1:] != (3,):
            raise ValueError(f"normal: shape {n.shape} must end in 3")
        norm = np.linalg.norm(n, axis=-1, keepdims=True)
        if not np.all(np.isfinite(n)) or np.any(norm < 1e-12):
            raise ValueError("normal: must be finite and non-zero")
        n = n / norm
        t = self._check_tau(tau)
        shape = np.broadcast_shapes(t.shape, n.shape[:-1])
        t = np.broadcast_to(t, shape).ravel()
        n = np.broadcast_to(n, shape + (3,)).reshape(-1, 3)
        s = self.slab
        m = np.arange(len(self.phi))
        diffuse = np.zeros(t.shape)
        for blk in _hemisphere_rule(n, order, s.mu0):
            mu_v = blk["mu"]
            tt = np.broadcast_to(t[:, None], mu_v.shape)
            # the cosine series (remainder) and the azimuth-independent sky and ground
            # terms are integrated over azimuth in closed form; the sharp sun term by Gauss nodes
            F = _lobe_cosine_moments(blk, m)  # (k, a, terms)
            c = self._coef(tt.ravel(), -mu_v.ravel()).reshape(F.shape)
            iso = self._closed_form(tt, -mu_v, 0.0) - single_scatter(s, tt, -mu_v, 0.0, self.f)
            outside = ((tt == 0) & (mu_v > 0)) | ((tt == s.tau) & (mu_v < 0))  # boundary values
            iso = np.where((tt == 0) & (mu_v > 0), s.sky_radiance, np.where(outside, self.ground_radiance, iso))
            smooth = np.where(outside, 0.0, np.sum(c * F, axis=-1)) + iso * F[..., 0]
            sharp = single_scatter(s, tt[..., None], -mu_v[..., None], np.degrees(blk["phi"]), self.f)
            diffuse += np.sum(blk["wm"] * smooth, axis=1) + np.sum(np.where(outside[..., None], 0.0, sharp) * blk["w"],
                                                                     axis=(1, 2))
        sun = np.array([math.sqrt(max(0.0, 1.0 - s.mu0 ** 2)), 0.0, s.mu0])
        return (self.direct(t) * np.maximum(0.0, n @ sun) + diffuse).reshape(shape)

    def metadata(self) -> dict:
        """Solver, version, streams and options of this solution (for file headers)."""
        return {"solver": "disortpp", "version": solver_version(), "streams": self.slab.streams,
                "phase_moments": self.nmom, "delta_m": self.f > 0, "delta_m_fraction": self.f,
                "intensity_correction": "Nakajima-Tanaka TMS+IMS (intensity_corr_buras + intensity_corr_nakajima)",
                "albedo_one": "passed as 1; the solver dithers it internally",
                "mu_nodes_per_hemisphere": len(self.mu_nodes), "mu_min": MU_MIN,
                "phi_nodes": len(self.phi), "fourier_accuracy": FOURIER_ACCURACY,
                "irradiance_order": IRRADIANCE_ORDER,
                "slab": {k: (int if k == "streams" else float)(getattr(self.slab, k))
                         for k in self.slab.__dataclass_fields__}}


def _gauss(lo, hi, x, wx):
    """Gauss-Legendre nodes and weights on [lo, hi] (arrays broadcast against the rule)."""
    half = 0.5 * (hi - lo)
    return lo[..., None] + half[..., None] * (x + 1.0), half[..., None] * wx


def _hemisphere_rule(n: np.ndarray, order: int, mu0: float):
    """Quadrature of ``int_{n.v>0} f(v) (n.v) dOmega`` for each normal in ``n`` (k, 3).

    Yields one block per piece of the cosine range: view cosines ``mu`` and Gauss
    weights ``wm`` (k, a); the lobe ``n.v = A + Bc cos(phi - phin)`` (``A``, ``Bc`` (k, a),
    ``phin`` (k, 1)) and the azimuth range ``[start, end]`` (k, a) where it is positive;
    and, for integrands that are not cosine series, azimuth nodes ``phi`` [rad] with
    weights ``w`` (k, a, b) that include ``wm`` and ``n.v``.

    The pieces: the two world hemispheres; cosines split at the tangency ``|mu| = |n_xy|``
    (where the azimuth range changes from an arc to the full circle) and, looking up, at
    the sun's ``mu0``; azimuths split at the sun's azimuth, so that Gauss nodes crowd
    toward the forward-scattering peak."""
    if order < 2:
        raise ValueError(f"order={order!r}: must be >= 2")
    x, wx = np.polynomial.legendre.leggauss(order)
    k = n.shape[0]
    nh = np.hypot(n[:, 0], n[:, 1])
    phin = np.arctan2(n[:, 1], n[:, 0])[:, None]
    for sign in (1.0, -1.0):  # world upper, lower hemisphere of view cosines
        cuts = [np.zeros(k), nh, np.ones(k)] + ([np.full(k, mu0)] if sign > 0 else [])
        cuts = np.sort(np.stack(cuts, 1), axis=1)
        for c in range(cuts.shape[1] - 1):
            am, wm = _gauss(cuts[:, c], cuts[:, c + 1], x, wx)  # |mu| (k, order)
            mu = sign * am
            A = n[:, 2:3] * mu
            Bc = np.sqrt(np.clip(1.0 - mu * mu, 0.0, 1.0)) * nh[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(Bc > 0, -A / np.where(Bc > 0, Bc, 1.0), np.where(A > 0, -np.inf, np.inf))
            full = r <= -1.0
            delta = np.where(full, math.pi, np.arccos(np.clip(r, -1.0, 1.0)))
            start = np.where(full, -math.pi, phin - delta)
            end = np.where(full, math.pi, phin + delta)
            sun = np.mod(-start, 2.0 * math.pi)  # the sun's azimuth, measured from the start
            split = start + np.minimum(sun, end - start)
            pieces = [_gauss(lo, hi, x, wx) for lo, hi in ((start, split), (split, end))]
            phi = np.concatenate([p for p, _ in pieces], axis=-1)
            wphi = np.concatenate([w for _, w in pieces], axis=-1)
            lobe = np.maximum(A[..., None] + Bc[..., None] * np.cos(phi - phin[..., None]), 0.0)
            yield {"mu": mu, "wm": wm, "A": A, "Bc": Bc, "phin": phin, "start": start, "end": end,
                   "phi": phi, "w": wm[..., None] * wphi * lobe}


def _lobe_cosine_moments(blk: dict, m: np.ndarray) -> np.ndarray:
    """``F_m = int_start^end (A + Bc cos(phi - phin)) cos(m phi) dphi`` in closed form
    (k, a, len(m)): the azimuth integral of a cosine series against the lobe ``n.v``."""
    A, Bc, pn = blk["A"][..., None], blk["Bc"][..., None], blk["phin"][..., None]
    s, e = blk["start"][..., None], blk["end"][..., None]

    def sin_int(j, shift):  # int_s^e cos(j phi + shift) dphi, j >= 0
        jj = np.where(j == 0, 1.0, j)
        return np.where(j == 0, (e - s) * np.cos(shift), (np.sin(jj * e + shift) - np.sin(jj * s + shift)) / jj)

    m = m.astype(np.float64)
    # cos(phi - pn) cos(m phi) = (cos((m + 1) phi - pn) + cos((m - 1) phi + pn)) / 2, cos even
    lower = np.where(m >= 1, sin_int(np.abs(m - 1), np.where(m >= 1, pn, -pn)), sin_int(np.ones_like(m), -pn))
    return A * sin_int(m, 0.0 * pn) + 0.5 * Bc * (sin_int(m + 1, -pn) + lower)


# ----------------------------------------------------------------- module API
_CACHE: dict = {}
#: Solutions kept by :func:`solve` (the least recently used dropped first) [1].
CACHE_SIZE = 64


def solve(slab: Slab) -> Solution:
    """The :class:`Solution` of ``slab``, cached per slab (a frozen, hashable dataclass)."""
    if not isinstance(slab, Slab):
        raise TypeError(f"slab: expected Slab, got {type(slab).__name__}")
    sol = _CACHE.pop(slab, None) or Solution(slab)
    _CACHE[slab] = sol
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    return sol


def radiance(slab: Slab, tau, mu_view, phi_view_deg) -> np.ndarray:
    """:meth:`Solution.radiance` of the cached solution of ``slab``."""
    return solve(slab).radiance(tau, mu_view, phi_view_deg)


def mean_intensity(slab: Slab, tau) -> tuple:
    """:meth:`Solution.mean_intensity` (diffuse, total) of the cached solution of ``slab``."""
    return solve(slab).mean_intensity(tau)


def irradiance(slab: Slab, tau, normal, order: int = IRRADIANCE_ORDER) -> np.ndarray:
    """:meth:`Solution.irradiance` of the cached solution of ``slab``."""
    return solve(slab).irradiance(tau, normal, order)


def solver_version() -> str:
    """``"disortpp <version>"``, for provenance and cache digests."""
    return f"disortpp {importlib.metadata.version('disortpp')}"
