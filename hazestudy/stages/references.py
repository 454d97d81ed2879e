"""Stages 1-3: the reference renders, the renderer against adding-doubling, and the
per-pixel geometry of every image."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from analysis.jsonio import write_json
from plugins import haze_medium

from .. import paths, slabscenes, validation as V
from ..study import job_spec
from .cache import code_digest, digest, reusable
from .context import Context, geometry_of, render_job
from .pixels import box_clipped

#: The adding-doubling renders' seeds start this far above the study's seed, so they
#: never repeat a reference render's passes (seeds seed, seed + 1, ...) [1].
VALIDATION_SEED_OFFSET = 1000


def references(ctx: Context) -> None:
    jobs = ctx.study.jobs
    table = {}
    for i, job in enumerate(jobs, 1):
        t0 = time.perf_counter()
        spec = job_spec(job)  # the study's refusals were checked before any stage (check_refusals)
        ctx.specs[job.id] = spec
        try:
            path = render_job(ctx, job, spec)
        except Exception as exc:  # noqa: BLE001 - a failed render is a result of the audit
            if job.group != "stability" and not (job.twin_of or "").startswith("stability/"):
                raise
            ctx.failures[job.id] = f"{type(exc).__name__}: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: FAILED ({exc})")
            continue
        ctx.renders[job.id] = path
        meta = ctx.read(job.id)[1]
        table[job.id] = {
            "file": str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path),
            "kind": job.kind, "group": job.group, "label": job.label, "engine": job.engine,
            "spp": meta.get("spp"), "passes": meta.get("passes"), "seeds": meta.get("seeds"),
            "wall_time_s": meta.get("wall_time_s"), "params": meta.get("params"),
        }
        ctx.progress.step(i, len(jobs), f"{job.id}: {path.name} ({time.perf_counter() - t0:.1f} s here, "
                                        f"{meta.get('wall_time_s') or float('nan'):.1f} s {job.engine})")
    ctx.numbers["renders"] = table
    ctx.numbers["render_failures"] = ctx.failures


def validation(ctx: Context) -> None:
    """Slab R and T against adding-doubling; cached by its settings in the results folder."""
    settings = ctx.study.validation
    key = digest({"settings": settings, "cases": [V.ALBEDOS, V.THICKNESSES, V.GS], "seed": ctx.study.seed,
                   "code": code_digest(V.__file__, slabscenes.__file__, haze_medium.__file__)})
    target = paths.cache_dir(ctx.out) / "validation.json"
    old = reusable(target, "digest", key, ctx.progress, "the adding-doubling comparison")
    if old is not None:
        ctx.numbers["validation"] = old
        return
    seeds = [ctx.study.seed + VALIDATION_SEED_OFFSET + k for k in range(int(settings["seeds"]))]
    cases = [tuple(map(float, c)) for c in settings["cases"]] if settings.get("cases") else None
    result = V.validate(int(settings["spp"]), seeds, cases=cases, progress=ctx.progress.info)
    result["digest"] = key
    write_json(target, result)
    ctx.numbers["validation"] = result


def geometry(ctx: Context) -> None:
    """Per-pixel geometry of every image render. In a path-traced render, pixels the finite
    medium box cuts short (:func:`box_clipped`) join the geometry's ``mixed`` pixels, left
    out everywhere; the discrete-ordinates slab is laterally infinite, as the model's."""
    targets = [j for j in ctx.study.jobs if j.id in ctx.renders and j.kind != "probe"]
    clipped = {}
    for i, job in enumerate(targets, 1):
        t0 = time.perf_counter()
        geom = geometry_of(ctx.specs[job.id], ctx.out, ctx.progress.stream)
        cut = box_clipped(ctx.specs[job.id], geom) if job.engine == "mitsuba" else np.zeros(geom.sin_phi.shape, bool)
        mixed = cut if geom.mixed is None else (np.asarray(geom.mixed, bool) | cut)
        ctx.geometry[job.id] = replace(geom, mixed=mixed)
        clipped[job.id] = int(np.count_nonzero(cut))
        ctx.progress.step(i, len(targets), f"{job.id} ({time.perf_counter() - t0:.2f} s)")
    ctx.numbers["box_clipped_pixels"] = clipped
