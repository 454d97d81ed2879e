"""The perturbation estimator's plane-parallel half: ``L = L0 + dL`` (docs/PHYSICS.md,
section 15). :mod:`.field` tabulates ``L0`` (the discrete-ordinates field of the scene's
plane-parallel slab) and its in-scattered source ``j0`` on a grid a Dr.Jit integrator can
fetch, with the sharp single-scattered sun and the direct beam in closed form."""

from .field import FieldResolution, PlaneParallelField, build_field, field_error

__all__ = ["FieldResolution", "PlaneParallelField", "build_field", "field_error"]
