"""``hazestudy run``: the main job, from a study preset to the validation report.

Stages (each shows progress; each product is written atomically and reused on a
restart, so a run killed at any point loses nothing already done):

1. references   reference renders of every scene, sweep value and stability case;
2. validation   renderer vs adding-doubling (slab R and T);
   (path tracing, and the noise-free discrete-ordinates images of plane-parallel scenes);
3. geometry     per-pixel geometry of every scene (Mitsuba ray casts, cached);
4. calibration  emcee fit of the paper's model to the references;
5. evaluation   the path tracer against discrete ordinates per pixel; model images
                (exact, paper, simulator), error maps, failure atlas,
                error against run time, stability audit;
6. report       ``<out>/report/index.html`` with figures (PNG) and numbers (JSON, CSV).
"""

from __future__ import annotations

import platform
import subprocess
import time
from pathlib import Path

from . import paths
from .errors import UsageError
from .outpaths import check_output_folder
from .progress import Progress
from .study import Study, StudyError, check_refusals, load_study


def add_arguments(parser) -> None:
    parser.add_argument("--preset", default="quick", help="study preset (configs/<name>.yaml) or a .yaml path")
    parser.add_argument("--out", default=None, help="results folder (default: results/)")
    parser.add_argument("--skip-validation", action="store_true", help="skip the adding-doubling stage")


def main(args) -> int:
    check_output_folder(args.out if args.out is not None else paths.results_dir(), "--out")
    try:
        study = load_study(args.preset)
        check_refusals(study)
    except StudyError as exc:
        raise UsageError(str(exc)) from exc
    from .mitsuba_env import RenderingUnavailableError

    try:
        report = run_study(study, out=args.out, validation=not args.skip_validation)
    except RenderingUnavailableError as exc:
        raise UsageError(f"cannot render here: {exc}") from None
    print(f"report: {report}")
    return 0


def code_commit() -> str:
    """The git commit of the code (with ``-dirty`` if the code in the work tree differs)."""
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
    from . import llvm
    from .mitsuba_env import VARIANT, mitsuba

    mi = mitsuba()
    import drjit as dr
    import os

    choice = llvm.find_libllvm()
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cores": os.cpu_count(),
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "variant": VARIANT,
        "llvm": f"{choice.path} ({choice.major})",
        "commit": code_commit(),
    }


def _relative(source: str) -> str:
    """A preset path relative to the project (no machine's absolute path in a report)."""
    p = Path(source)
    try:
        return str(p.resolve().relative_to(paths.ROOT))
    except ValueError:
        return p.name


def run_study(study: Study, out=None, validation: bool = True, progress: Progress | None = None) -> Path:
    """Run every stage of ``study``; return the path of the report page.

    A study with a part the scene layer refuses fails (:class:`StudyError`) before any
    stage; damaged cache entries of earlier runs are reported and recomputed.
    """
    from . import stages
    from .cachecheck import discard_damaged

    check_refusals(study)
    progress = progress or Progress()
    out = paths.results_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    discard_damaged(out, progress.stream)
    t0 = time.perf_counter()
    ctx = stages.Context(study=study, out=out, progress=progress)
    ctx.numbers["environment"] = environment()
    ctx.numbers["study"] = {
        "name": study.name, "description": study.description, "source": _relative(study.source),
        "seed": study.seed,
        "render": vars(study.settings), "n_renders": len(study.jobs),
    }
    progress.stage(f"1/6 references ({len(study.jobs)} renders, study {study.name!r})")
    stages.references(ctx)
    progress.stage("2/6 validation against adding-doubling")
    if validation:
        stages.validation(ctx)
    else:
        progress.info("skipped (--skip-validation)")
    progress.stage("3/6 geometry")
    stages.geometry(ctx)
    progress.stage("4/6 calibration")
    stages.calibration(ctx)
    progress.stage("5/6 evaluation")
    progress.info("path tracer against discrete ordinates")
    stages.agreement(ctx)
    stages.evaluation(ctx)
    stages.error_maps(ctx)
    stages.error_vs_time(ctx)
    stages.light_profiles(ctx)
    ctx.numbers["recommended"] = stages.recommended(ctx)
    stages.slips(ctx)
    progress.info("stability audit")
    stages.stability(ctx)
    progress.stage("6/6 report")
    ctx.numbers["wall_time_s"] = time.perf_counter() - t0
    page = stages.report(ctx)
    progress.info(f"done in {time.perf_counter() - t0:.0f} s")
    return page
