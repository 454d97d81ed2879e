"""The stages of :mod:`hazestudy.pipeline`, each reading what earlier ones wrote.

Only the adapter functions at the top touch the scene, render, geometry and
calibration modules; everything below works on arrays and plain dicts.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import paths
from .progress import Progress
from .study import RenderJob, Study

# ------------------------------------------------------------------ adapters


def resolve(job: RenderJob):
    from .scenes import resolve as _resolve

    return _resolve(job.kind, {k: _as_text(v) for k, v in job.overrides.items()})


def _as_text(v) -> str:
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v)
    return str(v)


def render_job(ctx: "Context", job: RenderJob, spec) -> Path:
    from .render import render

    return Path(render(spec, spp=job.settings.spp, passes=job.settings.passes, seed=ctx.study.seed,
                       out=paths.renders_dir(ctx.out)))


def geometry_of(spec, out):
    from analysis.geometry import compute_geometry

    return compute_geometry(spec, cache_dir=paths.cache_dir(out))


# ------------------------------------------------------------------ context


@dataclass
class Context:
    study: Study
    out: Path
    progress: Progress
    numbers: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)  #: job id -> SceneSpec
    renders: dict = field(default_factory=dict)  #: job id -> EXR path
    geometry: dict = field(default_factory=dict)  #: job id -> Geometry
    figures: dict = field(default_factory=dict)  #: name -> (PNG path, caption)
    failures: dict = field(default_factory=dict)  #: job id -> error text

    def read(self, job_id: str):
        from analysis.exr import read_exr

        return read_exr(self.renders[job_id])


# ------------------------------------------------------------------ 1. references


def references(ctx: Context) -> None:
    jobs = ctx.study.jobs
    table = {}
    for i, job in enumerate(jobs, 1):
        t0 = time.perf_counter()
        try:
            spec = resolve(job)
        except ValueError as exc:  # a study entry the scene layer refuses
            ctx.failures[job.id] = f"refused: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: REFUSED ({exc})")
            continue
        ctx.specs[job.id] = spec
        try:
            path = render_job(ctx, job, spec)
        except Exception as exc:  # noqa: BLE001 - a failed render is a result of the audit
            if job.group != "stability":
                raise
            ctx.failures[job.id] = f"{type(exc).__name__}: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: FAILED ({exc})")
            continue
        ctx.renders[job.id] = path
        meta = ctx.read(job.id)[1]
        table[job.id] = {
            "file": str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path),
            "kind": job.kind, "group": job.group, "label": job.label,
            "spp": meta.get("spp"), "passes": meta.get("passes"), "seeds": meta.get("seeds"),
            "wall_time_s": meta.get("wall_time_s"), "params": meta.get("params"),
        }
        ctx.progress.step(i, len(jobs), f"{job.id}: {path.name} ({time.perf_counter() - t0:.1f} s here, "
                                        f"{meta.get('wall_time_s', float('nan')):.1f} s render)")
    ctx.numbers["renders"] = table
    ctx.numbers["render_failures"] = ctx.failures


# ------------------------------------------------------------------ 3. geometry


def geometry(ctx: Context) -> None:
    targets = [j for j in ctx.study.jobs if j.id in ctx.renders and j.kind != "probe"]
    for i, job in enumerate(targets, 1):
        t0 = time.perf_counter()
        ctx.geometry[job.id] = geometry_of(ctx.specs[job.id], ctx.out)
        ctx.progress.step(i, len(targets), f"{job.id} ({time.perf_counter() - t0:.2f} s)")


# ------------------------------------------------------------------ 4. calibration


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps); reuse calibration.json for the same inputs."""
    from analysis import calibrate as cal

    jobs = [j for j in ctx.study.scene_jobs() if j.id in ctx.renders]
    inputs = {j.label: str(ctx.renders[j.id]) for j in jobs}
    key = _digest({"inputs": {k: Path(v).name for k, v in inputs.items()}, "config": ctx.study.calibration,
                   "seed": ctx.study.seed})
    target = paths.calibration_file(ctx.out)
    if target.exists():
        old = json.loads(target.read_text())
        if old.get("inputs_digest") == key:
            ctx.progress.info(f"reusing {target} (same inputs)")
            ctx.numbers["calibration"] = old
            return
    datasets = [cal.dataset_from_render(ctx.renders[j.id], key=j.label,
                                        geometry=ctx.geometry.get(j.id)) for j in jobs]
    result = cal.calibrate(datasets, method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                           max_pixels=ctx.study.calibration.get("max_pixels"),
                           figures_dir=paths.results_dir(ctx.out) / "calibration", progress=ctx.progress.info)
    result["inputs_digest"] = key
    from .pipeline import write_json

    write_json(target, result)
    ctx.numbers["calibration"] = result
