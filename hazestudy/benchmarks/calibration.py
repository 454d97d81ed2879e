"""``hazestudy bench calibrate``: log-probability evaluations per second and wall time of
the default calibration problem (:func:`analysis.calibration.synthetic.bench_problem`)."""

from __future__ import annotations

import time

from analysis.calibration import calibrate
from analysis.calibration.synthetic import BENCH_SIZE_PX, bench_problem


def bench_calibrate(seed: int = 0, size: int = BENCH_SIZE_PX, progress=None) -> dict:
    """Benchmark: log-probability evaluations per second and wall time of the default calibration."""
    datasets, _ = bench_problem(seed, size)
    t0 = time.perf_counter()
    result = calibrate(datasets, method="paper", seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    fits = list(result["scenes"].items()) + [("joint", result["joint"])]
    return {
        "wall_time_s": wall,
        "fits": {k: {"log_prob_evals_per_s": r["log_prob_evals_per_s"], "wall_time_s": r["wall_time_s"],
                     "converged": r["convergence"]["converged"], "n_steps": r["convergence"]["n_steps"],
                     "n_tau": r["convergence"]["n_tau"], "acceptance": r["convergence"]["acceptance"],
                     "free": len(r["correlation"]["names"])}
                 for k, r in fits if r and "params" in r},
    }



def bench_entry(args=None) -> dict:
    """Entry for :data:`hazestudy.commands.bench.BENCHMARKS` (``hazestudy bench calibrate``); prints its figures."""
    out = bench_calibrate()
    print(f"calibrate: default problem (4 synthetic {BENCH_SIZE_PX}x{BENCH_SIZE_PX} scenes + probe), "
          f"wall time {out['wall_time_s']:.1f} s")
    for key, f in out["fits"].items():
        print(f"  {key:<11} {f['free']:2d} free, {f['log_prob_evals_per_s']:8.0f} log-prob evals/s, "
              f"{f['wall_time_s']:6.1f} s, {f['n_steps']} steps = {f['n_tau']:.0f} tau, "
              f"acceptance {f['acceptance']:.2f}, converged {f['converged']}")
    return out
