"""Stages 1-3: the reference renders, the renderer against adding-doubling and 3-D haze
against Mitsuba's C++ grid medium, and the per-pixel geometry of every image."""

from __future__ import annotations

from pathlib import Path


from analysis.jsonio import write_json

from hazestudy.infra import paths
from hazestudy.checks import adding_doubling as V
from hazestudy.checks import suite3d
from hazestudy.scenes import resolve
from hazestudy.study.plan import job_spec
from hazestudy.engines.geometry import with_box_cut
from .cache import digest, product_code, reusable
from .context import Context, geometry_task_of, render_task_of

#: The adding-doubling renders' seeds start this far above the study's seed, so they
#: never repeat a reference render's passes (seeds seed, seed + 1, ...) [1].
VALIDATION_SEED_OFFSET = 1000
#: The 3-D check's seeds start this far above the study's seed (haze passes from here, C++
#: and flux meters above: :mod:`hazestudy.checks.suite3d`), clear of the adding-doubling's [1].
GRID3D_SEED_OFFSET = 5000


def references(ctx: Context) -> None:
    """Every render of the study, as tasks (in this process or on a cluster); a stability
    render that fails is a result of the audit, any other failure stops the study."""
    jobs = ctx.study.jobs
    tasks = {}
    for job in jobs:
        spec = job_spec(job)  # the study's refusals were checked before any stage (check_refusals)
        ctx.specs[job.id] = spec
        tasks[job.id] = render_task_of(ctx, job, spec)
    results = ctx.runner.run(list(tasks.values()), ctx.progress)
    table = {}
    for job in jobs:
        result = results[tasks[job.id].key]
        if isinstance(result, Exception):
            ctx.failures[job.id] = f"{type(result).__name__}: {result}"
            continue
        path = ctx.renders[job.id] = Path(result)
        meta = ctx.read(job.id)[1]
        table[job.id] = {
            "file": str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path),
            "kind": job.kind, "group": job.group, "label": job.label, "engine": job.engine,
            "spp": meta.get("spp"), "passes": meta.get("passes"), "seeds": meta.get("seeds"),
            "threads": meta.get("threads"), "wall_time_s": meta.get("wall_time_s"), "params": meta.get("params"),
        }
    ctx.numbers["renders"] = table
    ctx.numbers["render_failures"] = ctx.failures


def validation(ctx: Context) -> None:
    """Slab R and T against adding-doubling; cached by its settings in the results folder."""
    settings = ctx.study.validation
    key = digest({"settings": settings, "cases": [V.ALBEDOS, V.THICKNESSES, V.GS], "seed": ctx.study.seed,
                   "code": product_code("validation")})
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


def grid3d_validation(ctx: Context) -> None:
    """3-D haze against the C++ grid medium per pixel, the test's power and the flux balance
    (the preset's ``grid3d`` block; none: skipped); cached by its settings, the kinds' scenes,
    the seed and the code in the results folder."""
    settings = ctx.study.grid3d
    if not settings:
        ctx.progress.info("no grid3d block in the preset: skipped")
        return
    key = digest({"settings": settings, "scenes": {k: resolve(k).digest() for k in settings["kinds"]},
                  "seed": ctx.study.seed, "code": product_code("grid3d")})
    target = paths.cache_dir(ctx.out) / "grid3d.json"
    old = reusable(target, "digest", key, ctx.progress, "the 3-D check against the C++ grid medium")
    if old is not None:
        ctx.numbers["grid3d"] = old
        return
    result = suite3d.validate(settings, ctx.study.seed + GRID3D_SEED_OFFSET, progress=ctx.progress.info)
    result["digest"] = key
    write_json(target, result)
    ctx.numbers["grid3d"] = result


def geometry(ctx: Context) -> None:
    """Per-pixel geometry of every image render. In a path-traced render, pixels the finite
    medium box cuts short (:func:`hazestudy.engines.geometry.box_clipped`) join the geometry's ``mixed`` pixels, left
    out everywhere; the discrete-ordinates slab is laterally infinite, as the model's."""
    targets = [j for j in ctx.study.jobs if j.id in ctx.renders and j.kind != "probe"]
    tasks = {j.id: geometry_task_of(ctx, ctx.specs[j.id]) for j in targets}
    results = ctx.runner.run(list(tasks.values()), ctx.progress)
    clipped = {}
    for job in targets:
        ctx.geometry[job.id], clipped[job.id] = with_box_cut(ctx.specs[job.id], results[tasks[job.id].key],
                                                              path_traced=job.engine == "mitsuba")
    ctx.numbers["box_clipped_pixels"] = clipped
