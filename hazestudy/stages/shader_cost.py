"""What each method costs a shader: every exported GLSL shader executed on the headless
OpenGL at hand (Mesa's llvmpipe on a CPU) over a traced scene, its pixels per second
beside numpy's, the cost per pixel relative to the paper's method, and its largest
difference from the numpy model (:func:`analysis.glsl.timing.measure_methods`)."""

from __future__ import annotations

from analysis.glsl.timing import measure_methods
from hazestudy.engines.geometry import float32_trace
from hazestudy.infra import paths
from hazestudy.scenes.patchy import patchy_physics

from .context import Context


def shader_cost(ctx: Context) -> None:
    """Stage: the shaders' cost, or why it could not be measured here (no OpenGL)."""
    s = ctx.study.shader_cost
    try:
        px = int(s["px"])
        spec, g = float32_trace("inside", px)
        field, pp = _patchy_field(ctx, spec.params)
        ctx.numbers["shader_cost"] = {"px": px, "geometry": "mitsuba trace of inside, centre rays",
                                      "patchy_field": field,
                                      **measure_methods(g, spec.params, int(s["frames"]), int(s["repeats"]),
                                                        ctx.progress.info, patchy=pp)}
    except RuntimeError as exc:  # no EGL/OpenGL: glsl.runner.context() says what to install
        ctx.progress.info(f"shader cost not measured: {exc}")
        ctx.numbers["shader_cost"] = {"skipped": str(exc)}


def _patchy_field(ctx: Context, params: dict) -> tuple:
    """``(description, PatchyPhysics)`` of the patchy-haze atlas's realistic field on the
    ``inside`` view laid on the traced scene (the field the patchy methods' shaders are
    timed on: ``column``'s march depends on its voxels), or ``(None, None)`` where the
    study has no patchy atlas (the patchy methods are then not timed)."""
    rows = (ctx.numbers.get("patchy_atlas") or {}).get("rows") or []
    row = next((r for r in rows if r.get("kind") == "realistic" and r.get("view") == "inside" and r.get("field_file")),
               None) or next((r for r in rows if r.get("kind") == "realistic" and r.get("field_file")), None)
    if row is None:
        return None, None
    period = f"{row['period_m']:g},{row['period_m']:g}"
    pp = patchy_physics({**params, "density_file": str(paths.results_dir(ctx.out) / row["field_file"]),
                         "density_period": period})
    return {"field": row["name"], "view": row["view"], "shape": row["shape"], "period_m": row["period_m"],
            "cv": pp.cv, "correlation_length_m": pp.correlation_length}, pp
