"""What a study costs, and the wall time it implies on a cluster, from the tasks a run
recorded (``results/report/numbers.json``, key ``tasks``; run the study from scratch
first, so no task was reused from disk).

The estimate: tasks of a stage (renders, then geometry passes, then calibrations) start
only when the stage before has finished; within a stage they go longest first to the
next free worker (LPT list scheduling, within 4/3 of the optimum); the rest of the run
(evaluation, report) stays in the main process, as measured. Each worker is taken to run
one task at a time at the speed measured here.

    python scripts/cluster_estimate.py [results/report/numbers.json] [--workers 10 100]
"""

from __future__ import annotations

import argparse
import heapq
import json
from pathlib import Path

STAGES = ("render", "geometry", "calibration")


def makespan(seconds: list[float], workers: int) -> float:
    """Finish time of ``seconds`` on ``workers`` workers, longest first to the next free one."""
    free = [0.0] * workers
    for s in sorted(seconds, reverse=True):
        heapq.heapreplace(free, free[0] + s)
    return max(free) if seconds else 0.0


def estimate(numbers: dict, workers: list[int]) -> dict:
    records = [r for r in numbers["tasks"]["records"] if not r["failed"]]
    by_stage = {s: [r["seconds"] for r in records if r["key"].startswith(s + "-")] for s in STAGES}
    task_s = sum(sum(v) for v in by_stage.values())
    serial = max(float(numbers["wall_time_s"]) - task_s, 0.0)
    out = {"tasks": len(records), "cpu_hours": numbers["tasks"]["cpu_hours"],
           "task_seconds_by_stage": {s: sum(v) for s, v in by_stage.items()},
           "longest_task_s": max((r["seconds"] for r in records), default=0.0), "main_process_s": serial,
           "measured_wall_s": float(numbers["wall_time_s"]), "wall_s": {}}
    for n in workers:
        out["wall_s"][n] = serial + sum(makespan(v, n) for v in by_stage.values())
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("numbers", nargs="?", default="results/report/numbers.json")
    p.add_argument("--workers", type=int, nargs="+", default=[10, 100])
    args = p.parse_args(argv)
    e = estimate(json.loads(Path(args.numbers).read_text()), args.workers)
    print(f"{e['tasks']} tasks, {e['cpu_hours']:.2f} CPU-hours; task seconds by stage "
          + ", ".join(f"{k} {v:.0f}" for k, v in e["task_seconds_by_stage"].items())
          + f"; longest task {e['longest_task_s']:.0f} s; main process {e['main_process_s']:.0f} s; "
            f"measured wall time {e['measured_wall_s']:.0f} s")
    for n, w in e["wall_s"].items():
        print(f"  {n:4d} workers: about {w / 60:.1f} min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
