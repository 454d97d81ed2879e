"""What a method costs as a shader: every exported GLSL shader executed on the headless
OpenGL at hand (Mesa's llvmpipe on a CPU here) over a given geometry, beside numpy's
evaluation of the same method on the same pixels.

Each shader draws one full-screen pass per frame; a frame is timed from the draw to the
end of ``glFinish`` (wall clock), after one untimed warm-up frame (compilation, texture
upload); the shaders take turns frame by frame and the median of ``frames`` frames is
reported. numpy evaluates :func:`analysis.model.radiance` in float32 on the same geometry
(median of ``repeats``). The cost ratio is a method's seconds per pixel over ``paper``'s on
the same engine.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from analysis import model as M
from analysis.corrected.physics import ScenePhysics
from analysis.glsl.export import EXPORTERS, export_shader
from analysis.glsl.runner import ShaderRunner, context, run_shader

#: The method the cost ratios are relative to.
BASELINE = "paper"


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


def measure_methods(g, scene_params: dict, frames: int, repeats: int, say=print, patchy=None) -> dict:
    """Every exported shader and its numpy model over the float32 geometry ``g`` of a scene
    with parameters ``scene_params``: seconds per frame and pixels per second of each, cost
    per pixel relative to :data:`BASELINE` on the same engine, and the shader's largest
    relative difference from the float32 numpy image (pixels where numpy exceeds 1e-6 of its
    maximum); with ``patchy`` (:class:`analysis.corrected.patchy.PatchyPhysics` of the same
    scene with a density field) the patchy-haze methods too. ``RuntimeError`` where no
    OpenGL context can be made."""
    h, w = g.sky.shape
    physics = ScenePhysics.from_scene_params(scene_params)
    hp = M.physical_params(scene_params)
    hp32 = M.HazeParams(mfp=hp.mfp.astype(np.float32), delta=np.float32(hp.delta), n0=hp.n0.astype(np.float32),
                        a=np.float32(hp.a))
    ctx = context()
    try:
        renderer = ctx.info.get("GL_RENDERER", "?")
        say(f"shader: {w}x{h} px ({g.sky.mean():.0%} sky), GL renderer {renderer}; median of {frames} frames (glFinish), numpy float32 median of {repeats}")
        exports = {m: export_shader(m, physics, hp) for m in EXPORTERS}
        if patchy is not None:
            exports.update({m: export_shader(m, patchy) for m in M.PATCHY_METHODS})
        gl = time_shaders(ctx, exports, g, physics.sun_dir, frames)
        rows = {}
        for method, gl_s in gl.items():
            params = hp32 if method in M.METHODS else patchy if method in M.PATCHY_METHODS else physics
            np_s = time_numpy(g, params, method, repeats)
            rows[method] = {"shader_s": gl_s, "shader_px_per_s": w * h / gl_s, "numpy_s": np_s,
                            "numpy_px_per_s": w * h / np_s,
                            "max_rel_vs_numpy": shader_vs_numpy(ctx, exports[method], g, params, method,
                                                                 physics.sun_dir)}
    finally:
        ctx.release()
    base = rows[BASELINE]
    for r in rows.values():
        r["shader_cost_vs_paper"] = r["shader_s"] / base["shader_s"]
        r["numpy_cost_vs_paper"] = r["numpy_s"] / base["numpy_s"]
    return {"frames": frames, "repeats": repeats, "gl_renderer": renderer, "methods": rows}


def shader_vs_numpy(ctx, export, g, params, method: str, sun_dir) -> float:
    """Largest relative difference of the shader's image from the float32 numpy image."""
    shader = run_shader(export, g.view_dir, np.where(g.sky, np.inf, g.distance), g.albedo, g.eye_z, g.normal,
                        sun_dir, ctx)  # rows as given (the inputs' and the framebuffer's row 0 alike)
    ref = np.asarray(M.radiance(g, params, method), np.float32)
    ok = ref > 1e-6 * float(np.max(ref))
    return float(np.max(np.abs(shader[ok] - ref[ok]) / ref[ok])) if ok.any() else 0.0
