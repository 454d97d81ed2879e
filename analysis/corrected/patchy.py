"""Corrected methods for unresolved variability (patchy haze): ``effective`` and ``column``.

The haze's extinction with a density field is ``sigma_t(p) = sigma_t0 f(z) d(p)``
(:mod:`plugins.density_field`). The plane-parallel methods (``table``, ``twostream``) see
only the mean, ``sigma_t0 f(z) <d>``; these two add what the 3-D radiative-transfer
literature's cheap corrections add (docs/PHYSICS.md, 14). Both stand on ``twostream``'s
light field (:mod:`analysis.corrected.twostream`), whose pixel ``T L_bg + int J e^-t dt``
names the view ray's transmittance in both terms (``table``'s pixel is a difference of two
fetched radiances, with no transmittance to replace on sky pixels).

``effective`` (the field's statistics, not the realisation): the view ray's transmittance
``exp(-t)`` over ``t`` mean slant optical depths is replaced by the ensemble mean
``<exp(-tau)>`` of a gamma-distributed ``tau`` of mean ``t`` and variance ``CV^2 t^2
g(s / ell)`` (``s`` the path's length in the medium, ``g`` the exponential correlation
function integrated twice along it, :func:`path_variance_factor`), which is
``exp(-t log1p(theta) / theta)``, ``theta = CV^2 t g``  (:func:`effective_depth`). The path
radiance is ``int J(t) (-dT/dt) dt`` (the ensemble mean of ``int sigma J exp(-tau)`` where
the source per unit optical depth ``J`` does not depend on the realisation); it is
integrated exactly for ``T`` interpolated piecewise-exponentially between
:data:`EFFECTIVE_SEGMENTS` nodes (geometric in distance, :func:`effective_nodes`), each piece
``twostream``'s closed form with its own attenuation rate. The sun's beam and the diffuse
field stay the mean slab's.

``column`` (the realisation, the independent-column idea): the view ray's transmittance
from the density it crosses, marched through the field (:data:`COLUMN_STEPS_PER_VOXEL`
steps per smallest voxel, at most :data:`COLUMN_MAX_STEPS`, over at most
:data:`COLUMN_TAU_MAX` mean free paths of the ground's mean extinction; the rest of the
segment in closed form in the mean field): per step the density at its midpoint times the
profile's closed-form optical depth of the step. The light field at each point is the mean
slab's ``twostream`` field at the optical depth of the *vertical* column above the point
(independent pixel approximation; the sun's beam too follows that column, not the slant
path toward the sun), read from a precomputed 3-D table of the column's profile-weighted
mean density (:func:`column_table`), looked up by the same rule as the field. A constant
field ``c`` gives ``twostream`` of the mean slab exactly (up to rounding).

Both take a :class:`PatchyPhysics`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from analysis.corrected import twostream as TS
from analysis.corrected.physics import ScenePhysics
from analysis.corrected.segments import FLAT_MU, pixel_inputs

#: Pieces of ``effective``'s piecewise-exponential transmittance along a view ray [1].
EFFECTIVE_SEGMENTS = 6
#: Ratio of successive nodes' distances (geometric nodes) [1].
EFFECTIVE_RATIO = 4.0
#: The first node at this fraction of min(ell, mean free path at the segment's start) [1].
EFFECTIVE_FIRST = 0.25
#: Below these arguments ``g(x)`` and ``log1p(y) / y`` by their Taylor series (no cancellation) [1].
G_SERIES, LOG1P_SERIES = 0.5, 0.1
#: ``column``: march steps per smallest voxel edge, and at most this many steps per ray [1].
COLUMN_STEPS_PER_VOXEL, COLUMN_MAX_STEPS = 2, 256
#: ``column``: the march covers at most this many mean free paths (ground, mean density) [1].
COLUMN_TAU_MAX = 20.0
#: ``column``: nodes of the column table per voxel in z, and integration sub-steps per node interval [1].
COLUMN_NODES_PER_VOXEL, COLUMN_SUBSTEPS = 2, 4


# ----------------------------------------------------------------- the parameters
@dataclass(frozen=True)
class PatchyPhysics:
    """The scene's physics with its density field. ``physics``: the extinction of density 1
    (the scene's ``mfp``; the field multiplies it); ``field``: the realisation (None: a
    constant ``mean_density``), a :class:`plugins.density_field.DensityField` placed as the
    medium places it (the library reads it through its ``lookup`` and never imports the
    plugin: ``hazestudy.scenes.patchy.patchy_physics`` builds it from a scene);
    ``cv`` and ``correlation_length`` [m]: the field's statistics (``effective``'s inputs);
    ``mean_density``: ``<d>``, the voxels' mean."""

    physics: ScenePhysics
    field: object = None
    cv: float = 0.0
    correlation_length: float = 0.0
    mean_density: float = 1.0

    def __post_init__(self):
        for name in ("cv", "correlation_length", "mean_density"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"PatchyPhysics.{name}={v!r} must be a finite number >= 0")
            object.__setattr__(self, name, float(v))
        if self.mean_density <= 0:
            raise ValueError(f"PatchyPhysics.mean_density={self.mean_density!r} must be > 0 (an empty field has no haze)")

    @property
    def sun_dir(self) -> np.ndarray:
        return self.physics.sun_dir

    @property
    def layer_top(self) -> float:
        return self.physics.layer_top

    @property
    def sky_radiance(self) -> np.ndarray:
        return self.physics.sky_radiance

    @property
    def mean_physics(self) -> ScenePhysics:
        """The plane-parallel slab of the mean extinction ``sigma_t0 f(z) <d>``."""
        return dataclasses.replace(self.physics, mfp=self.physics.mfp / self.mean_density)

    def key(self) -> tuple:
        """Hashable identity (for caches): the physics, the field's contents and placement."""
        f = self.field
        fk = None if f is None else (hashlib.sha256(f.data.tobytes()).hexdigest(), f.data.shape, f.origin, f.size,
                                     f.periodic, f.filter)
        return (self.physics.key(), fk, self.cv, self.correlation_length, self.mean_density)


