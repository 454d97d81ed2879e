"""Stage 4: the emcee calibration of the paper's model, on the converged references and
beside it on the path-traced ones; each reused while its inputs are unchanged."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from analysis.jsonio import write_json

from hazestudy.infra import paths
from hazestudy.study.cluster import Task
from hazestudy.study.tasks import calibration_task
from .cache import digest, product_code, reusable
from .context import Context


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps) twice: on the converged references
    (discrete ordinates where plane-parallel: the parameters the study ships) and, beside
    it, on the path-traced renders of the same scenes; each reuses its file for the same
    inputs, and those to do run as tasks (side by side on a cluster). The report
    compares the two."""
    fits = [("calibration", ctx.study.scene_jobs(), paths.calibration_file(ctx.out), "")]
    traced = ctx.study.pathtraced_scene_jobs()
    if traced and any(j.engine == "disort" for j in ctx.study.scene_jobs()):
        fits.append(("calibration_pathtraced", traced, paths.calibration_file(ctx.out, "pathtraced"), "pathtraced"))
    todo = []
    for name, jobs, target, tag in fits:
        jobs = [j for j in jobs if j.id in ctx.renders]
        key = _inputs_digest(ctx, jobs)
        old = reusable(target, "inputs_digest", key, ctx.progress, f"the {tag or 'main'} calibration")
        if old is not None:
            fixed = _relative_inputs(json.loads(json.dumps(old)), ctx.out)
            if fixed != old:  # written by an older version with machine paths
                write_json(target, fixed)
            ctx.numbers[name] = fixed
        else:
            todo.append((name, jobs, target, tag, key))
    # each task writes its file as soon as its fit finishes (a kill later keeps it for the rerun)
    results = ctx.runner.run([_task(ctx, jobs, tag, key, target) for _, jobs, target, tag, key in todo],
                             ctx.progress)
    for name, jobs, target, tag, key in todo:
        ctx.numbers[name] = results[f"calibration-{key}"]


def calibrate_and_write(target: str, out: str, key: str, references: dict, *args) -> dict:
    """:func:`~hazestudy.study.tasks.calibration_task` of ``args``, written to ``target`` the
    moment it is done (with its ``inputs_digest`` ``key``), so a finished fit survives a kill
    of the run before the other one finishes; returns what it wrote."""
    result = _relative_inputs(calibration_task(*args), Path(out))
    result["inputs_digest"] = key
    result["references"] = references
    write_json(target, result)
    return result


def _relative_inputs(result: dict, out: Path) -> dict:
    """The result with its input files and corner plots named relative to the results
    folder (no machine's path in a file that is committed and compared across runs)."""
    def rel(f):
        f = Path(f)
        if not f.is_absolute():
            return str(f)
        return str(f.relative_to(out)) if f.is_relative_to(out) else f.name

    for fit in [*(result.get("scenes") or {}).values(), result.get("joint")]:
        if fit and "inputs" in fit:
            fit["inputs"] = [rel(f) for f in fit["inputs"]]
        if fit and "corner_plot" in fit:
            fit["corner_plot"] = rel(fit["corner_plot"])
    return result


def _inputs_digest(ctx: Context, jobs: list) -> str:
    """Everything a calibration depends on: its renders, the pixels left out (geometry's
    mixed, finite box), its settings and seed, and the code of the fit and the model."""
    masks = {j.label: hashlib.sha256(np.packbits(np.asarray(ctx.geometry[j.id].mixed, bool)).tobytes()).hexdigest()
             for j in jobs if j.id in ctx.geometry and ctx.geometry[j.id].mixed is not None}
    return digest({"inputs": {j.label: Path(ctx.renders[j.id]).name for j in jobs}, "masks": masks,
                   "config": ctx.study.calibration, "seed": ctx.study.seed,
                   "code": product_code("calibration")})


def _task(ctx: Context, jobs: list, tag: str, key: str, target: Path) -> Task:
    opts = {k: v for k, v in ctx.study.calibration.items() if k != "method"}
    if tag:  # the held-out validation and the coverage check run once, on the main references
        opts = {k: v for k, v in opts.items() if not k.startswith(("coverage_", "holdout_"))}
    figdir = paths.results_dir(ctx.out) / "calibration"
    figdir = figdir / tag if tag else figdir
    return Task(f"calibration-{key}", calibrate_and_write,
                (str(target), str(ctx.out), key, {j.label: j.engine for j in jobs},
                 {j.label: str(ctx.renders[j.id]) for j in jobs}, {j.label: ctx.geometry.get(j.id) for j in jobs},
                 ctx.study.calibration.get("method", "paper"), ctx.study.seed, str(figdir), opts),
                f"the {tag or 'main'} calibration ({len(jobs)} scenes)")
