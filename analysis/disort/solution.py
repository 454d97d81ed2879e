"""One slab's discrete-ordinates solution: solved once, tabulated per depth, and
evaluated at any depth and direction (the smooth remainder from tables, the sharp parts
in closed form)."""

from __future__ import annotations

import importlib.metadata
import math

import disortpp
import numpy as np
from numpy.polynomial import chebyshev
from scipy import fft
from scipy.interpolate import CubicSpline

from .quadrature import hemisphere_rule, lobe_cosine_moments
from .slab import MAX_MOMENTS, MOMENT_TOL, Slab, single_scatter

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
        are integrated over it in closed form (:func:`lobe_cosine_moments`), the sharp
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
        for blk in hemisphere_rule(n, order, s.mu0):
            mu_v = blk["mu"]
            tt = np.broadcast_to(t[:, None], mu_v.shape)
            # the cosine series (remainder) and the azimuth-independent sky and ground
            # terms are integrated over azimuth in closed form; the sharp sun term by Gauss nodes
            F = lobe_cosine_moments(blk, m)  # (k, a, terms)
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


def solver_version() -> str:
    """``"disortpp <version>"``, for provenance and cache digests."""
    return f"disortpp {importlib.metadata.version('disortpp')}"
