"""``hazestudy run``: the main job on a preset, in this process or on a Dask cluster.

Parses the arguments, validates the preset and the output folder before any work, and
calls :func:`hazestudy.stages.pipeline.run_study`.
"""

from __future__ import annotations

import re

from hazestudy.infra import paths
from hazestudy.infra.argtypes import positive_int
from hazestudy.infra.errors import UsageError
from hazestudy.infra.mitsuba_env import RenderingUnavailableError
from hazestudy.infra.outpaths import check_output_folder
from hazestudy.study.cluster import runner
from hazestudy.stages.pipeline import run_study
from hazestudy.study.plan import StudyError, check_refusals, load_study

#: Most worker processes of a local cluster [1].
MAX_LOCAL_WORKERS = 256


def add_arguments(parser) -> None:
    parser.add_argument("--preset", default="quick", help="study preset (configs/<name>.yaml) or a .yaml path")
    parser.add_argument("--out", default=None, help="results folder (default: results/)")
    parser.add_argument("--skip-validation", action="store_true",
                        help="skip the validation stage (adding-doubling and the 3-D check)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run every render, geometry pass and calibration as a task on the Dask scheduler at "
                            "ADDRESS (e.g. tcp://10.0.0.1:8786; the results folder must be shared with its workers)")
    where.add_argument("--workers", type=positive_int(MAX_LOCAL_WORKERS), default=None, metavar="N",
                       help="start a local Dask cluster of N worker processes for the run and stop it afterwards")
    parser.add_argument("--dashboard", action="store_true", help="print the Dask dashboard's address")


#: A Dask scheduler address: ``[scheme://]host:port`` (scheme tcp, tls, ucx, ws, wss) or ``inproc://...``.
SCHEDULER_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$"
                               r"|^inproc://\S+$")


def check_scheduler(address: str) -> None:
    """``--scheduler``: an address Dask can dial (checked before Dask is asked, which answers a
    malformed one with a page of log lines)."""
    m = SCHEDULER_ADDRESS.match(address.strip())
    if not m or (m.group(1) and not 1 <= int(m.group(1)) <= 65535):
        raise UsageError(f"--scheduler {address!r}: not a scheduler address; expected [tcp://]HOST:PORT, "
                         f"e.g. tcp://10.0.0.1:8786")


def main(args) -> int:
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    check_output_folder(args.out if args.out is not None else paths.results_dir(), "--out")
    try:
        study = load_study(args.preset)
        check_refusals(study)
    except StudyError as exc:
        raise UsageError(str(exc)) from exc

    if args.dashboard and not (args.scheduler or args.workers):
        raise UsageError("--dashboard needs --scheduler or --workers (the in-process run has no dashboard)")
    try:
        with runner(args.scheduler, args.workers, args.dashboard) as where:
            if where.dashboard:
                print(f"Dask dashboard: {where.dashboard}", flush=True)
            report = run_study(study, out=args.out, validation=not args.skip_validation, runner=where)
    except RenderingUnavailableError as exc:
        raise UsageError(f"cannot render here: {exc}") from None
    print(f"report: {report}")
    return 0
