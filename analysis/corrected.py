"""Corrected cheap methods: the scene's own radiance field instead of the paper's guess.

The paper's model (:mod:`analysis.model`) assumes an isotropic light field that decays as
one exponential. Its measured failures (view-direction dependence inside the haze, the
aureole toward the sun, back-lit panels, the profile's shape near the top and at albedo
near 1, the eye above the layer) all come from that field. ``table`` replaces it by a
small precomputed table of the discrete-ordinates solution of the scene's slab
(:mod:`analysis.disort_table`), and a pixel becomes (STUDY.md, "a plane-parallel slab is
one-dimensional in optical depth")::

    sky or no surface:  L = I(tau_eye, w)
    surface at tau_end: L = T L_surf + I(tau_eye, w) - T I(tau_end, w),
                        T = exp(-tau_segment),  L_surf = albedo / pi * E(tau_end, n)

with ``w`` the view direction, ``n`` the surface normal turned toward the eye, ``E`` the
irradiance on its plane (sun + diffuse), ``tau`` from the profile in closed form
(:class:`analysis.physics.ScenePhysics`). The ground is a surface like any other; with
the slab's ground albedo its term ``T (L_surf - I(tau_ground, w))`` vanishes, as it
should. Exact in the plane-parallel limit up to the table's interpolation (and the
panel's own disturbance of the light, which neither this nor the discrete-ordinates
engine models). Per pixel: three trilinear fetches and one exponential per channel.

These methods take a :class:`~analysis.physics.ScenePhysics` where the paper's take
:class:`~analysis.model.HazeParams`; they have no free parameters (the table is the
physics), and need the optional ``Geometry`` fields ``view_dir`` and ``normal``
(``sun_dir`` defaults to the physics' sun).
"""

from __future__ import annotations

import math

import numpy as np

from analysis import disort_table as DT
from analysis.physics import ScenePhysics

#: A ray closer to horizontal than this (|w_z|) takes its segment's optical depth from the
#: local extinction times length, as the discrete-ordinates engine does [1].
FLAT_MU = 1e-9
#: Largest mismatch between the geometry's and the physics' sun elevation [rad].
SUN_TOL = 1e-5


class TableMethod:
    """``table``: the scene slab's discrete-ordinates field from a precomputed table."""

    name = "table"
    params_type = ScenePhysics

    def __init__(self, resolution: DT.TableResolution = DT.TableResolution()):
        self.resolution = resolution

    def table(self, physics: ScenePhysics) -> DT.DisortTable:
        """The scene's tables (built once per scene and cached)."""
        return DT.build_table(physics, self.resolution)

    def radiance(self, geometry, physics: ScenePhysics) -> np.ndarray:
        """Linear radiance image S + (3,) of ``geometry`` (needs ``view_dir``, ``normal``)."""
        return table_radiance(geometry, physics, self.table(physics))


def pixel_inputs(geometry, physics: ScenePhysics) -> dict:
    """The per-pixel inputs the corrected methods (and their shaders) need, flattened to
    (n,) / (n, 3) in the floating type of ``view_dir``: ``d`` unit view direction,
    ``n`` unit normal (zeros for sky), ``dist`` [m] (inf for sky), ``albedo``,
    ``sky``, ``eye_z`` [m], ``sun`` (3,) toward the sun. ``ValueError`` names a missing field."""
    g = geometry
    for name in ("view_dir", "normal"):
        if getattr(g, name, None) is None:
            raise ValueError(f"Geometry.{name} is required by the corrected methods (analysis.geometry fills it)")
    d = np.asarray(g.view_dir)
    dt = d.dtype if np.issubdtype(d.dtype, np.floating) else np.float64
    shape = np.shape(g.sky)
    if d.shape != shape + (3,):
        raise ValueError(f"Geometry.view_dir must have shape {shape + (3,)}, not {d.shape}")
    sun = physics.sun_dir if getattr(g, "sun_dir", None) is None else np.asarray(g.sun_dir, np.float64)
    if abs(math.asin(max(-1.0, min(1.0, sun[2] / np.linalg.norm(sun)))) - math.radians(physics.sun_elevation_deg)) > SUN_TOL:
        raise ValueError(f"Geometry.sun_dir {sun.tolist()} does not have the physics' sun elevation "
                         f"{physics.sun_elevation_deg} deg (the table is solved for that sun)")
    sky = np.asarray(g.sky, bool).ravel()
    return {"d": d.reshape(-1, 3).astype(dt), "n": np.asarray(g.normal).reshape(-1, 3).astype(dt),
            "dist": np.where(sky, np.inf, np.asarray(g.distance).ravel()).astype(dt),
            "albedo": np.asarray(g.albedo).reshape(-1, 3).astype(dt), "sky": sky,
            "eye_z": dt.type(g.eye_z), "sun": sun / np.linalg.norm(sun), "shape": shape}