def measured_length(field) -> float:
    """The field's correlation length [m] (:func:`analysis.fields.correlation_length`, 1/e
    of the autocorrelation) averaged over its axes of >= 4 voxels; ValueError if none falls to 1/e."""
    from analysis import fields

    nx, ny, nz = field.shape_xyz
    spacing = (field.size[2] / nz, field.size[1] / ny, field.size[0] / nx)
    axes = tuple(a for a, n in enumerate(field.data.shape) if n >= 4)
    ell = fields.correlation_length(field.data, spacing, axes) if axes else float("nan")
    if not math.isfinite(ell):
        raise ValueError("the density field's correlation length cannot be measured (no axis of >= 4 voxels whose "
                         "autocorrelation falls to 1/e within half the array): give it (--param ell=...)")
    return ell


# ----------------------------------------------------------------- effective transmittance
def path_variance_factor(x):
    """``g(x) = 2 (x - 1 + e^-x) / x^2``: the variance of the optical depth over a path of
    ``x`` correlation lengths, relative to ``CV^2 t^2``, for the exponential correlation
    ``rho(r) = exp(-r / ell)`` (``g(0) = 1``, ``g -> 2 / x`` for ``x >> 1``, 0 at ``x = inf``);
    Taylor series below :data:`G_SERIES`. In the type of ``x``."""
    x = np.asarray(x)
    one = x.dtype.type(1)
    small = one + x * (-one / 3 + x * (one / 12 + x * (-one / 60 + x * (one / 360 + x * (-one / 2520 + x * (
        one / 20160 + x * (-one / 181440 + x * (one / 1814400))))))))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        xs = np.where(x < G_SERIES, one, x)
        big = np.where(np.isinf(xs), 0, 2 * (xs - 1 + np.exp(-xs)) / (xs * xs))
    return np.where(x < G_SERIES, small, big).astype(x.dtype)


