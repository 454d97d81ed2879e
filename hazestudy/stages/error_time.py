"""The cheap model's error against run time: the path tracer's passes against the
noise-free twin, and the crossover where the model stops being worth it."""

from __future__ import annotations

import time

import numpy as np

from analysis import figures, metrics, model

from hazestudy.infra import paths
from hazestudy.engines.renderfile import load_passes
from .context import Context
from .parameters import method_sets, parameter_sets, shown_for, shown_set
from .pixels import exact_pixels, valid_pixels


def error_vs_time(ctx: Context) -> None:
    """Like with like: the RMS relative error, against the converged (discrete-ordinates)
    reference, of the path tracer after k passes (bias^2 + variance, measured) and of each
    model, over the same pixels (valid, in the haze, ray ending on sky or ground). The
    crossover render time is stated only inside the measured range."""
    out_fig = paths.report_dir(ctx.out)
    result = {}
    for job in ctx.study.pathtraced_scene_jobs():
        twin = f"disort:{job.id}"
        if job.id not in ctx.geometry or twin not in ctx.renders:
            continue
        layers, meta = ctx.read(job.id)
        truth = np.nanmean(ctx.read(twin)[0][""], -1)
        passes = progressive_passes(ctx, job.id)
        geom = ctx.geometry[job.id]
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        mask = valid_pixels(layers[""], geom) & exact_pixels(geom) & seg.entered & (truth > 0)
        if passes is None or not mask.any():
            continue
        times = np.cumsum(np.asarray(meta.get("pass_times_s") or [], float))
        csum = np.cumsum(passes.mean(-1), axis=0)
        errs = [float(np.sqrt(np.mean(((csum[k] / (k + 1) - truth) / truth)[mask] ** 2))) for k in range(len(passes))]
        ts = [float(t) for t in times[:len(errs)]]
        sets = parameter_sets(ctx, job.label, model.physical_params(meta["params"]))
        shown = shown_set(sets)
        models, rows = {}, {}
        for method in model.ALL_METHODS:
            p = method_sets(method, sets, meta["params"])[shown_for(method, shown)]
            t0 = time.perf_counter()
            img = model.radiance(geom, p, method)
            t_eval = time.perf_counter() - t0
            err = float(np.sqrt(np.mean(((img.mean(-1) - truth) / truth)[mask] ** 2)))
            cross = metrics.crossover_measured(np.asarray(ts), np.asarray(errs), err)
            models[method] = (max(t_eval, 1e-6), err, cross)
            rows[method] = {"eval_time_s": t_eval, "rms_rel_error": err, "crossover": cross}
        result[job.label] = {"time_s": ts, "ref_rms_rel_error": errs, "pixels": int(mask.sum()), "params": shown,
                             "models": rows, "truth": "discrete ordinates (pixel-aligned twin)",
                             "slope": metrics.power_law_exponent(np.asarray(ts), np.asarray(errs)) if len(ts) > 1 else None}
        path = figures.error_vs_time(out_fig / f"time_{job.label}.png", f"{job.label}: error against time",
                                     np.asarray(ts), np.asarray(errs), models)
        ctx.figures[f"time_{job.label}"] = (
            path, f"Error against run time, scene {job.label}: RMS relative error against the discrete-ordinates "
                  f"reference over {int(mask.sum())} pixels (in the haze, ray ending on sky or ground) of the path "
                  f"tracer after 1..{len(ts)} passes (bias and noise together) and of each model ({shown} "
                  f"parameters; the corrected method its scene's physics; squares at their evaluation time); diamonds: crossovers inside the measured range.",
            "analysis.figures.error_vs_time")
    ctx.numbers["error_vs_time"] = result


def progressive_passes(ctx: Context, job_id: str):
    """The per-pass images (K, H, W, 3) of a render, or None if the file has none."""
    return load_passes(ctx.read(job_id)[0])