def segment_depths(physics: ScenePhysics, eye_z, x_eye, dist, mu):
    """Relative depth ``x_end`` (n,) at the end of the in-medium part of each segment from
    the eye (length ``dist`` [m], view cosine ``mu``), and its vertical optical depth
    ``tau_v`` (n, 3) [1], both from the cancellation-free ``F(z_eye + dz) - F(z_eye)``
    (:meth:`~analysis.physics.ScenePhysics.antiderivative_step`) rather than from two
    heights: an eye inside the medium takes ``dz = dist mu`` clamped to it."""
    dt = np.asarray(mu).dtype
    zt = dt.type(physics.box_top)
    z_a = np.clip(eye_z, 0, zt).astype(dt)
    if 0 <= eye_z <= zt:
        dz = np.clip(dist * mu, -z_a, zt - z_a)
    else:
        dz = np.clip(eye_z + dist * mu, 0, zt) - z_a
    total = physics.antiderivative_step(dt.type(0), zt)
    step = physics.antiderivative_step(np.full(np.shape(mu), z_a, dt), dz.astype(dt)) / total
    x_end = np.clip(x_eye - step, 0, 1)
    return x_end, np.abs(step)[:, None] * physics.tau_total(dt)


def segment_transmission(physics: ScenePhysics, eye_z, tau_v, dist, mu):
    """(n, 3) ``T = exp(-tau_segment)`` of the straight segments from the eye (vertical
    optical depth ``tau_v`` (n, 3), length ``dist`` [m], view cosine ``mu``): ``tau_v /
    |mu|``, or local extinction times length below :data:`FLAT_MU`."""
    dt = np.asarray(mu).dtype
    flat = (np.abs(mu) < FLAT_MU)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        vertical = tau_v / np.where(flat, 1, np.abs(mu)[:, None])
    local = np.stack([physics.extinction(np.full(np.shape(mu), eye_z, dt), c) for c in range(3)], -1)
    return np.exp(-np.where(flat, local * dist[:, None], vertical))


def table_radiance(geometry, physics: ScenePhysics, table: DT.DisortTable) -> np.ndarray:
    """``table`` method's image S + (3,) (see the module docstring)."""
    q = pixel_inputs(geometry, physics)
    d, dt = q["d"], q["d"].dtype
    mu = np.clip(d[:, 2], -1, 1)
    phi = DT.folded_azimuth(d[:, 0], d[:, 1], q["sun"])
    x_eye = np.full(mu.shape, physics.relative_depth(q["eye_z"]), dt)
    out = DT.radiance_at(table, x_eye, mu, phi)
    s = ~q["sky"]
    if np.any(s):
        n = q["n"][s]
        n = np.where((np.sum(n * d[s], axis=-1) > 0)[:, None], -n, n)  # the side facing the eye
        x_end, tau_v = segment_depths(physics, q["eye_z"], x_eye[s], q["dist"][s], mu[s])
        t = segment_transmission(physics, q["eye_z"], tau_v, q["dist"][s], mu[s])
        e = DT.irradiance_at(table, x_end, n[:, 2], DT.folded_azimuth(n[:, 0], n[:, 1], q["sun"]))
        l_surf = q["albedo"][s] * dt.type(1 / math.pi) * e
        out[s] = out[s] + t * (l_surf - DT.radiance_at(table, x_end, mu[s], phi[s]))
    return out.reshape(q["shape"] + (3,))


#: Corrected method name -> implementation (joined with the paper's in ``model.ALL_METHODS``).
CORRECTED_METHODS = {m.name: m for m in (TableMethod(),)}