def log1p_ratio(y):
    """``log1p(y) / y`` for ``y >= 0`` (1 at 0; Taylor series below :data:`LOG1P_SERIES`)."""
    y = np.asarray(y)
    one = y.dtype.type(1)
    small = one + y * (-one / 2 + y * (one / 3 + y * (-one / 4 + y * (one / 5 + y * (-one / 6 + y * (
        one / 7 - y / 8))))))
    ys = np.where(y < LOG1P_SERIES, one, y)
    return np.where(y < LOG1P_SERIES, small, np.log1p(ys) / ys).astype(y.dtype)


def effective_depth(t, s, cv: float, ell: float):
    """``-ln <exp(-tau)>`` for ``tau`` gamma-distributed with mean ``t`` (mean slant optical
    depth) and variance ``CV^2 t^2 g(s / ell)`` over a path of length ``s`` [m]: ``t
    log1p(theta) / theta`` with ``theta = CV^2 t g``; ``<= t`` (equal where ``cv`` or
    ``ell`` is 0). ``t``, ``s`` broadcast; in the type of ``t``."""
    t = np.asarray(t)
    dt = t.dtype.type
    if cv == 0 or ell == 0:
        return t
    with np.errstate(invalid="ignore"):
        theta = dt(cv * cv) * t * path_variance_factor(np.asarray(s, t.dtype) * dt(1 / ell))
    return t * log1p_ratio(np.where(np.isfinite(theta), theta, 0).astype(t.dtype))


def asymptotic_rate(sigma, cv: float, ell: float):
    """``d tau_e / dt`` far along a path of extinction ``sigma`` [1/m]: ``log1p(theta) / theta``,
    ``theta = 2 CV^2 sigma ell`` (the limit of :func:`effective_depth` over ``t``)."""
    sigma = np.asarray(sigma)
    return log1p_ratio((sigma.dtype.type(2 * cv * cv * ell) * sigma).astype(sigma.dtype))


def effective_nodes(first, segments: int = EFFECTIVE_SEGMENTS, ratio: float = EFFECTIVE_RATIO):
    """Distances [m] ``(n, segments - 1)`` of the inner nodes: ``first * ratio^k``, ``k = 0 ..
    segments - 2`` (``first`` (n,))."""
    first = np.asarray(first)
    return first[:, None] * (first.dtype.type(ratio) ** np.arange(segments - 1)).astype(first.dtype)


# ----------------------------------------------------------------- the view ray's segment
def medium_segment(q: dict, physics: ScenePhysics) -> tuple:
    """``(z0, s0, length)``, each (n,): the height [m] where each view ray's in-medium
    segment starts, its distance from the eye [m] and its length [m] (inf: a horizontal sky
    ray inside the medium; 0: no medium), for the slab ``0 <= z <= box_top``."""
    d, dt = q["d"], q["d"].dtype
    mu = np.clip(d[:, 2], -1, 1)
    top, eye = dt.type(physics.box_top), q["eye_z"]
    inside = 0 <= eye <= top
    flat = np.abs(mu) < FLAT_MU
    with np.errstate(divide="ignore", invalid="ignore"):
        if inside:
            z0, s0 = np.full(mu.shape, eye, dt), np.zeros(mu.shape, dt)
            exit_ = np.where(flat, np.inf, np.where(mu > 0, (top - eye) / mu, eye / -mu))
        else:  # above: only rays looking down enter, at the top
            down = (mu < 0) & ~flat
            z0 = np.full(mu.shape, top, dt)
            s0 = np.where(down, (eye - top) / -np.where(down, mu, -1), np.inf).astype(dt)
            exit_ = np.where(down, top / -np.where(down, mu, -1), 0)
        length = np.minimum(exit_, np.maximum(q["dist"] - np.where(np.isfinite(s0), s0, 0), 0))
    return z0, np.where(np.isfinite(s0), s0, 0).astype(dt), np.where(np.isfinite(s0), length, 0).astype(dt)


