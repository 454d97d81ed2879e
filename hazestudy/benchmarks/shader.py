"""``hazestudy bench shader``: pixels per second of every exported GLSL shader on the
headless OpenGL at hand (Mesa's llvmpipe on a CPU here), beside numpy's evaluation of the
same method on the same pixels (:func:`analysis.glsl.timing.measure_methods`).

Geometry: a Mitsuba trace of the ``inside`` scene (centre ray per pixel, no sub-pixel
offsets) at ``--shader-px`` square (1024 by default; about 1.5 s); the median of
``--frames`` frames (15) is reported.
"""

from __future__ import annotations

import time

from analysis.glsl.timing import measure_methods
from hazestudy.engines.geometry import float32_trace

#: Image side of the benchmark [px].
SHADER_BENCH_PX = 1024
#: Timed frames per shader (the median is reported) [1].
SHADER_BENCH_FRAMES = 15


def measure(px: int, frames: int, repeats: int, say=print) -> dict:
    """:func:`analysis.glsl.timing.measure_methods` on a trace of ``inside`` at ``px`` square."""
    t0 = time.perf_counter()
    spec, g = float32_trace("inside", px)
    trace_s = time.perf_counter() - t0
    say(f"shader: inside scene traced at {px}x{px} ({trace_s:.1f} s)")
    out = measure_methods(g, spec.params, frames, repeats, say)
    return {"px": px, "geometry": "mitsuba trace of inside, centre rays", "trace_s": trace_s, **out}


def bench_shader(args) -> dict:
    """The figures of ``hazestudy bench shader`` (printed)."""
    px = int(getattr(args, "shader_px", None) or SHADER_BENCH_PX)
    frames = max(5, int(getattr(args, "frames", None) or SHADER_BENCH_FRAMES))
    repeats = max(3, int(getattr(args, "repeats", 3)))
    out = measure(px, frames, repeats)
    for method, r in out["methods"].items():
        print(f"  {method:10s} shader {r['shader_px_per_s'] / 1e6:8.2f} Mpx/s  (x{r['shader_cost_vs_paper']:.2f} "
              f"paper's cost/px)   numpy {r['numpy_px_per_s'] / 1e6:7.2f} Mpx/s  (x{r['numpy_cost_vs_paper']:.2f})"
              f"   shader/numpy speed x{r['numpy_s'] / r['shader_s']:.1f}   max rel. diff. from numpy "
              f"{r['max_rel_vs_numpy']:.1e}")
    return out
