"""The scene layer: scene kinds, parameter specs, validation, derived XML parameters.

:mod:`.params` (the parameters) -> :mod:`.kinds` -> :mod:`.spec` (resolve, the spec)
which places the :mod:`.camera`, the :mod:`.targets` and the :mod:`.probe`.

One Mitsuba XML file per scene *kind* (``scenes/<kind>.xml``) with ``<default>``
parameters; :func:`resolve` turns user-facing parameters (``--set name=value``, all
strings or numbers) into a validated :class:`SceneSpec` whose :meth:`SceneSpec.load`
returns the ``mi.Scene``. Bad input raises :class:`SceneError` naming the parameter and
the value, before anything is rendered.

Geometry (metres, +z up, ground at z = 0, layer top at z = h): the camera sits at
``(0, 0, eye_z)`` and looks along azimuth 0 (+x) at elevation ``view_elevation``
(phi, positive up). The haze is one null-BSDF box, ``|x|, |y| <= extent``, from
``-GROUND_SKIRT_M`` (so the ground lies inside the medium, not on a box face) to the
top of :func:`plugins.haze_medium.slab_box`. Target panels are quads whose corners lie
on the corner rays of whole pixel blocks, so each panel covers exactly its block:
fronto-parallel at a camera-frame depth ``d`` (``inside``, ``above``; pixel rows that
would reach into the ground, or for ``above`` into the layer, are dropped from the
panel, recorded in ``derived["targets_clipped"]``) or lying on the ground (``above_down``). The probe's film is ``len(probe_depths)`` blocks of
``height`` rows by ``width`` columns; block ``i`` measures the mean radiance at
``z_i = h - probe_depths[i]`` (plugins/probe_sensor.py).
"""

from __future__ import annotations

from .camera import Camera, camera_of, sun_vector
from .integrators import DEFAULT_INTEGRATOR, INTEGRATORS, STUDY_INTEGRATOR, check_integrator
from .kinds import KINDS, SceneKind, describe
from .params import PARAMS, ParamSpec, SceneError
from .probe import probe_direct_sun
from .spec import SceneSpec, resolve

__all__ = ["SceneError", "ParamSpec", "PARAMS", "SceneKind", "KINDS", "SceneSpec", "resolve", "Camera",
           "camera_of", "sun_vector", "probe_direct_sun", "describe", "INTEGRATORS", "DEFAULT_INTEGRATOR",
           "STUDY_INTEGRATOR", "check_integrator"]
