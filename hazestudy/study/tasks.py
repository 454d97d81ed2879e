"""The study's units of work as plain functions of picklable arguments, so they run the
same in this process or on a Dask worker (:mod:`hazestudy.study.cluster`): a reference render
(path tracer, discrete ordinates or the perturbation estimator), a geometry pass, a calibration. Each writes its
product to the shared results folder atomically and returns where it is (or the small
result itself); finished products on disk are reused, so a task that is run twice (a
retry, a resumed study) does the work once.
"""

from __future__ import annotations

import sys
from pathlib import Path

from analysis import calibration as cal
from hazestudy.engines.geometry import compute_geometry, geometry_digest

from hazestudy.engines import disort as disort_render, perturbation as perturbation_render
from hazestudy.engines.pathtracer import render, render_settings
from hazestudy.scenes import STUDY_INTEGRATOR, SceneSpec


def render_key(spec: SceneSpec, engine: str, spp: int, passes: int, seed: int, threads: int,
               integrator: str = STUDY_INTEGRATOR) -> str:
    """The task key of a render: its engine and the digest its file is cached under."""
    settings = (disort_render.render_settings() if engine == "disort" else
                perturbation_render.render_settings(spp, passes, seed, threads) if engine == "perturbation" else
                render_settings(spp, passes, seed, threads, integrator))
    return f"render-{engine}-{spec.kind}-{spec.digest(settings)}"


def render_task(spec: SceneSpec, engine: str, spp: int, passes: int, seed: int, threads: int, renders_dir: str,
                partial_dir: str, integrator: str = STUDY_INTEGRATOR) -> str:
    """Render ``spec`` with ``engine`` into ``renders_dir`` (resuming finished passes kept in
    ``partial_dir``); the EXR's path."""
    if engine == "disort":
        return str(disort_render.render(spec, out=renders_dir))
    if engine == "perturbation":
        return str(perturbation_render.render(spec, spp=spp, passes=passes, seed=seed, out=renders_dir,
                                              partial_dir=partial_dir, threads=threads))
    return str(render(spec, spp=spp, passes=passes, seed=seed, out=renders_dir, partial_dir=partial_dir,
                      threads=threads, integrator=integrator))


def geometry_key(spec: SceneSpec) -> str:
    """The task key of a geometry pass: the digest its cache file is kept under."""
    return f"geometry-{spec.kind}-{geometry_digest(spec)}"


def geometry_task(spec: SceneSpec, cache_dir: str):
    """The per-pixel geometry of ``spec`` (cached in ``cache_dir``)."""
    return compute_geometry(spec, cache_dir=cache_dir)


def calibration_task(renders: dict, geometries: dict, method: str, seed: int, figures_dir: str, opts: dict) -> dict:
    """The calibration of the renders ``renders`` (label -> EXR path) with their geometry
    (label -> Geometry, None for probes): :func:`analysis.calibration.calibrate`'s result."""
    datasets = [cal.dataset_from_render(Path(path), key=label, geometry=geometries.get(label))
                for label, path in renders.items()]
    return cal.calibrate(datasets, method=method, seed=seed, figures_dir=Path(figures_dir), progress=_say, **opts)


def _say(message: str) -> None:
    print(f"  {message}", file=sys.stderr, flush=True)