def slant_depth(physics: ScenePhysics, z0, mu, s):
    """(n, 3) slant optical depth from height ``z0`` over ``s`` [m] (n,) along view cosine
    ``mu``, the profile in closed form (:meth:`ScenePhysics.antiderivative_step`; local
    extinction x length below :data:`FLAT_MU`)."""
    dt = np.asarray(z0).dtype
    top = dt.type(physics.box_top)
    flat = np.abs(mu) < FLAT_MU
    local = np.stack([physics.extinction(z0, c) for c in range(3)], -1)
    with np.errstate(invalid="ignore", over="ignore"):
        dz = np.clip(np.where(np.isinf(s), np.sign(mu) * np.inf, s * mu), -z0, top - z0).astype(dt)
        vert = np.abs(physics.antiderivative_step(z0, np.where(flat, 0, dz).astype(dt)))[:, None] \
            / physics.mfp.astype(dt) / np.where(flat, 1, np.abs(mu))[:, None]
        along = local * np.where(local > 0, s[:, None], 0)
    return np.where(flat[:, None], along, vert).astype(dt)


# ----------------------------------------------------------------- effective
def effective_radiance(geometry, pp: PatchyPhysics, segments: int = EFFECTIVE_SEGMENTS,
                       ratio: float = EFFECTIVE_RATIO) -> np.ndarray:
    """``effective``'s image S + (3,) (module docstring): ``T_e(L) L_bg + sum_k T_k c_k
    int_0^{dt_k} J e^{-c_k u} du`` over the pieces between the nodes."""
    mean = pp.mean_physics
    q = pixel_inputs(geometry, mean)
    dt = q["d"].dtype
    ts = TS.coefficients(mean)
    v = TS.view_terms(q, mean, ts)
    mu, L = v["mu"], v["length"]
    z0, _, seg = medium_segment(q, mean)
    local = np.stack([mean.extinction(z0, c) for c in range(3)], -1)
    lam = np.where(local.max(-1) > 0, 1 / np.maximum(local.max(-1), np.finfo(dt).tiny), np.inf)
    first = (dt.type(EFFECTIVE_FIRST) * np.minimum(dt.type(pp.correlation_length), lam)).astype(dt)
    nodes = np.minimum(effective_nodes(first, segments, ratio), seg[:, None])  # (n, K - 1)
    s_nodes = [np.zeros(mu.shape, dt)] + [nodes[:, k] for k in range(segments - 1)] + [seg]
    t_nodes = [np.zeros(L.shape, dt)] + [np.minimum(slant_depth(mean, z0, mu, s), L) for s in s_nodes[1:-1]] + [L]
    e_nodes = [effective_depth(t, s[:, None], pp.cv, pp.correlation_length) for t, s in zip(t_nodes, s_nodes)]
    tail = asymptotic_rate(local, pp.cv, pp.correlation_length)
    path = np.zeros(L.shape, dt)
    for k in range(segments):
        t_a, t_b, e_a, e_b = t_nodes[k], t_nodes[k + 1], e_nodes[k], e_nodes[k + 1]
        span = t_b - t_a
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(np.isinf(t_b), tail, np.where(span > 0, (e_b - e_a) / np.where(span > 0, span, 1), 1))
        rate = rate.astype(dt)
        piece = TS.path_radiance(mean, ts, v["tau_eye"] - mu[:, None] * t_a, mu, v["cos_sun"], span, rate)
        path = path + np.where(span > 0, np.exp(-e_a) * rate * piece, 0)
    out = np.exp(-e_nodes[-1]) * v["bg"] + path
    return out.reshape(q["shape"] + (3,))


class EffectiveMethod:
    """``effective``: twostream's field, the view ray's ensemble-mean transmittance."""

    name = "effective"
    params_type = PatchyPhysics

    def radiance(self, geometry, pp: PatchyPhysics) -> np.ndarray:
        return effective_radiance(geometry, pp)


# ----------------------------------------------------------------- column
_TABLES: dict = {}
#: Column tables kept (least recently used dropped) [1].
TABLE_CACHE = 4


