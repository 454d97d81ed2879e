"""What each method costs a shader: every exported GLSL shader executed on the headless
OpenGL at hand (Mesa's llvmpipe on a CPU) over a traced scene, its pixels per second
beside numpy's, the cost per pixel relative to the paper's method, and its largest
difference from the numpy model (:func:`analysis.glsl.timing.measure_methods`)."""

from __future__ import annotations

from analysis.glsl.timing import measure_methods
from hazestudy.engines.geometry import float32_trace

from .context import Context


def shader_cost(ctx: Context) -> None:
    """Stage: the shaders' cost, or why it could not be measured here (no OpenGL)."""
    s = ctx.study.shader_cost
    try:
        px = int(s["px"])
        spec, g = float32_trace("inside", px)
        ctx.numbers["shader_cost"] = {"px": px, "geometry": "mitsuba trace of inside, centre rays",
                                      **measure_methods(g, spec.params, int(s["frames"]), int(s["repeats"]),
                                                        ctx.progress.info)}
    except RuntimeError as exc:  # no EGL/OpenGL: glsl.runner.context() says what to install
        ctx.progress.info(f"shader cost not measured: {exc}")
        ctx.numbers["shader_cost"] = {"skipped": str(exc)}
