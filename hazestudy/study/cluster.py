"""Where the study's tasks run: in this process (the default), or as tasks on a Dask
distributed cluster (``hazestudy run --scheduler ADDRESS`` or ``--workers N``).

A :class:`Task` is a function of picklable arguments (:mod:`hazestudy.study.tasks`) with a key
built from the digest its product is cached under, so the scheduler runs identical work
once and a task run again (a retry, a resumed study) finds its product on disk. The
results folder must be one every worker sees (a shared file system on a cluster).

Workers are fresh processes: :class:`WorkerSetup` configures each one (libLLVM, the
Mitsuba variant, the plugins) before its first task, and each worker runs one task at a
time, a render using the study's stated number of Dr.Jit threads (its image depends on
it: :data:`analysis.constants.RENDER_THREADS`). A worker that dies mid-task loses
nothing: the scheduler runs the task elsewhere and a render resumes from its finished
passes. Results do not depend on where or in what order tasks ran.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import Callable

from distributed import Client, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin

from hazestudy.infra.errors import UsageError

#: Seconds to wait for a scheduler to answer before giving up [s].
SCHEDULER_TIMEOUT_S = 5.0
#: Times a task that raised is run again before the study stops (a worker's death is
#: handled by the scheduler itself: ``distributed.scheduler.allowed-failures``) [1].
TASK_RETRIES = 2


@dataclass
class Task:
    """One unit of work: ``fn(*args)`` under ``key`` (equal keys are the same work)."""

    key: str
    fn: Callable
    args: tuple
    label: str
    may_fail: bool = False  #: a failure is a result (the stability audit), not the study's end
    threads: int = 1  #: CPU threads the task keeps busy (a path-traced render: its Dr.Jit threads)


def timed(fn, *args):
    """``(fn(*args), seconds)``: how tasks report their own duration (where they ran)."""
    t0 = time.perf_counter()
    return fn(*args), time.perf_counter() - t0


class _Log:
    """What a runner did: one record per task run, for the study's cost figures."""

    def __init__(self):
        self.records: list[dict] = []

    def note(self, task: Task, seconds: float, failed: bool) -> None:
        self.records.append({"label": task.label, "key": task.key, "seconds": seconds, "threads": task.threads,
                             "failed": failed})


class InProcess(_Log):
    """Runs tasks one after the other in this process (the embedded default)."""

    name = "in-process"
    dashboard = None

    def run(self, tasks: list[Task], progress) -> dict:
        """``key -> result`` (an exception for a failed ``may_fail`` task)."""
        out, n = {}, len(tasks)
        for i, t in enumerate(tasks, 1):
            t0 = time.perf_counter()
            if t.key not in out:
                try:
                    out[t.key], seconds = timed(t.fn, *t.args)
                except Exception as exc:  # noqa: BLE001 - re-raised unless the task may fail
                    if not t.may_fail:
                        raise
                    out[t.key], seconds = exc, time.perf_counter() - t0
                self.note(t, seconds, isinstance(out[t.key], Exception))
            state = "FAILED" if isinstance(out[t.key], Exception) else "done"
            progress.step(i, n, f"{t.label}: {state} ({time.perf_counter() - t0:.1f} s)")
        return out


class DaskRunner(_Log):
    """Runs tasks on a Dask distributed cluster through ``client``."""

    def __init__(self, client, dashboard: bool = False):
        super().__init__()
        self.client = client
        self.name = f"Dask cluster at {client.scheduler.address}"
        self.dashboard = client.dashboard_link if dashboard else None

    def run(self, tasks: list[Task], progress) -> dict:
        """``key -> result``, as :meth:`InProcess.run`; the progress line counts tasks done,
        running and failed."""
        unique = {t.key: t for t in tasks}
        futures = {self.client.submit(timed, t.fn, *t.args, key=t.key, pure=False, retries=TASK_RETRIES): t
                   for t in unique.values()}
        out, failed, done = {}, 0, 0
        for future in as_completed(list(futures)):
            t = futures[future]
            if future.status == "error":
                exc = future.exception()
                if not t.may_fail:
                    for f in futures:
                        f.cancel()
                    raise exc
                out[t.key], failed = exc, failed + 1
                self.note(t, float("nan"), True)
            else:
                out[t.key], seconds = future.result()
                self.note(t, seconds, False)
            done += 1
            running = sum(len(v) for v in self.client.processing().values())
            state = "FAILED" if isinstance(out[t.key], Exception) else "done"
            progress.step(done, len(futures), f"{t.label}: {state} (tasks: {done} done, {running} running, "
                                              f"{failed} failed)")
        return out


class WorkerSetup(WorkerPlugin):
    """A Dask worker plugin: libLLVM, the Mitsuba variant and the plugins, set up in each
    fresh worker process before its first task."""

    name = "hazestudy-setup"

    def setup(self, worker=None):
        from hazestudy.infra.mitsuba_env import mitsuba

        mitsuba()


@contextlib.contextmanager
def runner(scheduler: str | None = None, workers: int | None = None, dashboard: bool = False):
    """The runner of a study: in-process, a Dask cluster at ``scheduler``, or a local
    cluster of ``workers`` processes started for the study and stopped after it."""
    if scheduler is None and not workers:
        yield InProcess()
        return
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               dashboard_address=":0")  # a free port: never clashes with another cluster
        scheduler = cluster.scheduler_address
    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise UsageError(f"no Dask scheduler answers at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s ({exc})") from None
    try:
        client.register_plugin(WorkerSetup())
        yield DaskRunner(client, dashboard)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
