"""Benchmark ``model``: model evaluation throughput and the geometry pass.

Throughput: pixel evaluations per second of :func:`analysis.model.radiance` (and
``display``) per method on ``BENCH_MODEL_PIXELS`` pixels of a synthetic view from
inside the layer (half ground, half sky), in chunks, on one core (numpy's element-wise
ufuncs are single-threaded; CPU time of the process, not wall time). Each figure is also given as a ratio to a memory-bound
baseline: copying the same input arrays into fresh ones. Geometry: wall time of
:func:`hazestudy.engines.geometry.compute_geometry` on a ``BENCH_GEOMETRY_PX`` square image of
the ``inside`` scene (first call, with Mitsuba's kernel compilation, and a second,
uncached one). Run it as ``hazestudy bench model`` (with the geometry) or
``python -m hazestudy.benchmarks.model`` (throughput only).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from analysis import model as M
from analysis import constants as C

#: Pixels per method [1].
BENCH_MODEL_PIXELS = 10_000_000
#: Pixels per evaluation call (bounds the memory of intermediates) [1].
BENCH_MODEL_CHUNK = 1_000_000
#: Timed repeats (the median is reported) [1].
BENCH_MODEL_REPEATS = 3
#: Side of the square image for the geometry pass [px].
BENCH_GEOMETRY_PX = 512


def synthetic_geometry(n: int, seed: int = 0) -> M.Geometry:
    """``n`` pixels seen from ``EYE_INSIDE_Z_M``: elevations uniform in [-30, 30] deg,
    ground (albedo ``GROUND_ALBEDO``) below the horizon, sky above."""
    rng = np.random.default_rng(seed)
    s = np.sin(np.radians(rng.uniform(-30.0, 30.0, n)))
    sky = s >= 0
    z_e = C.EYE_INSIDE_Z_M
    with np.errstate(divide="ignore"):
        dist = np.where(sky, np.inf, z_e / -np.where(sky, -1.0, s))
    return M.Geometry(layer_top=C.LAYER_TOP_M, eye_z=z_e, sin_phi=s, distance=dist,
                      surface_z=np.where(sky, np.nan, 0.0), albedo=np.where(sky[:, None], 0.0, C.GROUND_ALBEDO),
                      sky=sky, sky_radiance=np.full(3, C.SKY_RADIANCE))


def _chunks(g: M.Geometry, size: int):
    for i in range(0, g.sin_phi.size, size):
        sl = slice(i, i + size)
        yield M.Geometry(layer_top=g.layer_top, eye_z=g.eye_z, sin_phi=g.sin_phi[sl], distance=g.distance[sl],
                         surface_z=g.surface_z[sl], albedo=g.albedo[sl], sky=g.sky[sl], sky_radiance=g.sky_radiance)


def _copy_inputs(chunk: M.Geometry):
    return [np.array(getattr(chunk, k), copy=True) for k in ("sin_phi", "distance", "surface_z", "albedo", "sky")]


def _time(fn, chunks, repeats):
    # CPU time of this (single-threaded) process: the machine's cores are shared
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        for c in chunks:
            fn(c)
        times.append(time.process_time() - t0)
    return statistics.median(times)


def bench_model_throughput(n: int = BENCH_MODEL_PIXELS, chunk: int = BENCH_MODEL_CHUNK,
                           repeats: int = BENCH_MODEL_REPEATS, seed: int = 0) -> dict:
    g = synthetic_geometry(n, seed)
    chunks = list(_chunks(g, chunk))
    params = M.physical_params()
    base = _time(_copy_inputs, chunks, repeats)
    out = {"pixels": n, "chunk": chunk, "repeats": repeats, "seed": seed, "copy_inputs_s": base,
           "copy_inputs_pixels_per_s": n / base, "methods": {}}
    print(f"model: {n} pixels ({chunk} per call, median of {repeats}); baseline copy of the inputs "
          f"{base:.3f} s = {n / base:.3g} px/s")
    for method in M.METHODS:
        res = {}
        for name, fn in (("radiance", M.radiance), ("display", M.display)):
            t = _time(lambda c, fn=fn: fn(c, params, method), chunks, repeats)
            res[name] = {"s": t, "pixels_per_s": n / t, "time_vs_copy": t / base}
            print(f"  {method:9s} {name:8s} {t:7.3f} s  {n / t:10.3g} px/s  {t / base:6.1f} x the copy")
        out["methods"][method] = res
    return out


def bench_geometry(spec) -> dict:
    """Geometry of the scene ``spec`` (a resolved scene, e.g. ``inside`` at
    :data:`BENCH_GEOMETRY_PX` square), traced twice without a cache."""
    from hazestudy.engines.geometry import compute_geometry

    width = int(spec.params["width"])
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        g = compute_geometry(spec, cache_dir=None)
        times.append(time.perf_counter() - t0)
    res = {"width_px": width, "height_px": width, "first_s": times[0], "second_s": times[1],
           "rays_per_pixel": 1 + 4, "mixed_pixels": int(np.count_nonzero(g.mixed)), "sky_pixels": int(g.sky.sum())}
    print(f"  geometry {width}x{width} (5 rays/px, scene load included): first {times[0]:.2f} s, "
          f"second {times[1]:.2f} s; {res['mixed_pixels']} mixed pixels")
    return res


def bench_model(args=None, geometry_spec=None) -> dict:
    """The ``model`` entry of :mod:`hazestudy.commands.bench`: throughput figures, and the geometry
    figures of ``geometry_spec`` when the caller (which knows the scenes) hands one in."""
    n = getattr(args, "pixels", None) or BENCH_MODEL_PIXELS
    repeats = getattr(args, "model_repeats", None) or BENCH_MODEL_REPEATS
    out = {"throughput": bench_model_throughput(n=n, repeats=repeats)}
    if geometry_spec is not None:
        out["geometry"] = bench_geometry(geometry_spec)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pixels", type=int, default=BENCH_MODEL_PIXELS)
    p.add_argument("--model-repeats", type=int, default=BENCH_MODEL_REPEATS)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    res = bench_model(args)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
