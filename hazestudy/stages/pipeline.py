"""The main job, from a study preset to the validation report (``hazestudy run``).

Stages (each shows progress; each product is written atomically and reused on a
restart, so a run killed at any point loses nothing already done):

1. references   reference renders of every scene, sweep value and stability case
                (path tracing, and the noise-free discrete-ordinates images of plane-parallel scenes);
2. validation   renderer vs adding-doubling (slab R and T); 3-D haze vs Mitsuba's C++
                grid medium per pixel and the flux balance (the preset's ``grid3d``);
3. geometry     per-pixel geometry of every scene (Mitsuba ray casts, cached);
4. calibration  emcee fit of the paper's model to the references;
5. evaluation   the path tracer against discrete ordinates per pixel; model images
                (exact, paper, simulator), error maps, failure atlas,
                error against run time, stability audit;
6. report       ``<out>/report/index.html`` with figures (PNG) and numbers (JSON, CSV).
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

from hazestudy import __version__, stages
from hazestudy.infra import paths
from hazestudy.infra.mitsuba_env import versions
from hazestudy.infra.progress import Progress
from hazestudy.study.cachecheck import discard_damaged
from hazestudy.study.cluster import InProcess
from hazestudy.study.plan import Study, check_refusals


def code_commit() -> str:
    """The git commit of the code (with ``-dirty`` if the code in the work tree differs);
    an installed package names its version instead."""
    if not paths.SOURCE_TREE:
        return f"installed hazestudy {__version__}"
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=paths.ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()
        # the results the pipeline writes are tracked too; only code makes the commit dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!results"],
                               cwd=paths.ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def environment() -> dict:
    """The machine and software of this run (the report's reproducibility table)."""
    return {**versions(), "platform": platform.platform(), "cores": os.cpu_count(), "commit": code_commit()}


def _relative(source: str) -> str:
    """A preset path relative to the project (no machine's absolute path in a report)."""
    p = Path(source)
    try:
        return str(p.resolve().relative_to(paths.ROOT))
    except ValueError:
        return p.name


def run_study(study: Study, out=None, validation: bool = True, progress: Progress | None = None,
              runner=None, until: str | None = None) -> Path | None:
    """Run every stage of ``study``; return the path of the report page.

    A study with a part the scene layer refuses fails (:class:`StudyError`) before any
    stage; damaged cache entries of earlier runs are reported and recomputed. ``until``: the
    name of the last stage to run (of :data:`hazestudy.stages.STAGES`; e.g. ``"calibration"``
    for the renders, validation and fits a cluster computes), after which the run stops
    without a report and returns None.
    """
    names = [name for name, _, _ in stages.STAGES]
    if until is not None and until not in names:
        raise ValueError(f"run_study: until={until!r} is not a stage; choose from {', '.join(names)}")
    check_refusals(study)
    progress = progress or Progress()
    out = paths.results_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    discard_damaged(out, progress.stream)
    ctx = stages.Context(study=study, out=out, progress=progress, runner=runner or InProcess())
    progress.info(f"tasks run {ctx.runner.name}")
    ctx.numbers["environment"] = environment()
    ctx.numbers["study"] = {
        "name": study.name, "description": study.description, "source": _relative(study.source),
        "seed": study.seed,
        "render": vars(study.settings), "n_renders": len(study.jobs),
    }
    skip = set() if validation else {"validation"}
    page = None
    ctx.numbers["warnings"] = progress.warnings  # one entry per distinct warning, with its count
    ctx.numbers["stage_times"] = progress.times  # wall and CPU seconds of each stage finished before the report
    with progress.capturing_warnings():
        for i, (name, title, steps) in enumerate(stages.STAGES, 1):
            progress.stage(f"{i}/{len(stages.STAGES)} {title}"
                           + (f" ({len(study.jobs)} renders, study {study.name!r})" if name == "references" else ""))
            if name in skip:
                progress.info("skipped (--skip-validation)")
                continue
            for j, step in enumerate(steps, 1):
                label, step = step if isinstance(step, tuple) else (step.__name__.replace("_", " "), step)
                if len(steps) > 1:
                    progress.step(j, len(steps), label)
                page = step(ctx)  # the last stage, the report, returns its page
            if name == until:
                progress.info(f"stopped after the {name} stage (until={until!r}): no report")
                break
    progress.summary()
    if progress.warnings:
        progress.info(f"{sum(w['count'] for w in progress.warnings)} warnings ({len(progress.warnings)} distinct, "
                      f"each printed once above; listed under 'warnings' in the report's numbers)")
    progress.info(f"done in {time.perf_counter() - ctx.started:.0f} s")
    return page