def column_table(pp: PatchyPhysics):
    """The column table of ``pp``'s field: at the field's voxel-column centres ``(x_i, y_j)``
    and ``M = nz COLUMN_NODES_PER_VOXEL + 1`` heights ``z_m`` from the bottom to the top of
    the medium, the profile-weighted mean density of the vertical column above,
    ``r = int_z^top f d dz' / int_z^top f dz'`` (the density looked up by the field's own
    rule at the midpoints of :data:`COLUMN_SUBSTEPS` sub-steps per node interval, times the
    profile's closed-form integral over each; ``d`` itself at the top), placed as a
    ``DensityField`` (linear filter, the field's x-y placement and wrap, its texel
    centres on the nodes in z), so the column's optical depth at ``p`` is
    ``lookup(p) tau_1(z)`` with ``tau_1`` the density-1 profile's. A constant field ``c``
    gives ``r = c`` everywhere. Cached per field."""
    key = pp.key()
    if key in _TABLES:
        _TABLES[key] = _TABLES.pop(key)
        return _TABLES[key]
    f, phys = pp.field, pp.physics
    nx, ny, nz = f.shape_xyz
    m = nz * COLUMN_NODES_PER_VOXEL + 1
    top = phys.box_top
    step = top / (m - 1)
    xc = f.origin[0] + (np.arange(nx) + 0.5) * (f.size[0] / nx)
    yc = f.origin[1] + (np.arange(ny) + 0.5) * (f.size[1] / ny)
    zn = np.arange(m) * step
    zn[-1] = top
    sub = COLUMN_SUBSTEPS
    lo = zn[:-1, None] + (zn[1:, None] - zn[:-1, None]) * (np.arange(sub) / sub)  # (m - 1, sub)
    hi = np.concatenate([lo[:, 1:], zn[1:, None]], axis=1)
    weight = phys.antiderivative_step(lo, hi - lo)  # int f over each sub-step [m]
    zm = 0.5 * (lo + hi)
    shape = (zm.size, ny, nx)
    dens = f.lookup(np, *(np.broadcast_to(a, shape) for a in (xc[None, None, :], yc[None, :, None],
                                                              zm.reshape(-1, 1, 1))))
    dens = dens.reshape(m - 1, sub, ny, nx)
    above = np.sum(dens * weight[:, :, None, None], axis=1)[::-1].cumsum(axis=0)[::-1]  # from z_m to the top
    norm = phys.antiderivative_step(zn[:-1], top - zn[:-1])
    ratio = np.empty((m, ny, nx))
    ratio[:-1] = above / norm[:, None, None]
    xt, yt = np.meshgrid(xc, yc, indexing="xy")
    ratio[-1] = f.lookup(np, xt, yt, np.full(xt.shape, top))  # the limit z -> top
    table = dataclasses.replace(f, data=ratio, origin=(f.origin[0], f.origin[1], -0.5 * step),
                                size=(f.size[0], f.size[1], top + step), filter="linear")
    _TABLES[key] = table
    while len(_TABLES) > TABLE_CACHE:
        _TABLES.pop(next(iter(_TABLES)))
    return table


