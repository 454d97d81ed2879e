"""What every stage shares: the run's :class:`Context` and the adapters that touch the
scene, render and geometry layers (everything after them works on arrays and dicts)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from analysis.exr import read_exr

from hazestudy.infra import paths
from hazestudy.study.cluster import InProcess, Task
from hazestudy.infra.progress import Progress
from hazestudy.study.plan import RenderJob, Study
from hazestudy.study.tasks import geometry_key, geometry_task, render_key, render_task


def render_task_of(ctx: "Context", job: RenderJob, spec) -> Task:
    """The render of ``job`` as a task keyed by the digest of its file."""
    st = job.settings
    args = (spec, job.engine, st.spp, st.passes, ctx.study.seed, st.threads, str(paths.renders_dir(ctx.out)),
            str(paths.cache_dir(ctx.out) / "partial"), st.integrator)
    return Task(render_key(spec, job.engine, st.spp, st.passes, ctx.study.seed, st.threads, st.integrator),
                render_task, args,
                f"{job.id} ({job.engine})",
                may_fail=job.group == "stability" or (job.twin_of or "").startswith("stability/"),
                threads=st.threads if job.engine == "mitsuba" else 1)


def geometry_task_of(ctx: "Context", spec) -> Task:
    """The geometry pass of ``spec`` as a task keyed by the digest of its cache file."""
    return Task(geometry_key(spec), geometry_task, (spec, str(paths.cache_dir(ctx.out))), f"geometry {spec.kind}")


@dataclass
class Context:
    study: Study
    out: Path
    progress: Progress
    numbers: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)  #: job id -> SceneSpec
    renders: dict = field(default_factory=dict)  #: job id -> EXR path
    geometry: dict = field(default_factory=dict)  #: job id -> Geometry
    figures: dict = field(default_factory=dict)  #: name -> (PNG path, caption)
    failures: dict = field(default_factory=dict)  #: job id -> error text
    started: float = field(default_factory=time.perf_counter)  #: perf_counter at the run's start [s]
    runner: object = field(default_factory=InProcess)  #: where tasks run (:mod:`hazestudy.study.cluster`)

    def read(self, job_id: str):
        return read_exr(self.renders[job_id])
