"""``hazestudy bench shader``: pixels per second of every exported GLSL shader on the
headless OpenGL at hand (Mesa's llvmpipe on a CPU here), beside numpy's evaluation of the
same method on the same pixels.

Geometry: a Mitsuba trace of the ``inside`` scene (centre ray per pixel, no sub-pixel
offsets) at ``--shader-px`` square (1024 by default; about 1.5 s). Each shader draws one
full-screen pass per frame; a frame is timed from the draw to the end of ``glFinish``
(wall clock), after one untimed warm-up frame (compilation, texture upload); the shaders
take turns frame by frame and the median of ``--frames`` frames (15) is reported. numpy evaluates
:func:`analysis.model.radiance` in float32 on the same geometry (median of
``--repeats``; the ``table`` method's table is built before timing). The cost ratio is a
method's seconds per pixel over ``paper``'s on the same engine.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from analysis import model as M
from analysis.glsl import EXPORTERS, export_shader
from analysis.glsl.runner import ShaderRunner, context, run_shader
from analysis.physics import ScenePhysics

from .scenes import resolve

#: Image side of the benchmark [px].
SHADER_BENCH_PX = 1024
#: Timed frames per shader (the median is reported) [1].
SHADER_BENCH_FRAMES = 15
#: The method the cost ratios are relative to.
BASELINE = "paper"


def bench_geometry(px: int):
    """(spec, float32 Geometry) of a Mitsuba trace of ``inside`` at ``px`` x ``px``."""
    from analysis.geometry import compute_geometry

    spec = resolve("inside", {"width": str(px), "height": str(px)})
    g = compute_geometry(spec, cache_dir=None, offsets=())
    f32 = {k: (np.asarray(v, np.float32) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v)
           for k, v in vars(g).items()}
    f32.update(layer_top=np.float32(g.layer_top), eye_z=np.float32(g.eye_z))
    return spec, type(g)(**f32)


def time_shaders(ctx, exports: dict, g, sun_dir, frames: int) -> dict:
    """Median wall seconds of one frame of each export over geometry ``g`` (synced by
    glFinish). The methods take turns frame by frame, so a change in the load of shared
    cores falls on all of them alike."""
    h, w = g.sky.shape
    dist = np.where(g.sky, np.inf, g.distance)
    runners = {}
    for method, export in exports.items():
        runners[method] = ShaderRunner(ctx, export, w, h)
        runners[method].set_geometry(g.view_dir, dist, g.albedo, g.eye_z, g.normal, sun_dir)
        runners[method].draw()
        runners[method].read()  # warm-up: compilation and uploads
    times = {m: [] for m in exports}
    for _ in range(frames):
        for method, runner in runners.items():
            t0 = time.perf_counter()
            runner.draw()
            ctx.finish()
            times[method].append(time.perf_counter() - t0)
    return {m: statistics.median(t) for m, t in times.items()}


def time_numpy(g, params, method: str, repeats: int) -> float:
    """Median wall seconds of :func:`analysis.model.radiance` (after one untimed call)."""
    M.radiance(g, params, method)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        M.radiance(g, params, method)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(px: int, frames: int, repeats: int, say=print) -> dict:
    """Every exported shader and its numpy model on a trace of ``inside`` at ``px`` square:
    seconds per frame and pixels per second of each, cost per pixel relative to
    :data:`BASELINE` on the same engine, and the shader's largest relative difference from
    the float32 numpy image (pixels where numpy exceeds 1e-6 of its maximum)."""
    t0 = time.perf_counter()
    spec, g = bench_geometry(px)
    trace_s = time.perf_counter() - t0
    physics = ScenePhysics.from_scene_params(spec.params)
    hp = M.physical_params(spec.params)
    hp32 = M.HazeParams(mfp=hp.mfp.astype(np.float32), delta=np.float32(hp.delta), n0=hp.n0.astype(np.float32),
                        a=np.float32(hp.a))
    ctx = context()
    try:
        renderer = ctx.info.get("GL_RENDERER", "?")
        say(f"shader: inside scene traced at {px}x{px} ({trace_s:.1f} s, {g.sky.mean():.0%} sky), "
            f"GL renderer {renderer}; median of {frames} frames (glFinish), numpy float32 median of {repeats}")
        exports = {m: export_shader(m, physics, hp) for m in EXPORTERS}
        gl = time_shaders(ctx, exports, g, physics.sun_dir, frames)
        rows = {}
        for method, gl_s in gl.items():
            params = hp32 if method in M.METHODS else physics
            np_s = time_numpy(g, params, method, repeats)
            rows[method] = {"shader_s": gl_s, "shader_px_per_s": px * px / gl_s, "numpy_s": np_s,
                            "numpy_px_per_s": px * px / np_s,
                            "max_rel_vs_numpy": _shader_vs_numpy(ctx, exports[method], g, params, method,
                                                                 physics.sun_dir)}
    finally:
        ctx.release()
    base = rows[BASELINE]
    for r in rows.values():
        r["shader_cost_vs_paper"] = r["shader_s"] / base["shader_s"]
        r["numpy_cost_vs_paper"] = r["numpy_s"] / base["numpy_s"]
    return {"px": px, "frames": frames, "repeats": repeats, "geometry": "mitsuba trace of inside, centre rays",
            "trace_s": trace_s, "gl_renderer": renderer, "methods": rows}


def _shader_vs_numpy(ctx, export, g, params, method: str, sun_dir) -> float:
    """Largest relative difference of the shader's image from the float32 numpy image."""
    shader = run_shader(export, g.view_dir, np.where(g.sky, np.inf, g.distance), g.albedo, g.eye_z, g.normal,
                        sun_dir, ctx)  # rows as given (the inputs' and the framebuffer's row 0 alike)
    ref = np.asarray(M.radiance(g, params, method), np.float32)
    ok = ref > 1e-6 * float(np.max(ref))
    return float(np.max(np.abs(shader[ok] - ref[ok]) / ref[ok])) if ok.any() else 0.0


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
