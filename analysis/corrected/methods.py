"""Corrected cheap methods: the scene's own radiance field instead of the paper's guess.

The paper's model (:mod:`analysis.model`) assumes an isotropic light field that decays as
one exponential. Its measured failures (view-direction dependence inside the haze, the
aureole toward the sun, back-lit panels, the profile's shape near the top and at albedo
near 1, the eye above the layer) all come from that field. ``table`` replaces it by a
small precomputed table of the discrete-ordinates solution of the scene's slab
(:mod:`analysis.corrected.table`), and a pixel becomes (STUDY.md, "a plane-parallel slab is
one-dimensional in optical depth")::

    sky or no surface:  L = I(tau_eye, w)
    surface at tau_end: L = T L_surf + I(tau_eye, w) - T I(tau_end, w),
                        T = exp(-tau_segment),  L_surf = albedo / pi * E(tau_end, n)

with ``w`` the view direction, ``n`` the surface normal turned toward the eye, ``E`` the
irradiance on its plane (sun + diffuse), ``tau`` from the profile in closed form
(:class:`analysis.corrected.physics.ScenePhysics`). The ground is a surface like any other; with
the slab's ground albedo its term ``T (L_surf - I(tau_ground, w))`` vanishes, as it
should. Exact in the plane-parallel limit up to the table's interpolation (and the
panel's own disturbance of the light, which neither this nor the discrete-ordinates
engine models). Per pixel: three trilinear fetches and one exponential per channel.

These methods take a :class:`~analysis.corrected.physics.ScenePhysics` where the paper's take
:class:`~analysis.model.HazeParams`; they have no free parameters (the table is the
physics), and need the optional ``Geometry`` fields ``view_dir`` and ``normal``
(``sun_dir`` defaults to the physics' sun).
"""

from __future__ import annotations

import math

import numpy as np

from analysis.corrected import table as DT
from analysis.corrected.physics import ScenePhysics
from analysis.corrected.twostream import TwoStreamMethod
from analysis.corrected.segments import FLAT_MU, SUN_TOL, pixel_inputs, segment_depths, segment_transmission  # noqa: F401 (re-exported)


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
CORRECTED_METHODS = {m.name: m for m in (TableMethod(), TwoStreamMethod())}
