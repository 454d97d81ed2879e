"""What every stage shares: the run's :class:`Context` and the adapters that touch the
scene, render and geometry layers (everything after them works on arrays and dicts)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from analysis.exr import read_exr
from analysis.geometry import compute_geometry

from .. import disort_render, paths
from ..progress import Progress
from ..render import render
from ..study import RenderJob, Study


def render_job(ctx: "Context", job: RenderJob, spec) -> Path:
    if job.engine == "disort":
        return Path(disort_render.render(spec, out=paths.renders_dir(ctx.out)))
    return Path(render(spec, spp=job.settings.spp, passes=job.settings.passes, seed=ctx.study.seed,
                       out=paths.renders_dir(ctx.out), partial_dir=paths.cache_dir(ctx.out) / "partial"))


def geometry_of(spec, out, stream=None):
    return compute_geometry(spec, cache_dir=paths.cache_dir(out), stream=stream)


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

    def read(self, job_id: str):
        return read_exr(self.renders[job_id])
