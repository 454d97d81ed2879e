"""What each method costs a shader: every exported GLSL shader executed on the headless
OpenGL at hand (Mesa's llvmpipe on a CPU) over a traced scene, its pixels per second
beside numpy's, the cost per pixel relative to the paper's method, and its largest
difference from the numpy model (:func:`hazestudy.shader_bench.measure`)."""

from __future__ import annotations

from ..shader_bench import measure
from .context import Context

def shader_cost(ctx: Context) -> None:
    """Stage: the shaders' cost, or why it could not be measured here (no OpenGL)."""
    s = ctx.study.shader_cost
    try:
        ctx.numbers["shader_cost"] = measure(int(s["px"]), int(s["frames"]), int(s["repeats"]), ctx.progress.info)
    except RuntimeError as exc:  # no EGL/OpenGL: glsl.runner.context() says what to install
        ctx.progress.info(f"shader cost not measured: {exc}")
        ctx.numbers["shader_cost"] = {"skipped": str(exc)}
