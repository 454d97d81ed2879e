"""Per-pixel inputs and ray segments of the corrected methods (:mod:`analysis.corrected.methods`,
:mod:`analysis.corrected.twostream`): flattened geometry, and the in-medium part of each ray from
the eye to its surface in relative depth and optical depth, written without
differences of large heights (float32-stable; the shaders compute the same)."""

from __future__ import annotations

import math

import numpy as np

from analysis.corrected.physics import ScenePhysics

#: A ray closer to horizontal than this (|w_z|) takes its segment's optical depth from the
#: local extinction times length, as the discrete-ordinates engine does [1].
FLAT_MU = 1e-9
#: Largest mismatch between the geometry's and the physics' sun elevation [rad].
SUN_TOL = 1e-5


def pixel_inputs(geometry, physics: ScenePhysics) -> dict:
    """The per-pixel inputs the corrected methods (and their shaders) need, flattened to
    (n,) / (n, 3) in the floating type of ``view_dir``: ``d`` unit view direction,
    ``n`` unit normal (zeros for sky), ``dist`` [m] (inf for sky), ``albedo``,
    ``sky``, ``eye_z`` [m], ``sun`` (3,) toward the sun. ``ValueError`` names a missing field."""
    g = geometry
    for name in ("view_dir", "normal"):
        if getattr(g, name, None) is None:
            raise ValueError(f"Geometry.{name} is required by the corrected methods (hazestudy.engines.geometry fills it)")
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
    (:meth:`~analysis.corrected.physics.ScenePhysics.antiderivative_step`) rather than from two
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
