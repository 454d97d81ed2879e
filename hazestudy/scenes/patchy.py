"""A scene's density field as the patchy-haze methods take it
(:class:`analysis.corrected.patchy.PatchyPhysics`): the field placed as ``hazeslab`` places it
(:func:`plugins.density_field.field_for_box`, the same lookup) and its statistics measured
on its voxels."""

from __future__ import annotations

from analysis import fields
from analysis.corrected.patchy import PatchyPhysics, measured_length
from analysis.corrected.physics import ScenePhysics
from plugins.density_field import FILTERS, field_for_box, load_density, parse_period


def patchy_physics(p: dict, cv=None, correlation_length=None) -> PatchyPhysics:
    """From a scene's parameters (as :meth:`ScenePhysics.from_scene_params`) with its
    ``density_file``, ``density_period``, ``density_filter`` and ``extent``: the field in
    the medium box ``z`` in ``[0, box_top]``, ``cv`` (:func:`analysis.fields.measured_cv`) and
    ``correlation_length`` [m] (:func:`analysis.corrected.patchy.measured_length`) measured on
    its voxels unless given, ``mean_density`` their mean. Without a field: density 1 and,
    unless given, ``cv`` 0."""
    physics = ScenePhysics.from_scene_params(p)
    path = p.get("density_file")
    if not path:
        return PatchyPhysics(physics, None, cv or 0.0, correlation_length or 0.0, 1.0)
    data = load_density(path)
    field = field_for_box(data, p["extent"], 0.0, physics.box_top, parse_period(p.get("density_period")),
                          p.get("density_filter") or FILTERS[0])
    if cv is None:
        cv = fields.measured_cv(data)
    if correlation_length is None:
        correlation_length = 0.0 if cv == 0 else measured_length(field)
    return PatchyPhysics(physics, field, cv, correlation_length, float(data.mean()))
