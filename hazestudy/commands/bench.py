"""``hazestudy bench``: benchmarks that print their figures.

Benchmarks are looked up by name in :data:`hazestudy.benchmarks.registry.BENCHMARKS`;
``all`` runs every one. Each returns a JSON-able dict of its figures (also printed as it
goes); ``--json PATH`` saves them.
"""

from __future__ import annotations

import difflib

from analysis.jsonio import write_json
from hazestudy.benchmarks.integrator import BENCH_CASES
from hazestudy.benchmarks.medium import BENCH_PASSES, BENCH_REPEATS, BENCH_SPP, BENCH_TAUS, BENCH_WIDTH_PX
from hazestudy.benchmarks.registry import BENCHMARKS
from hazestudy.infra.argtypes import int_in, positive_int
from hazestudy.infra.errors import UsageError
from hazestudy.infra.outpaths import check_output_file
from hazestudy.scenes import KINDS


def add_arguments(parser) -> None:
    parser.add_argument("names", nargs="*", default=["all"], metavar="NAME",
                        help=f"benchmarks to run: {', '.join(BENCHMARKS)} or all (default)")
    parser.add_argument("--width", type=positive_int(4096), default=BENCH_WIDTH_PX, help="image width = height [px]")
    parser.add_argument("--spp", type=positive_int(2**16), default=BENCH_SPP, help="samples per pixel per pass")
    parser.add_argument("--passes", type=int_in(2, 1000), default=BENCH_PASSES, help="independent passes per repeat")
    parser.add_argument("--repeats", type=positive_int(1000), default=BENCH_REPEATS,
                        help="repeats (the median is reported)")
    parser.add_argument("--taus", type=float, nargs="+", default=list(BENCH_TAUS),
                        help="optical thicknesses of the cost sweep")
    parser.add_argument("--shader-px", type=positive_int(MAX_SHADER_PX), default=None,
                        help=f"shader benchmark image side [px], 1..{MAX_SHADER_PX} (1024)")
    parser.add_argument("--frames", type=int_in(MIN_FRAMES, 10_000), default=None,
                        help=f"shader benchmark: timed frames per shader, >= {MIN_FRAMES} (15)")
    parser.add_argument("--kinds", default=",".join(KINDS), help="integrator benchmark: comma-separated scene kinds")
    parser.add_argument("--cases", default=",".join(BENCH_CASES),
                        help="integrator benchmark: comma-separated profiles (uniform, exponential, patchy)")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")


#: Largest image side of the shader benchmark [px]; fewest timed frames (the median of 5 or more).
MAX_SHADER_PX = 8192
MIN_FRAMES = 5


def _listed(text: str, flag: str, known) -> list:
    """A comma-separated list of known names: none empty, none unknown, none twice, at least one."""
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise UsageError(f"{flag} {text!r}: give a comma-separated list of {', '.join(known)} (no empty item)")
    unknown = [t for t in items if t not in known]
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(known), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise UsageError(f"{flag}: unknown {', '.join(map(repr, unknown))}{hint}; choose from {', '.join(known)}")
    if len(set(items)) != len(items):
        raise UsageError(f"{flag} {text!r}: an item given twice")
    return items


def main(args) -> int:
    names = list(BENCHMARKS) if "all" in args.names else args.names
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise UsageError(f"unknown benchmark(s) {unknown}; choose from {list(BENCHMARKS)} or all")
    for k in ("width", "spp", "passes", "repeats"):
        if getattr(args, k, 1) < 1 or (k == "passes" and args.passes < 2):
            raise UsageError(f"--{k}={getattr(args, k)} is too small")
    if any(not 0 < t < float("inf") for t in getattr(args, "taus", [1.0])):
        raise UsageError(f"--taus must be finite and > 0, got {args.taus}")
    if "integrator" in names:
        args.kinds = ",".join(_listed(args.kinds, "--kinds", KINDS))
        args.cases = ",".join(_listed(args.cases, "--cases", BENCH_CASES))
    if args.json is not None:
        check_output_file(args.json, None, "--json", suffix=".json", folder_ok=False)
    results = {}
    for name in names:
        results[name] = BENCHMARKS[name][0](args)
    if args.json:
        write_json(args.json, results)
    return 0
