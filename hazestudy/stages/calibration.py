"""Stage 4: the emcee calibration of the paper's model, on the converged references and
beside it on the path-traced ones; each reused while its inputs are unchanged."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from analysis import calibration as cal, model, perception
from analysis.jsonio import write_json

from .. import paths
from .cache import code_digest, digest, reusable
from .context import Context


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps) twice: on the converged references
    (discrete ordinates where plane-parallel: the parameters the study ships) and, beside
    it, on the path-traced renders of the same scenes; each reuses its file for the same
    inputs. The report compares the two."""
    ctx.numbers["calibration"] = calibrate_jobs(ctx, ctx.study.scene_jobs(), paths.calibration_file(ctx.out), "")
    traced = ctx.study.pathtraced_scene_jobs()
    if traced and any(j.engine == "disort" for j in ctx.study.scene_jobs()):
        ctx.numbers["calibration_pathtraced"] = calibrate_jobs(
            ctx, traced, paths.calibration_file(ctx.out, "pathtraced"), "pathtraced")


def calibrate_jobs(ctx: Context, jobs: list, target: Path, tag: str) -> dict:
    jobs = [j for j in jobs if j.id in ctx.renders]
    inputs = {j.label: str(ctx.renders[j.id]) for j in jobs}
    # the pixels left out (geometry's mixed, finite box) are inputs too
    masks = {j.label: hashlib.sha256(np.packbits(np.asarray(ctx.geometry[j.id].mixed, bool)).tobytes()).hexdigest()
             for j in jobs if j.id in ctx.geometry and ctx.geometry[j.id].mixed is not None}
    key = digest({"inputs": {k: Path(v).name for k, v in inputs.items()}, "masks": masks,
                   "config": ctx.study.calibration,
                   "seed": ctx.study.seed, "code": code_digest(cal.__file__, model.__file__, perception.__file__)})
    old = reusable(target, "inputs_digest", key, ctx.progress, f"the {tag or 'main'} calibration")
    if old is not None:
        return old
    datasets = [cal.dataset_from_render(ctx.renders[j.id], key=j.label,
                                        geometry=ctx.geometry.get(j.id)) for j in jobs]
    opts = {k: v for k, v in ctx.study.calibration.items() if k != "method"}
    figdir = paths.results_dir(ctx.out) / "calibration"
    figdir = figdir / tag if tag else figdir
    result = cal.calibrate(datasets, method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                           figures_dir=figdir, progress=ctx.progress.info, **opts)
    result["inputs_digest"] = key
    result["references"] = {j.label: j.engine for j in jobs}
    write_json(target, result)
    return result
