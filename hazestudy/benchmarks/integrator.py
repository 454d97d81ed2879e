"""``hazestudy bench integrator``: efficiency of the ``haze`` integrator against
``volpath`` + ``hazeslab`` and, on the uniform profile, against ``volpath`` with
Mitsuba's C++ ``homogeneous`` medium, measured in one run.

Efficiency per pixel is ``1 / (variance of one pass x CPU time of one pass)`` [1/s]
(:func:`hazestudy.checks.integrator_check.efficiency`); the figures are medians over pixels of
the per-pixel ratios. Every engine renders the same scene (``SceneSpec``) with the
references' depths (``rr_depth = RR_DEPTH``); ``haze`` is also timed with an early
Russian roulette (:data:`hazestudy.checks.integrator_check.EARLY_RR_DEPTH`), which its
uncapped roulette allows. Timings are process CPU seconds (robust to other jobs on shared cores), one run, no
repetitions -- printed, not tested.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from hazestudy.checks import integrator_check as ic
from hazestudy.scenes import KINDS, resolve

#: Profiles benchmarked (keys of :data:`hazestudy.checks.integrator_check.CASES`).
BENCH_CASES = ("uniform", "exponential", "patchy")
#: Film [px] (the probe: rows per depth), samples per pass, passes, seed of the benchmark.
FILM, PROBE_ROWS, SPP, PASSES, SEED = 16, 2, 64, 16, 101
#: The C++ medium that replaces ``hazeslab`` in the uniform comparison (same sigma_t,
#: albedo, phase function; only valid for the uniform, noise-free profile).
HOMOGENEOUS_MEDIUM = """<medium type="homogeneous" id="haze">
        <rgb name="sigma_t" value="$sigma_t"/>
        <rgb name="albedo" value="$albedo"/>
        <phase type="hg">
            <float name="g" value="$g"/>
        </phase>
    </medium>"""


def homogeneous_file(spec, folder: Path) -> Path:
    """``spec``'s scene file with the ``hazeslab`` block replaced by :data:`HOMOGENEOUS_MEDIUM`."""
    return ic.swap_medium(spec, HOMOGENEOUS_MEDIUM, folder)


def _ratio(a: ic.Passes, b: ic.Passes) -> float:
    """Median over pixels of efficiency(a) / efficiency(b) (pixels with noise in both)."""
    with np.errstate(divide="ignore", invalid="ignore"):  # noise-free pixels (sky seen directly)
        r = ic.efficiency(a) / ic.efficiency(b)
    r = r[np.isfinite(r) & (r > 0)]
    return float(np.median(r)) if r.size else float("nan")


def _bench_case(kind: str, case: str, spp: int, passes: int, film: int, folder: Path) -> dict:
    spec = resolve(kind, {"width": film, "height": PROBE_ROWS if kind == "probe" else film, **ic.CASES[case]})
    runs = {"volpath": ic.render_spec(spec, "volpath", passes, spp, SEED),
            "haze": ic.render_spec(spec, "haze", passes, spp, SEED),
            "haze_early_rr": ic.render_spec(spec, "haze", passes, spp, SEED, rr_depth=ic.EARLY_RR_DEPTH)}
    if case == "uniform":
        runs["homogeneous"] = ic.render_spec(spec, "volpath", passes, spp, SEED, file=homogeneous_file(spec, folder))
    row = {"seconds": {k: r.seconds for k, r in runs.items()},
           "haze_vs_volpath": _ratio(runs["haze"], runs["volpath"]),
           "haze_early_rr_vs_volpath": _ratio(runs["haze_early_rr"], runs["volpath"]),
           "agreement": str(ic.compare(runs["volpath"], runs["haze"]))}
    if "homogeneous" in runs:
        row["haze_vs_homogeneous"] = _ratio(runs["haze"], runs["homogeneous"])
        row["haze_early_rr_vs_homogeneous"] = _ratio(runs["haze_early_rr"], runs["homogeneous"])
        row["homogeneous_vs_volpath"] = _ratio(runs["homogeneous"], runs["volpath"])
    return row


def _print_row(kind: str, case: str, row: dict) -> None:
    s = row["seconds"]
    times = " ".join(f"{k} {v:.1f}s" for k, v in s.items())
    text = f"{kind:<10} {case:<11} haze/volpath {row['haze_vs_volpath']:5.2f} (early RR {row['haze_early_rr_vs_volpath']:5.2f})"
    if "haze_vs_homogeneous" in row:
        text += (f"  haze/homogeneous {row['haze_vs_homogeneous']:5.2f} (early RR "
                 f"{row['haze_early_rr_vs_homogeneous']:5.2f}), homogeneous/volpath {row['homogeneous_vs_volpath']:5.2f}")
    print(f"{text}  [{times}]", flush=True)


def bench_integrator(args) -> dict:
    """Run the benchmark over ``args.kinds`` x ``args.cases``; print and return the figures
    (``{kind: {case: row}}``, efficiency ratios as medians over pixels)."""
    kinds = [k for k in getattr(args, "kinds", ",".join(KINDS)).split(",") if k]
    cases = [c for c in getattr(args, "cases", ",".join(BENCH_CASES)).split(",") if c]
    spp, passes, film = (int(getattr(args, k, d)) for k, d in (("spp", SPP), ("passes", PASSES), ("width", FILM)))
    print(f"efficiency = 1 / (variance x CPU time) per pixel; ratios are medians over pixels "
          f"({film} px film, {passes} x {spp} spp)")
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="hazestudy-bench-") as tmp:
        for kind in kinds:
            for case in cases:
                row = _bench_case(kind, case, spp, passes, film, Path(tmp))
                out.setdefault(kind, {})[case] = row
                _print_row(kind, case, row)
    return out
