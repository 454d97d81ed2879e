"""``L0`` and its source ``j0`` for the perturbation estimator, tabulated per scene.

The plane-parallel field of the scene's slab (:mod:`analysis.disort`, the same slab per
channel as ``--engine disort``: :meth:`analysis.corrected.physics.ScenePhysics.slab`),
split as docs/PHYSICS.md section 15 derives:

* ``L0_d(tau, v)``, the diffuse radiance arriving from view direction ``v`` (the direct
  sun excluded; :meth:`analysis.disort.Solution.radiance`) = ``B`` x table ``smooth`` + the
  solver's own closed-form parts (``Solution._closed_form``: the single-scattered sun
  ``I1`` of :func:`analysis.disort.single_scatter` with the solution's delta-M fraction
  ``f``, the uncollided sky looking up and the uncollided ground looking down), ``B = 1 -
  exp(-d'/|mu|)`` the boundary factor (``d'`` the scaled optical distance to the boundary
  the light comes from; ``Solution._boundary_factor``): the aureole around the sun and the
  boundary layers at grazing views, the field's sharpest parts, never go through
  interpolation. Where ``B = 0`` (the top's row looking up, the ground's looking down) the
  table holds the limit of ``remainder / B``, extrapolated linearly from the next two depths;
* ``j0(tau, v) = w int p(v . v') L0_d(tau, v') dOmega'`` [E per sr], the in-scattered
  diffuse field per unit optical depth (``sigma_s0 (phase * L0_d) = sigma_t0 j0``), table
  ``source``, computed by quadrature of the solver's own values (not the table): per
  hemisphere ``QUAD`` Gauss-Legendre cosines, the azimuth folded onto [0, pi] by the
  field's symmetry about the sun's plane (midpoint rule, exact for the periodic
  integrand's low harmonics), each output row's phase weights renormalised to sum to 1
  (the quadrature then conserves the scattered energy exactly);
* the direct beam ``E exp(-tau/mu0)`` and its single-scattering source
  ``w p(v . s) E exp(-tau/mu0)`` (``s`` toward the sun), closed form.

Axes and fetch are those of :mod:`analysis.corrected.table` (relative depth ``x = tau /
tau_total``, shared by the channels; view cosine per hemisphere, uniform in elevation;
view azimuth from the sun in [0, pi]; trilinear, clamped), at a finer default resolution.
The arrays are laid out (n_x, 2 n_mu, n_phi, 3): a Dr.Jit ``Texture3f`` of shape
``(D, H, W, C) = (n_x, 2 n_mu, n_phi, 3)`` with linear filtering and clamp-to-edge fetches
the same numbers at texel coordinates ``(c + 0.5) / n`` per axis (rows clamped inside
their hemisphere's block, as :func:`analysis.corrected.table.radiance_at`).
Accuracy against the solver asked directly: :func:`field_error` (figures in
docs/PHYSICS.md 15.7 and ``tests/test_perturbation_field.py``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from analysis.corrected.physics import ScenePhysics
from analysis.corrected.table import (azimuth_coord, check_node_counts, depth_coord, depth_nodes, trilinear, view_coord,
                                      view_nodes)

#: Output rows of the phase quadrature handled at once (bounds memory: rows x inputs x 8 B) [1].
QUAD_BLOCK = 512
#: Fields kept by :func:`build_field` (least recently used dropped) [1].
FIELD_CACHE = 4


@dataclass(frozen=True)
class FieldResolution:
    """Nodes of the two tables and of the phase quadrature (each >= 2)."""

    n_x: int = 65  #: relative depths, crowded toward both boundaries
    n_mu: int = 49  #: view cosines per hemisphere (1.9 deg in elevation)
    n_phi: int = 73  #: view azimuths in [0, 180] deg (2.5 deg)
    quad_mu: int = 48  #: Gauss-Legendre cosines per hemisphere of the phase quadrature
    quad_phi: int = 48  #: midpoint azimuths in [0, 180] deg of the phase quadrature (mirrored)

    def __post_init__(self):
        check_node_counts(self)

    @property
    def bytes(self) -> int:
        """Size of both tables as float32 RGB [bytes]."""
        return 2 * 12 * self.n_x * 2 * self.n_mu * self.n_phi


@dataclass(frozen=True)
class PlaneParallelField:
    """The tables of one scene and the closed-form parts (module docstring)."""

    physics: ScenePhysics
    resolution: FieldResolution
    smooth: np.ndarray  #: (n_x, 2 n_mu, n_phi, 3) ``(L0_d - closed form) / B`` [E per sr]
    source: np.ndarray  #: (n_x, 2 n_mu, n_phi, 3) ``j0`` of the diffuse field [E per sr]
    tau_total: np.ndarray  #: (3,) the layer's vertical optical depth per channel [1]
    delta_m: np.ndarray  #: (3,) the solver's delta-M fraction ``f`` per channel [1]
    build_s: float = dc_field(default=0.0, compare=False)  #: wall time of the build [s]

    # ------------------------------------------------------------- closed forms
    def _slab(self, c: int):
        return self.physics.slab(c)

    def _sun_cos(self, mu, phi_rad):
        """``cos`` of the angle between view ``(mu, phi)`` and the direction to the sun."""
        mu0 = math.sin(math.radians(self.physics.sun_elevation_deg))
        return mu * mu0 + np.sqrt(np.clip(1 - mu * mu, 0, 1)) * math.sqrt(1 - mu0 * mu0) * np.cos(phi_rad)

    def closed_form(self, x, mu, phi_rad) -> tuple:
        """The solver's closed-form parts and boundary factor ``B`` (each (n, 3)) arriving
        from view ``(mu, phi)`` at relative depth ``x`` (module docstring)."""
        from analysis import disort

        cf, B = np.empty(np.shape(x) + (3,)), np.empty(np.shape(x) + (3,))
        for c in range(3):
            sol = disort.solve(self._slab(c))
            tau, mu_d = np.asarray(x) * self.tau_total[c], -np.asarray(mu)
            cf[..., c] = sol._closed_form(tau, mu_d, np.degrees(phi_rad))
            B[..., c] = sol._boundary_factor(tau, mu_d)
        return cf, B

    def direct(self, x) -> np.ndarray:
        """The direct beam ``E exp(-tau/mu0)`` (n, 3) on a plane normal to it [E]."""
        mu0 = math.sin(math.radians(self.physics.sun_elevation_deg))
        return self.physics.sun_irradiance * np.exp(-np.asarray(x)[..., None] * self.tau_total / mu0)

    def direct_source(self, x, mu, phi_rad) -> np.ndarray:
        """``w p(v . s) E exp(-tau/mu0)`` (n, 3): the direct beam's in-scatter per unit
        optical depth [E per sr]."""
        from analysis import disort

        p = disort.hg_phase(self._sun_cos(np.asarray(mu), np.asarray(phi_rad)), self.physics.g)
        return self.physics.albedo * p[..., None] * self.direct(x)

    # ------------------------------------------------------------- fetches
    def _fetch(self, table: np.ndarray, x, mu, phi_rad) -> np.ndarray:
        r = self.resolution
        j, up = view_coord(mu, r.n_mu)
        c0, c2 = depth_coord(x, r.n_x), azimuth_coord(phi_rad, r.n_phi)
        out = np.empty(np.shape(c0) + (3,), dtype=np.asarray(c0).dtype)
        for side, rows in ((True, slice(r.n_mu, 2 * r.n_mu)), (False, slice(0, r.n_mu))):
            m = up == side  # each hemisphere interpolates inside its own block of rows
            if np.any(m):
                out[m] = trilinear(table[:, rows], c0[m], j[m], c2[m])
        return out

    def radiance(self, x, mu, phi_rad) -> np.ndarray:
        """``L0_d`` (n, 3) at relative depth ``x``, view cosine ``mu`` (+ looking up) and
        view azimuth from the sun ``phi`` [rad, 0..pi] (1-D arrays) [E per sr]."""
        x, mu, phi = (np.asarray(a, dtype=np.float64) for a in (x, mu, phi_rad))
        cf, B = self.closed_form(x, mu, phi)
        return B * self._fetch(self.smooth, x, mu, phi) + cf

    def in_scatter(self, x, mu, phi_rad, direct: bool = True) -> np.ndarray:
        """``j0`` (n, 3) [E per sr]: the diffuse field's in-scatter per unit optical depth,
        plus the direct beam's (``direct``); ``sigma_s0 (phase * L0) = sigma_t0 j0``."""
        x, mu, phi = (np.asarray(a, dtype=np.float64) for a in (x, mu, phi_rad))
        j = self._fetch(self.source, x, mu, phi)
        return j + self.direct_source(x, mu, phi) if direct else j


