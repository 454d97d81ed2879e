"""The study's stages, in the order :func:`hazestudy.stages.pipeline.run_study` runs them.

Each stage is a function of the run's :class:`~hazestudy.stages.context.Context`: it reads
what earlier stages put there (renders, geometry, numbers) and adds its own. Each module
holds one step of the study's flow; :data:`STAGES` is the only place that orders them.
"""

from __future__ import annotations

from . import (
    agreement,
    calibration,
    colour,
    corrected,
    coverage,
    error_maps,
    error_time,
    evaluation,
    laws,
    panel_reference,
    patchy_atlas,
    profiles,
    recommended,
    references,
    shader_cost,
    ship,
    report,
    slips,
    stability,
)
from .context import Context

#: (name, progress title, steps). A step is a stage function, or ``(info line, function)``
#: to announce it first. The pipeline may skip a stage by name (``--skip-validation``).
STAGES = (
    ("references", "references", (references.references,)),
    ("validation", "validation against adding-doubling and the C++ grid medium",
     (references.validation, ("3-D haze against the C++ grid medium; flux balance", references.grid3d_validation))),
    ("geometry", "geometry", (references.geometry,)),
    ("calibration", "calibration", (calibration.calibration,
                                    ("coverage under exponential-kernel misfits", coverage.coverage_kernels),
                                    coverage.recalibration_scope)),
    ("evaluation", "evaluation", (("path tracer against discrete ordinates", agreement.agreement),
                                  ("converged references near the panels (perturbation estimator)",
                                   panel_reference.panel_reference),
                                  evaluation.evaluation, ("laws across haze states", laws.laws),
                                  corrected.corrected_against_pathtraced,
                                  ("patchy haze: the mean-fed and patchy methods on rendered fields",
                                   patchy_atlas.patchy_atlas),
                                  error_maps.error_maps, error_time.error_vs_time,
                                  profiles.light_profiles, recommended.recommended, slips.slips,
                                  ("chromatic haze: lambda per channel", colour.colour),
                                  ("stability audit", stability.stability),
                                  ("shader cost (GLSL on the headless OpenGL here)", shader_cost.shader_cost),
                                  ("what shipping takes: tables under a moving sun, memory", ship.ship))),
    ("report", "report", (report.report,)),
)

__all__ = ["STAGES", "Context"]
