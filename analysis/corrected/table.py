"""A small precomputed table of the scene slab's discrete-ordinates solution.

The tables (one per scene, RGB in the last axis) and their trilinear fetch, written so
that numpy (float32 or float64) and the exported GLSL (``analysis/glsl/table.glsl``)
compute the same numbers in the same order:

* ``radiance`` (n_x, 2 n_mu, n_phi, 3): ``I(tau, w)`` [E per sr], the diffuse field at
  optical depth ``tau`` arriving from view direction ``w`` (:meth:`analysis.disort.Solution.
  radiance`: the sun's delta excluded; sky at the top, ground at the bottom);
* ``irradiance`` (n_xe, n_theta, n_az, 3): ``E(tau, n)`` [E], sun plus diffuse sky on a
  plane of unit normal ``n`` (:meth:`~analysis.disort.Solution.irradiance`).

Axes (all closed form, invertible in a shader):

* relative depth ``x = tau / tau_total`` in [0, 1] (the same for every channel: the
  profile's shape is shared, only ``mfp`` scales it), nodes ``x_i = (1 - cos(pi i /
  (n - 1))) / 2``, crowded toward both boundaries where the solver's fast modes live;
  coordinate ``acos(1 - 2 x) (n - 1) / pi`` (evaluated as ``2 asin(sqrt(x))``);
* view cosine ``mu = w_z``: two hemispheres of ``n_mu`` nodes each, uniform in elevation
  ``e_j = (pi/2) j / (n_mu - 1)`` from the horizon, ``mu = -sin e_j`` (row ``j``, looking
  down) and ``+sin e_j`` (row ``n_mu + j``, looking up), the horizontal row of each
  taken at ``|mu| = HORIZON_MU`` on its own side: the field jumps at the horizon on a
  boundary (sky above the top), and the split keeps interpolation from smearing it;
* azimuth from the sun ``phi`` in [0, 180] deg (the field is symmetric), uniform;
* panel normals: polar angle ``theta = acos(n_z)`` in [0, 180] deg uniform, normal
  azimuth from the sun in [0, 180] deg uniform.

Interpolation error against the solver itself is measured by :func:`interpolation_error`
(figures and bounds in ``tests/test_corrected.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.corrected.physics import ScenePhysics

#: |view cosine| of the horizontal rows (the solver's own horizontal limit is 1e-8) [1].
HORIZON_MU = 1e-6
#: Tables kept by :func:`build_table` (least recently used dropped) [1].
TABLE_CACHE = 8


def check_node_counts(resolution) -> None:
    """Raise ``ValueError`` unless every field of the dataclass ``resolution`` is an integer
    node count >= 2 (a table axis needs two nodes to interpolate between)."""
    for name, value in resolution.__dict__.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 2:
            raise ValueError(f"{type(resolution).__name__}.{name}={value!r} must be an integer >= 2")


@dataclass(frozen=True)
class TableResolution:
    """Nodes per axis of the two tables (each >= 2)."""

    n_x: int = 65  #: relative depths of the radiance table (33 left the inside_up image 0.7 % dark: measured)
    n_mu: int = 25  #: view cosines per hemisphere
    n_phi: int = 37  #: azimuths in [0, 180] deg (5 deg steps)
    n_xe: int = 17  #: relative depths of the irradiance table
    n_theta: int = 13  #: normal polar angles in [0, 180] deg (15 deg steps)
    n_az: int = 7  #: normal azimuths in [0, 180] deg (30 deg steps)

    def __post_init__(self):
        check_node_counts(self)

    @property
    def bytes(self) -> int:
        """Size of both tables as float32 RGB [bytes]."""
        return 12 * (self.n_x * 2 * self.n_mu * self.n_phi + self.n_xe * self.n_theta * self.n_az)


@dataclass(frozen=True)
class DisortTable:
    """The two tables of one scene (float64; cast to float32 for a shader)."""

    resolution: TableResolution
    radiance: np.ndarray  #: (n_x, 2 n_mu, n_phi, 3) [E per sr]
    irradiance: np.ndarray  #: (n_xe, n_theta, n_az, 3) [E]
    tau_total: np.ndarray  #: (3,) vertical optical depth of the layer per channel [1]


# ----------------------------------------------------------------- axes
def depth_nodes(n: int) -> np.ndarray:
    """Relative depths ``x_i = (1 - cos(pi i/(n-1)))/2`` (0 and 1 exact)."""
    x = 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / (n - 1)))
    x[0], x[-1] = 0.0, 1.0
    return x


def depth_coord(x, n: int):
    """Fractional node index of relative depth ``x`` (clamped to [0, 1])."""
    x = np.clip(np.asarray(x), 0, 1)
    one = x.dtype.type(1)
    # acos(1 - 2x) written as 2 asin(sqrt(x)) (and its mirror): no cancellation in 1 - 2x
    # near the top, where float32 would lose the depth of an eye a few mfp down a thick layer
    half = 2 * np.arcsin(np.sqrt(np.minimum(x, 1 - x)))
    return np.where(x <= 0.5, half, one * math.pi - half) * one * ((n - 1) / math.pi)


def view_nodes(n_mu: int) -> np.ndarray:
    """(2 n_mu,) view cosines of the radiance rows (see the module docstring)."""
    mu = np.sin(0.5 * np.pi * np.arange(n_mu) / (n_mu - 1))
    mu[0], mu[-1] = HORIZON_MU, 1.0
    return np.concatenate([-mu, mu])


def view_coord(mu, n_mu: int):
    """Fractional row ``j`` of view cosine ``mu`` inside its hemisphere's block, and
    whether that block is the upper one (``mu >= 0``)."""
    mu = np.asarray(mu)
    one = mu.dtype.type(1)
    j = np.arcsin(np.minimum(np.abs(mu), one)) * one * ((n_mu - 1) / (0.5 * math.pi))
    return j, mu >= 0


def azimuth_coord(phi_rad, n: int):
    """Fractional index of an azimuth from the sun ``phi`` in [0, pi] [rad]."""
    phi = np.asarray(phi_rad)
    return phi * phi.dtype.type((n - 1) / math.pi)


def folded_azimuth(vx, vy, sun_dir):
    """Azimuth in [0, pi] [rad] between the horizontal part of ``(vx, vy)`` and the sun's;
    0 where the vector is vertical."""
    vx, vy = np.asarray(vx), np.asarray(vy)
    sx, sy = (vx.dtype.type(c) for c in _sun_azimuth_unit(sun_dir))
    dot = vx * sx + vy * sy
    cross = np.abs(vx * sy - vy * sx)
    flat = (np.abs(dot) + cross) == 0
    return np.where(flat, vx.dtype.type(0), np.arctan2(cross, np.where(flat, 1, dot)))


def _sun_azimuth_unit(sun_dir) -> tuple:
    s = np.asarray(sun_dir, dtype=np.float64)
    r = math.hypot(s[0], s[1])
    return (1.0, 0.0) if r == 0 else (s[0] / r, s[1] / r)


# ----------------------------------------------------------------- building
_CACHE: dict = {}


def build_table(physics: ScenePhysics, resolution: TableResolution = TableResolution(),
                cache: bool = True) -> DisortTable:
    """Solve the scene's slab per channel (:mod:`analysis.disort`) and tabulate it (cached;
    ``cache=False`` solves afresh and keeps nothing: what a recomputation costs).

    Cost at the default resolution: about 2 s for the radiance and 2 s for the
    irradiance table per distinct channel (a grey scene solves once)."""
    from analysis import disort

    key = (physics.key(), resolution)
    if cache and key in _CACHE:
        _CACHE[key] = _CACHE.pop(key)
        return _CACHE[key]
    r = resolution
    x, xe = depth_nodes(r.n_x), depth_nodes(r.n_xe)
    mu = view_nodes(r.n_mu)
    phi = np.linspace(0.0, 180.0, r.n_phi)
    theta = np.radians(np.linspace(0.0, 180.0, r.n_theta))
    az = np.radians(np.linspace(0.0, 180.0, r.n_az))
    th, a = np.meshgrid(theta, az, indexing="ij")
    normals = np.stack([np.sin(th) * np.cos(a), np.sin(th) * np.sin(a), np.cos(th)], axis=-1)
    rad = np.empty((r.n_x, 2 * r.n_mu, r.n_phi, 3))
    irr = np.empty((r.n_xe, r.n_theta, r.n_az, 3))
    slabs = [physics.slab(c) for c in range(3)]
    for c, slab in enumerate(slabs):
        same = next((k for k in range(c) if slabs[k] == slab), None)
        if same is not None:
            rad[..., c], irr[..., c] = rad[..., same], irr[..., same]
            continue
        sol = disort.solve(slab)
        T = slab.tau
        rad[..., c] = sol.radiance(T * x[:, None, None], mu[None, :, None], phi[None, None, :])
        irr[..., c] = sol.irradiance((T * xe)[:, None, None], normals[None]).reshape(irr.shape[:-1])
    table = DisortTable(r, rad, irr, np.array([s.tau for s in slabs]))
    if not cache:
        return table
    _CACHE[key] = table
    while len(_CACHE) > TABLE_CACHE:
        _CACHE.pop(next(iter(_CACHE)))
    return table


# ----------------------------------------------------------------- fetching
def trilinear(table: np.ndarray, c0, c1, c2) -> np.ndarray:
    """Trilinear fetch of ``table`` (n0, n1, n2, 3) at fractional indices ``c0, c1, c2``
    (1-D, same length; clamped to the table), in the type of the coordinates, weights
    ``(1 - f) a + f b`` per axis: what the shaders' filtered fetch (LINEAR, CLAMP_TO_EDGE)
    computes where the sampler filters with float weights (Mesa's llvmpipe does: 3.5e-6
    relative at most on the study's scenes; hardware with 8-bit weights differs by up to
    1/512 of a neighbour difference)."""
    coords = [np.asarray(c) for c in (c0, c1, c2)]
    dt = coords[0].dtype
    tab = table.astype(dt, copy=False)
    idx, frac = [], []
    for c, n in zip(coords, table.shape[:3]):
        c = np.clip(c, 0, n - 1)
        i = np.minimum(np.floor(c).astype(np.int64), n - 2)
        idx.append(i)
        frac.append((c - i)[:, None])
    (i0, i1, i2), (f0, f1, f2) = idx, frac

    def lerp2(a):  # bilinear in axes 1, 2 at depth index a
        lo = tab[a, i1, i2] * (1 - f2) + tab[a, i1, i2 + 1] * f2
        hi = tab[a, i1 + 1, i2] * (1 - f2) + tab[a, i1 + 1, i2 + 1] * f2
        return lo * (1 - f1) + hi * f1

    return lerp2(i0) * (1 - f0) + lerp2(i0 + 1) * f0


def radiance_at(table: DisortTable, x, mu, phi_rad) -> np.ndarray:
    """``I(tau, w)`` (n, 3) from the table at relative depth ``x``, view cosine ``mu`` and
    azimuth ``phi`` [rad, 0..pi] (1-D arrays)."""
    r = table.resolution
    j, up = view_coord(mu, r.n_mu)
    c0, c2 = depth_coord(x, r.n_x), azimuth_coord(phi_rad, r.n_phi)
    out = np.empty(np.shape(c0) + (3,), dtype=np.asarray(c0).dtype)
    for side, rows in ((True, slice(r.n_mu, 2 * r.n_mu)), (False, slice(0, r.n_mu))):
        m = up == side  # each hemisphere interpolates inside its own block of rows
        if np.any(m):
            out[m] = trilinear(table.radiance[:, rows], c0[m], j[m], c2[m])
    return out


def irradiance_at(table: DisortTable, x, nz, naz_rad) -> np.ndarray:
    """``E(tau, n)`` (n, 3) at relative depth ``x`` for normals of z-component ``nz`` and
    azimuth from the sun ``naz`` [rad, 0..pi] (1-D arrays)."""
    r = table.resolution
    one = np.asarray(nz).dtype.type(1)
    theta = np.arccos(np.clip(nz, -one, one))
    return trilinear(table.irradiance, depth_coord(x, r.n_xe), azimuth_coord(theta, r.n_theta),
                     azimuth_coord(naz_rad, r.n_az))


# ----------------------------------------------------------------- accuracy
def interpolation_error(physics: ScenePhysics, resolution: TableResolution = TableResolution(), depths: int = 16,
                        directions: int = 200, seed: int = 0) -> dict:
    """Relative error of the table against the solver asked directly (channel 0), at
    ``depths`` random relative depths (uniform, plus cubed toward the top where the
    field changes fastest) x ``directions`` random view directions (uniform on the
    sphere) and as many random normals: ``{"radiance": r, "irradiance": e}``, each the
    (depths * directions,) array of ``|table - solver| / solver`` where the solver's value
    is positive. Costs one solver run per depth (about 50-75 ms each) plus the table."""
    from analysis import disort

    rng = np.random.default_rng(seed)
    table = build_table(physics, resolution)
    sol = disort.solve(physics.slab(0))
    u = rng.uniform(0, 1, depths)
    x = np.repeat(np.where(np.arange(depths) % 2 == 0, u, u ** 3), directions)
    mu, phi = rng.uniform(-1, 1, x.size), rng.uniform(0, math.pi, x.size)
    truth = sol.radiance(x * table.tau_total[0], mu, np.degrees(phi))
    n = rng.normal(size=(x.size, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n_az = folded_azimuth(n[:, 0], n[:, 1], physics.sun_dir)
    # the solver's x axis points toward the sun's azimuth: the normal in that frame
    n_sun = np.stack([np.sin(np.arccos(n[:, 2])) * np.cos(n_az), np.sin(np.arccos(n[:, 2])) * np.sin(n_az), n[:, 2]], -1)
    e_truth = sol.irradiance(x * table.tau_total[0], n_sun)
    out = {}
    for name, got, ref in (("radiance", radiance_at(table, x, mu, phi)[:, 0], truth),
                           ("irradiance", irradiance_at(table, x, n[:, 2], n_az)[:, 0], e_truth)):
        ok = ref > 0
        out[name] = np.abs(got[ok] - ref[ok]) / ref[ok]
    return out
