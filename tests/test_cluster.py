"""The study on Dask distributed: a local cluster gives the in-process results bit for bit,
a worker killed in the middle of a render changes nothing, and a scheduler that does not
answer is one clear line within a few seconds."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from analysis.exr import read_exr
from hazestudy import scenes
from hazestudy.infra import paths
from hazestudy.study.cluster import InProcess, Task, runner
from hazestudy.stages.pipeline import run_study
from hazestudy.study.plan import study_from_dict
from hazestudy.study.tasks import render_key, render_task

pytestmark = pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")

MINI = {
    "name": "mini", "seed": 3,
    "render": {"spp": 4, "passes": 2, "width": 8, "height": 8},
    "truth": {"width": 8, "height": 8},
    "calibration": {"method": "paper", "max_pixels": 40, "max_steps": 150},
    "shader_cost": {"px": 16, "frames": 3, "repeats": 1},
    "scenes": {"up": {"kind": "inside_up"}, "patchy": {"kind": "inside_up", "set": {"noise_amplitude": 0.5}}},
    # enough samples that a meter's render spans several Dr.Jit blocks (docs/PHYSICS.md 8.11)
    "validation": {"spp": 4096, "seeds": 2, "cases": [[0.9, 1.0, 0.0]]},
}
#: Header keys that say when, where and how long, not what: they differ between runs.
TIMING_KEYS = {"wall_time_s", "pass_times_s", "load_and_write_s", "created", "solve_time_s", "log_prob_evals_per_s",
               "corner_plot"}


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in TIMING_KEYS}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _run(out, **where):
    study = study_from_dict(json.loads(json.dumps(MINI)), source="tests/mini")
    with runner(**where) as r:
        run_study(study, out=out, validation=True, runner=r, until="calibration")  # what the cluster computes
    renders = {p.name: read_exr(p) for p in sorted(paths.renders_dir(out).glob("*.exr"))}
    validation = json.loads((paths.cache_dir(out) / "validation.json").read_text())
    return renders, json.loads(paths.calibration_file(out).read_text()), validation


@pytest.mark.slow
def test_a_local_cluster_gives_the_in_process_results_bit_for_bit(tmp_path):
    here, cal_here, val_here = _run(tmp_path / "here")
    there, cal_there, val_there = _run(tmp_path / "there", workers=2)
    assert sorted(here) == sorted(there) and len(here) >= 3  # the same renders, by digest
    for name in here:
        (layers_a, meta_a), (layers_b, meta_b) = here[name], there[name]
        assert sorted(layers_a) == sorted(layers_b)
        for layer in layers_a:
            assert np.array_equal(layers_a[layer], layers_b[layer]), (name, layer)  # bits, not tolerances
        assert _strip(meta_a) == _strip(meta_b)
    assert _strip(cal_here) == _strip(cal_there)
    assert val_here["rows"] and val_here["rows"] == val_there["rows"]  # the adding-doubling rows, bit for bit


def _slow_render():
    spec = scenes.resolve("inside_up", {"width": "24", "height": "24"})
    return spec, dict(engine="mitsuba", spp=64, passes=4, seed=11, threads=1)


@pytest.mark.slow
def test_a_worker_killed_mid_render_changes_nothing(tmp_path):
    spec, s = _slow_render()
    out, partial = tmp_path / "renders", tmp_path / "partial"
    key = render_key(spec, s["engine"], s["spp"], s["passes"], s["seed"], s["threads"])
    args = (spec, s["engine"], s["spp"], s["passes"], s["seed"], s["threads"], str(out), str(partial))
    with runner(workers=2) as r:
        future = r.client.submit(render_task, *args, key=key, pure=False)
        deadline = time.time() + 120
        while not list(partial.glob("*.npz")) and time.time() < deadline:  # a pass is done: kill its worker
            time.sleep(0.05)
        assert list(partial.glob("*.npz")), "no pass finished in time"
        busy = [w for w, keys in r.client.processing().items() if key in keys]
        assert busy
        pid = r.client.run(os.getpid, workers=busy)[busy[0]]
        os.kill(pid, signal.SIGKILL)
        path = future.result(timeout=300)
    killed = read_exr(path)
    again = read_exr(render_task(*args[:-2], str(tmp_path / "again"), str(tmp_path / "partial2")))
    for layer in again[0]:
        assert np.array_equal(killed[0][layer], again[0][layer]), layer
    assert killed[1]["seeds"] == again[1]["seeds"]


def test_a_scheduler_that_does_not_answer_is_one_line_within_seconds(tmp_path):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "hazestudy.cli", "run", "--preset", "quick", "--out",
                           str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:9"],
                          capture_output=True, text=True, timeout=60, cwd=paths.ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "tcp://127.0.0.1:9" in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert time.perf_counter() - t0 < 30
    assert not (tmp_path / "r" / "renders").exists()  # nothing rendered


def test_in_process_runs_equal_keys_once():
    calls = []
    tasks = [Task("k", calls.append, (1,), "a"), Task("k", calls.append, (1,), "b"), Task("j", calls.append, (2,), "c")]

    class Quiet:
        def step(self, *a):
            pass

    out = InProcess().run(tasks, Quiet())
    assert calls == [1, 2] and set(out) == {"k", "j"}


def test_a_failing_task_that_may_fail_is_a_result():
    def boom():
        raise ValueError("no")

    class Quiet:
        def step(self, *a):
            pass

    out = InProcess().run([Task("x", boom, (), "x", may_fail=True)], Quiet())
    assert isinstance(out["x"], ValueError)
    with pytest.raises(ValueError):
        InProcess().run([Task("y", boom, (), "y")], Quiet())


def test_the_cluster_estimate_schedules_longest_first_with_stage_barriers():
    sys.path.insert(0, str(paths.ROOT / "scripts"))
    import cluster_estimate as E

    assert E.makespan([3.0, 3.0, 2.0, 2.0, 2.0], 2) == 7.0  # LPT: 3+2+2 | 3+2
    assert E.makespan([5.0], 100) == 5.0 and E.makespan([], 4) == 0.0
    numbers = {"wall_time_s": 20.0, "tasks": {"cpu_hours": 0.01, "records": [
        {"key": "render-a", "seconds": 4.0, "failed": False}, {"key": "render-b", "seconds": 4.0, "failed": False},
        {"key": "geometry-a", "seconds": 1.0, "failed": False}, {"key": "calibration-x", "seconds": 6.0,
                                                                  "failed": False}]}}
    e = E.estimate(numbers, [1, 2])
    assert e["main_process_s"] == 5.0
    assert e["wall_s"][1] == 20.0 and e["wall_s"][2] == 5.0 + 4.0 + 1.0 + 6.0


#: One adding-doubling case, large enough that a render's samples span several Dr.Jit blocks.
VALIDATION_CASE, VALIDATION_SPP, VALIDATION_SEEDS = (0.9, 1.0, 0.0), 4096, (1000, 1001)


def _validation_rows():
    from hazestudy.checks import adding_doubling as V

    return V.validate(VALIDATION_SPP, VALIDATION_SEEDS, cases=[VALIDATION_CASE])["rows"]


def test_validation_rows_do_not_depend_on_the_process_or_its_thread_count():
    """The adding-doubling rows run in the main process, whose Dr.Jit thread count is whatever
    ran before (a study's in-process renders set it, a Dask study's main process never
    renders); a one-pixel meter summed on several threads changed the last bits of R and T
    from run to run. The meters now render on one thread: the same bits in any process."""
    from distributed import Client, LocalCluster

    from hazestudy.infra.mitsuba_env import drjit

    dr = drjit()
    before = dr.thread_count()
    try:
        rows = {}
        for n in (1, 2, 3, 4, 2):
            dr.set_thread_count(n)
            rows.setdefault(n, []).append(_validation_rows())
            assert dr.thread_count() == n  # restored after the meters
    finally:
        dr.set_thread_count(before)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        rows["worker"] = [client.submit(_validation_rows, pure=False).result(timeout=120)]
    reference = rows[1][0]
    for where, runs in rows.items():
        for got in runs:
            for a, b in zip(reference, got, strict=True):
                assert (a["mitsuba"], a["se"]) == (b["mitsuba"], b["se"]), (where, a["quantity"])  # bits
