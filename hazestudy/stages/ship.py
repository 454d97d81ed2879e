"""What shipping each method takes when the sun moves, and what it holds in memory: the
``table`` method blended between tables solved at a grid of sun elevations against the
table solved at the frame's sun (:mod:`analysis.corrected.sun_grid`), the wall time of one
table rebuilt, the host's per-frame update of the closed-form methods, and the uniform
and texture bytes of every exported shader (:func:`analysis.glsl.export.export_shader`).
The report's recommendation (:mod:`hazestudy.stages.report_ship`) reads these."""

from __future__ import annotations

import math
import re
import statistics
import time

import numpy as np

from analysis import metrics, model
from analysis.corrected import sun_grid, twostream
from analysis.corrected.physics import ScenePhysics
from analysis.corrected.table import TableResolution, build_table
from analysis.glsl.export import export_shader

from .context import Context

#: Bytes of a uniform of each GLSL type as float32 values (no layout padding) [bytes].
UNIFORM_BYTES = {"float": 4, "vec3": 12}
_UNIFORM = re.compile(r"^uniform\s+(\w+)\s+(\w+)", re.MULTILINE)
#: Range of sun elevations a grid of tables must cover for a sun that moves from the
#: horizon to the zenith [deg].
SUN_RANGE_DEG = (0.0, 90.0)


def ship(ctx: Context) -> None:
    """Stage: ``numbers["ship"]`` = the sun grid's error and cost, the per-frame updates and
    the exported shaders' memory."""
    s = ctx.study.ship
    resolution = TableResolution(**s["resolution"]) if s["resolution"] else TableResolution()
    scenes = []
    for job in ctx.study.scene_jobs():
        if job.label in s["scenes"] and job.id in ctx.geometry:
            try:
                scenes.append((job, ScenePhysics.from_scene_params(ctx.specs[job.id].params)))
            except ValueError as exc:
                ctx.progress.info(f"ship: {job.label} left out ({exc})")
    out = {"scenes": [j.label for j, _ in scenes], "settings": {**s, "resolution": vars(resolution)}}
    if scenes:
        out["sun_grid"] = sun_grid_error(ctx, scenes, s["centres_deg"], s["spacings_deg"], resolution)
        out["per_frame"] = per_frame_updates(ctx.specs[scenes[0][0].id].params, scenes[0][1], s["repeats"])
        out["per_frame"]["table"]["host_s"] = out["sun_grid"]["rebuild_s"]["median"]  # one table solved afresh
        out["memory"] = shader_memory(ctx.specs[scenes[0][0].id].params, scenes[0][1])
        out["memory_scene"] = scenes[0][0].label
    ctx.numbers["ship"] = out


def sun_grid_error(ctx: Context, scenes: list, centres: list, spacings: list, resolution: TableResolution) -> dict:
    """For each spacing ``s`` and interpolation variable: the CIEDE2000 of the table blended
    from the nodes ``c -/+ s/2`` to the sun ``c`` against the table solved at ``c``, pooled
    over the centres and scenes (haze pixels, edges left out); and the wall seconds of
    every table solved (each solved afresh, none from a cache)."""
    tables, build_s = {}, []
    n_needed = len({round(e, 9) for c in centres for e in [c] + [c + k * sp / 2 for sp in spacings for k in (-1, 1)]})

    def table(physics):
        key = physics.key()
        if key not in tables:
            ctx.progress.step(len(tables) + 1, n_needed * len({p.key() for _, p in scenes}),
                              f"table at sun elevation {physics.sun_elevation_deg:g} deg")
            t0 = time.perf_counter()
            tables[key] = build_table(physics, resolution, cache=False)
            build_s.append(time.perf_counter() - t0)
        return tables[key]

    errors = {v: {sp: [] for sp in spacings} for v in sun_grid.VARIABLES}
    rows = []
    for job, base in scenes:
        geom = ctx.geometry[job.id]
        params = ctx.specs[job.id].params
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        mask = seg.entered & ~(np.asarray(geom.mixed, bool) if geom.mixed is not None else False)
        for c in centres:
            at_c = sun_grid.at_sun(base, c)
            white = model.physical_params({**params, "sun_elevation": c}).n0
            exact = table(at_c)
            for sp in spacings:
                lo, hi = c - sp / 2, c + sp / 2
                t_lo, t_hi = table(sun_grid.at_sun(base, lo)), table(sun_grid.at_sun(base, hi))
                for v in sun_grid.VARIABLES:
                    de = sun_grid.interpolation_error(geom, at_c, white, exact, t_lo, t_hi,
                                                      sun_grid.weight(c, lo, hi, v), mask)
                    errors[v][sp].append(de)
                    rows.append({"scene": job.label, "centre_deg": c, "spacing_deg": sp, "variable": v,
                                 **metrics.robust_summary(de)})
    pooled = {v: [{"spacing_deg": sp, **_pooled(np.concatenate(errors[v][sp])), "images": len(errors[v][sp]),
                   "tables_for_sun_range": tables_for_range(sp)} for sp in spacings] for v in sun_grid.VARIABLES}
    return {"pooled": pooled, "cases": rows, "centres_deg": list(centres), "range_deg": list(SUN_RANGE_DEG),
            "table_bytes": resolution.bytes, "resolution": vars(resolution),
            "rebuild_s": {"median": statistics.median(build_s), "min": min(build_s), "max": max(build_s),
                          "n": len(build_s)},
            "note": "CIEDE2000 of the table blended linearly between the tables solved at centre -/+ spacing/2 "
                    "against the table solved at the centre's sun, both imaged by the table method on the scene's "
                    "geometry, CIELAB relative to the scene white under that sun; haze pixels, edge pixels left "
                    "out; every image's pixels pooled (images of one size)"}