# ----------------------------------------------------------------- building
def _view_grid(r: FieldResolution):
    mu = view_nodes(r.n_mu)
    phi = np.linspace(0.0, math.pi, r.n_phi)
    return mu, phi


def _quadrature(r: FieldResolution):
    """Input directions (cosine, azimuth in (0, pi) [rad]) and weights of the phase
    quadrature: Gauss-Legendre per hemisphere x midpoint azimuths (each standing for
    itself and its mirror ``-phi``)."""
    t, wt = np.polynomial.legendre.leggauss(r.quad_mu)
    mu = np.concatenate([-(t + 1) / 2, (t + 1) / 2])
    wmu = np.concatenate([wt, wt]) / 2
    phi = (np.arange(r.quad_phi) + 0.5) * math.pi / r.quad_phi
    M, P = np.meshgrid(mu, phi, indexing="ij")
    W = (wmu[:, None] * np.full(r.quad_phi, math.pi / r.quad_phi)[None, :])
    return M.ravel(), P.ravel(), W.ravel()


def phase_operator(g: float, mu_out, phi_out, mu_in, phi_in, w_in, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo:hi`` of the quadrature matrix ``K[o, k]`` with ``sum_k K[o, k] f(v_k) ~=
    int p(v_o . v') f(v') dOmega'`` for ``f`` symmetric in azimuth (inputs on (0, pi) stand
    for ``+-phi``); each row renormalised to sum to 1."""
    from analysis import disort

    mo, po = mu_out[lo:hi, None], phi_out[lo:hi, None]
    so, si = np.sqrt(np.clip(1 - mo * mo, 0, 1)), np.sqrt(np.clip(1 - mu_in * mu_in, 0, 1))[None, :]
    a, b = mo * mu_in[None, :], so * si
    K = (disort.hg_phase(a + b * np.cos(po - phi_in[None, :]), g)
         + disort.hg_phase(a + b * np.cos(po + phi_in[None, :]), g)) * w_in[None, :]
    return K / K.sum(axis=1, keepdims=True)


_CACHE: dict = {}


def build_field(physics: ScenePhysics, resolution: FieldResolution = FieldResolution(),
                cache: bool = True) -> PlaneParallelField:
    """Solve the scene's slab per channel and tabulate ``L0_d``'s remainder and ``j0`` (cached;
    a grey scene solves once). Cost at the default resolution: docs/PHYSICS.md 15.7."""
    from analysis import disort

    key = (physics.key(), resolution)
    if cache and key in _CACHE:
        _CACHE[key] = _CACHE.pop(key)
        return _CACHE[key]
    t0 = time.perf_counter()
    r = resolution
    x = depth_nodes(r.n_x)
    mu, phi = _view_grid(r)
    MO, PO = (a.ravel() for a in np.meshgrid(mu, phi, indexing="ij"))
    mq, pq, wq = _quadrature(r)
    shape = (r.n_x, 2 * r.n_mu, r.n_phi)
    smooth, source = np.empty(shape + (3,)), np.empty(shape + (3,))
    slabs = [physics.slab(c) for c in range(3)]
    deltas = np.zeros(3)
    for c, slab in enumerate(slabs):
        same = next((k for k in range(c) if slabs[k] == slab), None)
        if same is not None:
            smooth[..., c], source[..., c], deltas[c] = smooth[..., same], source[..., same], deltas[same]
            continue
        sol = disort.solve(slab)
        deltas[c] = sol.f
        tau = slab.tau * x
        L = sol.radiance(tau[:, None, None], mu[None, :, None], np.degrees(phi)[None, None, :])
        t3, md, p3 = tau[:, None, None], -mu[None, :, None], np.degrees(phi)[None, None, :]
        B = sol._boundary_factor(t3, md) + np.zeros(shape)
        rem = (L - sol._closed_form(t3, md, p3)) / np.where(B > 0, B, 1.0)
        # rows where B = 0 (no optical distance to the source boundary): the limit of rem / B
        rem[0, r.n_mu:] = 2 * rem[1, r.n_mu:] - rem[2, r.n_mu:]  # top, looking up
        rem[-1, :r.n_mu] = 2 * rem[-2, :r.n_mu] - rem[-3, :r.n_mu]  # ground, looking down
        smooth[..., c] = rem
        L_in = sol.radiance(tau[:, None], mq[None, :], np.degrees(pq)[None, :])  # (n_x, inputs)
        j = np.empty((r.n_x, MO.size))
        for lo in range(0, MO.size, QUAD_BLOCK):
            hi = min(lo + QUAD_BLOCK, MO.size)
            j[:, lo:hi] = L_in @ phase_operator(slab.g, MO, PO, mq, pq, wq, lo, hi).T
        source[..., c] = slab.albedo * j.reshape(shape)
    out = PlaneParallelField(physics, r, smooth, source, np.array([s.tau for s in slabs]), deltas,
                             build_s=time.perf_counter() - t0)
    if cache:
        _CACHE[key] = out
        while len(_CACHE) > FIELD_CACHE:
            _CACHE.pop(next(iter(_CACHE)))
    return out


# ----------------------------------------------------------------- accuracy
#: Scattering-cosine (HG inverse-CDF, Gauss-Legendre) and azimuth (midpoint) nodes of the
#: reference in-scatter of :func:`reference_in_scatter` [1].
REF_U, REF_PSI = 64, 128


def hg_cosine(u, g: float):
    """Inverse of the HG cumulative distribution in the scattering cosine, ``u`` in [0, 1]."""
    u = np.asarray(u, dtype=np.float64)
    if abs(g) < 1e-6:
        return 1 - 2 * u
    s = (1 - g * g) / (1 - g + 2 * g * u)
    return (1 + g * g - s * s) / (2 * g)


def reference_in_scatter(sol, tau, mu, phi_rad, n_u: int = REF_U, n_psi: int = REF_PSI) -> np.ndarray:
    """``w int p L0_d dOmega'`` at one depth per point, from the solver directly: the
    integral in the phase function's own variables (``u`` = its CDF in the scattering
    cosine, Gauss-Legendre; azimuth about ``v``, midpoint), so the peak costs no nodes."""
    t, wt = np.polynomial.legendre.leggauss(n_u)
    u, wu = (t + 1) / 2, wt / 2
    ct = hg_cosine(u, sol.slab.g)
    st = np.sqrt(np.clip(1 - ct * ct, 0, 1))
    psi = (np.arange(n_psi) + 0.5) * 2 * math.pi / n_psi
    out = np.empty(np.shape(tau))
    for i, (tt, m, p) in enumerate(zip(np.ravel(tau), np.ravel(mu), np.ravel(phi_rad))):
        v = np.array([math.sqrt(max(0.0, 1 - m * m)) * math.cos(p), math.sqrt(max(0.0, 1 - m * m)) * math.sin(p), m])
        e1 = np.cross(v, [0.0, 0.0, 1.0] if abs(m) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(v, e1)
        d = (ct[:, None, None] * v + st[:, None, None] * (np.cos(psi)[None, :, None] * e1
                                                          + np.sin(psi)[None, :, None] * e2))
        L = sol.radiance(np.full(d.shape[:2], tt), np.clip(d[..., 2], -1, 1), np.degrees(np.arctan2(d[..., 1], d[..., 0])))
        out.flat[i] = sol.slab.albedo * np.sum(wu * L.mean(axis=1))
    return out


def field_error(physics: ScenePhysics, resolution: FieldResolution = FieldResolution(), depths: int = 12,
                directions: int = 100, source_points: int = 24, seed: int = 0) -> dict:
    """Relative errors of the tables against the solver asked directly (channel 0), at
    random relative depths (half uniform, half cubed toward the top, where the field
    changes fastest) and directions uniform on the sphere: ``radiance`` ((depths *
    directions,) errors of ``L0_d``) and ``source`` ((source_points,) errors of the
    diffuse ``j0`` against :func:`reference_in_scatter`)."""
    from analysis import disort

    rng = np.random.default_rng(seed)
    fld = build_field(physics, resolution)
    sol = disort.solve(physics.slab(0))
    T = fld.tau_total[0]
    u = rng.uniform(0, 1, depths)
    x = np.repeat(np.where(np.arange(depths) % 2 == 0, u, u ** 3), directions)
    mu, phi = rng.uniform(-1, 1, x.size), rng.uniform(0, math.pi, x.size)
    truth = sol.radiance(x * T, mu, np.degrees(phi))
    got = fld.radiance(x, mu, phi)[:, 0]
    ok = truth > 0
    pick = rng.choice(x.size, source_points, replace=False)
    j_ref = reference_in_scatter(sol, x[pick] * T, mu[pick], phi[pick])
    j_got = fld.in_scatter(x[pick], mu[pick], phi[pick], direct=False)[:, 0]
    return {"radiance": np.abs(got[ok] - truth[ok]) / truth[ok], "source": np.abs(j_got - j_ref) / j_ref,
            "source_ref": j_ref, "source_got": j_got}


# ----------------------------------------------------------------- Dr.Jit
def textures(mi, fld: PlaneParallelField) -> dict:
    """The two tables as Dr.Jit ``Texture3f`` (float32, linear, clamped), keyed
    ``"smooth"`` and ``"source"`` (the variant must be set)."""
    import drjit as dr

    return {name: mi.Texture3f(mi.TensorXf(np.ascontiguousarray(getattr(fld, name), dtype=np.float32)),
                               use_accel=False, filter_mode=dr.FilterMode.Linear, wrap_mode=dr.WrapMode.Clamp)
            for name in ("smooth", "source")}


def texture_fetch(mi, tex, resolution: FieldResolution, x, mu, phi_rad):
    """Trilinear fetch (``mi.Color3f``) of a table texture at relative depth ``x``, view
    cosine ``mu`` and view azimuth from the sun ``phi`` [rad, 0..pi] (Dr.Jit Float32):
    the fractional indices of :mod:`analysis.corrected.table`, texel centres ``(c + 0.5)
    / n``, the row clamped inside its hemisphere's block."""
    import drjit as dr

    r = resolution
    x = dr.clip(x, 0.0, 1.0)
    half = 2.0 * dr.asin(dr.sqrt(dr.minimum(x, 1.0 - x)))
    c0 = dr.select(x <= 0.5, half, dr.pi - half) * ((r.n_x - 1) / math.pi)
    j = dr.asin(dr.minimum(dr.abs(mu), 1.0)) * ((r.n_mu - 1) / (0.5 * math.pi))
    row = dr.clip(j, 0.0, r.n_mu - 1.0) + dr.select(mu >= 0, float(r.n_mu), 0.0)
    c2 = dr.clip(phi_rad, 0.0, math.pi) * ((r.n_phi - 1) / math.pi)
    v = tex.eval(mi.Point3f((c2 + 0.5) / r.n_phi, (row + 0.5) / (2 * r.n_mu), (c0 + 0.5) / r.n_x))
    return mi.Color3f(v[0], v[1], v[2])