def column_radiance(geometry, pp: PatchyPhysics) -> np.ndarray:
    """``column``'s image S + (3,) (module docstring)."""
    mean = pp.mean_physics
    q = pixel_inputs(geometry, mean)
    d, dt = q["d"], q["d"].dtype
    ts = TS.coefficients(mean)
    v = TS.view_terms(q, mean, ts)
    mu, L = v["mu"], v["length"]
    T = mean.tau_total(dt)
    unit = pp.physics
    z0, s0, seg = medium_segment(q, mean)
    eye = np.array([0.0, 0.0, float(q["eye_z"])], dt)
    if pp.field is None:
        density = lambda x, y, z: np.full(x.shape, dt.type(pp.mean_density))  # noqa: E731
        ratio = density
        voxel = math.inf
    else:
        density = lambda x, y, z: pp.field.lookup(np, x, y, z).astype(dt)  # noqa: E731
        table = column_table(pp)
        ratio = lambda x, y, z: table.lookup(np, x, y, z).astype(dt)  # noqa: E731
        nx, ny, nz = pp.field.shape_xyz
        voxel = min(pp.field.size[0] / nx, pp.field.size[1] / ny, pp.field.size[2] / nz)

    def column_depth(s):
        """(n, 3) vertical optical depth of the column above the point at distance ``s`` from the eye."""
        p = eye + s[:, None] * d
        z = np.clip(p[:, 2], 0, dt.type(unit.box_top))
        tau1 = np.stack([unit.tau_of_z(z, c) for c in range(3)], -1)
        return np.minimum(ratio(p[:, 0], p[:, 1], z)[:, None] * tau1, T)

    reach = dt.type(COLUMN_TAU_MAX * float(np.min(unit.mfp)) / pp.mean_density)
    marched = np.minimum(seg, reach)
    n_steps = np.clip(np.ceil(marched / dt.type(voxel / COLUMN_STEPS_PER_VOXEL)), 1, COLUMN_MAX_STEPS)
    h = (marched / n_steps).astype(dt)
    path = np.zeros(L.shape, dt)
    depth = np.zeros(L.shape, dt)  # the realisation's optical depth marched so far
    done = np.zeros(L.shape, dt)  # the mean field's optical depth of the same part
    for i in range(int(n_steps.max())):
        on = i < n_steps
        s_a = s0 + dt.type(i) * h
        z_a = np.clip(eye[2] + s_a * mu, 0, dt.type(unit.box_top))
        p_m = eye + (s_a + dt.type(0.5) * h)[:, None] * d
        dens = density(p_m[:, 0], p_m[:, 1], np.clip(p_m[:, 2], 0, dt.type(unit.box_top)))
        dt1 = slant_depth(unit, z_a, mu, np.where(on, h, 0).astype(dt))
        step_tau = dens[:, None] * dt1
        piece = TS.path_radiance(mean, ts, column_depth(s_a), mu, v["cos_sun"], step_tau)
        path = path + np.where(on[:, None], np.exp(-depth) * piece, 0)
        depth = depth + np.where(on[:, None], step_tau, 0)
        done = done + np.where(on[:, None], dt.type(pp.mean_density) * dt1, 0)
    rest = np.maximum(L - done, 0)  # the segment beyond the march, in the mean field
    rest = np.where(np.isinf(L), L, rest)
    s_end = s0 + marched
    path = path + np.exp(-depth) * TS.path_radiance(mean, ts, column_depth(s_end), mu, v["cos_sun"], rest)
    bg = v["bg"].copy()
    surf = ~q["sky"]
    ground = q["sky"] & (mu < 0)
    lit = (surf | ground) & np.isfinite(seg)
    if np.any(lit):  # the background's light from the column above its point
        end = column_depth(np.where(lit, s0 + seg, 0).astype(dt))[lit]
        n = np.where(ground[:, None], np.array([0, 0, 1], dt), q["n"])[lit]
        n = np.where((np.sum(n * d[lit], axis=-1) > 0)[:, None], -n, n)
        alb = np.where(ground[:, None], mean.ground_albedo.astype(dt), q["albedo"])[lit]
        bg[lit] = alb * dt.type(1 / math.pi) * TS.surface_irradiance(mean, ts, end, n, q["sun"])
    with np.errstate(invalid="ignore"):
        out = np.where(np.isinf(rest), 0, np.exp(-depth - rest) * bg) + path
    return out.reshape(q["shape"] + (3,))


class ColumnMethod:
    """``column``: the realisation's view-ray transmittance, the light of the column above each point."""

    name = "column"
    params_type = PatchyPhysics

    def radiance(self, geometry, pp: PatchyPhysics) -> np.ndarray:
        return column_radiance(geometry, pp)


#: Patchy-haze method name -> implementation (``analysis.model.radiance`` takes them with a
#: :class:`PatchyPhysics`; not in ``model.ALL_METHODS``, which the study iterates).
PATCHY_METHODS = {m.name: m for m in (EffectiveMethod(), ColumnMethod())}