def _pooled(de: np.ndarray) -> dict:
    de = de[np.isfinite(de)]
    if not de.size:
        return {"median": None, "p90": None, "max": None, "pixels": 0}
    return {"median": float(np.median(de)), "p90": float(np.percentile(de, 90)), "max": float(np.max(de)),
            "pixels": int(de.size)}


def tables_for_range(spacing_deg: float, sun_range=SUN_RANGE_DEG) -> int:
    """Tables a grid of ``spacing_deg`` needs to cover ``sun_range`` [deg] (both ends)."""
    return int(math.ceil((sun_range[1] - sun_range[0]) / spacing_deg - 1e-9)) + 1


def _median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def per_frame_updates(params: dict, physics: ScenePhysics, repeats: int) -> dict:
    """What each method recomputes on the host when the sun moves, with its median wall time:
    the paper's family the scene white (its N0 is the fit's N0 / W times the white under the
    new sun: :data:`hazestudy.stages.parameters.SET_RULES`), ``twostream`` its closed-form
    coefficients, ``table`` a whole table (timed in :func:`sun_grid_error`; None here)."""
    moved = {**params, "sun_elevation": float(params["sun_elevation"]) / 2}
    white_s = _median_time(lambda: model.physical_params(moved), repeats)
    ts_s = _median_time(lambda: twostream.coefficients(sun_grid.at_sun(physics, moved["sun_elevation"])), repeats)
    paper = {"what": "uniforms only: N0 = (the fit's N0 / W) x W, the scene white under the new sun", "host_s": white_s}
    return {**{m: paper for m in model.METHODS},
            "twostream": {"what": "uniforms only: the two-stream coefficients for the new sun (closed form)",
                          "host_s": ts_s},
            "table": {"what": "the tables: solve them for the new sun, or blend two tables of a sun grid",
                      "host_s": None},
            "repeats": repeats}


def shader_memory(params: dict, physics: ScenePhysics) -> dict:
    """Per method, the uniform bytes (float32 values of the exported uniforms) and texture
    bytes (the float32 RGBA tables) of its shader exported for the scene."""
    out = {}
    hp = model.physical_params(params)
    for method in model.ALL_METHODS:
        export = export_shader(method, physics, hp)
        uniforms = _UNIFORM.findall(export.library)
        out[method] = {"uniform_bytes": sum(UNIFORM_BYTES.get(kind, 0) for kind, _ in uniforms),
                       "uniforms": sum(kind in UNIFORM_BYTES for kind, _ in uniforms),
                       "samplers": sum(kind.startswith("sampler") for kind, _ in uniforms),
                       "texture_bytes": int(sum(np.asarray(a).nbytes for a in export.textures.values()))}
    return out
