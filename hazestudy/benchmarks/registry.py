"""The benchmarks, looked up by name: :data:`BENCHMARKS` (name -> (function, help)).

Each function takes the parsed arguments of ``hazestudy bench`` and returns a JSON-able
dict of its figures (also printed as it goes).
"""

from __future__ import annotations

from hazestudy.benchmarks.calibration import bench_entry
from hazestudy.benchmarks.disort import bench_disort
from hazestudy.benchmarks.field import bench_field
from hazestudy.benchmarks.integrator import bench_integrator
from hazestudy.benchmarks.medium import bench_medium
from hazestudy.benchmarks.model import BENCH_GEOMETRY_PX, bench_model
from hazestudy.benchmarks.perturbation import bench_perturbation
from hazestudy.benchmarks.shader import bench_shader
from hazestudy.scenes import resolve


def _bench_model(args) -> dict:
    width = str(getattr(args, "geometry_px", None) or BENCH_GEOMETRY_PX)
    return bench_model(args, geometry_spec=resolve("inside", {"width": width, "height": width}))


def _bench_integrator(args) -> dict:
    return bench_integrator(args)


def _bench_calibrate(args) -> dict:
    return bench_entry(args)


def _bench_disort(args) -> dict:
    return bench_disort(args)


def _bench_shader(args) -> dict:
    return bench_shader(args)


BENCHMARKS = {
    "medium": (bench_medium, "haze plugin vs Mitsuba's grid medium: throughput, equal-noise speed-up, cost vs tau"),
    "model": (_bench_model, "model evaluation throughput per method (10M px) vs a copy; geometry pass 512x512"),
    "calibrate": (_bench_calibrate, "calibration: log-prob evals/s and wall time of the default problem"),
    "disort": (_bench_disort, "discrete-ordinates image seconds (128, 512 px) vs path tracing to 1 % median s.e."),
    "shader": (_bench_shader, "exported GLSL shaders: px/s on the headless GL (llvmpipe) at 1024^2 vs paper, vs numpy"),
    "field": (bench_field, "haze integrator on a patchy density field: coarse bound grid vs one global bound"),
    "perturbation": (bench_perturbation, "perturbation engine (L0 + dL) vs haze integrator on patchy haze: efficiency, "
                                         "time to 1 % noise at 128 px"),
    "integrator": (_bench_integrator, "haze integrator vs volpath + hazeslab / homogeneous: efficiency 1/(var x time)"),
}
