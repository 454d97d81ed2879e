"""``hazestudy bench field``: the ``haze`` integrator's tracking of a density field from a
file (:mod:`plugins.field_tracking`) on a coarse grid of the field's bounds, against one
global bound, on a patchy field with clear gaps.

The field: a periodic Gaussian random field ``g`` (white noise smoothed by a Gaussian of
:data:`CORRELATION_VOXELS`, unit variance), lognormal ``d = exp(s g - s^2/2)`` with
``s^2 = ln(1 + CV^2)`` (coefficient of variation :data:`CV` = 1), set to zero where ``g <
GAP_THRESHOLD`` (clear gaps, about 30 % of the volume), in a box of :data:`BOX` (the
mean free path at ``d = 1`` is :data:`MFP_M`). Per coarse cell size (``block`` voxels a
side; ``global`` is one cell, the field's maximum), from :data:`RAYS` random points in
the box in isotropic directions to the box's faces:

* free flights (delta tracking): tentative collisions and field lookups per real
  collision, and CPU seconds per flight;
* shadow rays (residual ratio tracking with the cell's middle as control, and its
  minimum for comparison): over :data:`SHADOW_RAYS` rays, each estimated :data:`REPEATS` times, the
  mean relative variance of one estimate, its lookups, CPU seconds, and the efficiency
  ``1 / (relative variance x seconds)``.

Times are process CPU seconds of the evaluated kernel (its compilation excluded by a first
run), on this machine's shared cores: compare the rows of one run, not across runs.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

#: The field's voxels (nz, ny, nx), correlation length [voxels], coefficient of variation,
#: gap threshold on the Gaussian field [sd], seed.
FIELD_SHAPE, CORRELATION_VOXELS, CV, GAP_THRESHOLD, FIELD_SEED = (32, 64, 64), 3.0, 1.0, -0.5, 1
#: The box: half-width, height [m]; mean free path at d = 1 [m] (uniform profile).
BOX, MFP_M = (200.0, 100.0), 10.0
#: Free-flight rays, shadow rays x repeats, ray seed.
RAYS, SHADOW_RAYS, REPEATS, RAY_SEED = 2**16, 64, 1024, 3
#: Coarse cell sizes compared [voxels]; 0 stands for one global cell.
BLOCKS = (1, 2, 4, 8, 16, 0)


def patchy_field(shape=FIELD_SHAPE, seed=FIELD_SEED) -> np.ndarray:
    """The benchmark's lognormal field with clear gaps (module docstring), float32."""
    rng = np.random.default_rng(seed)
    g = ndimage.gaussian_filter(rng.normal(size=shape), CORRELATION_VOXELS, mode="wrap")
    g /= g.std()
    s2 = np.log(1.0 + CV**2)
    d = np.exp(np.sqrt(s2) * g - 0.5 * s2)
    return np.where(g < GAP_THRESHOLD, 0.0, d).astype(np.float32)


def _rays(mi, n, rng):
    e, h = BOX
    o = np.stack([rng.uniform(-e, e, n), rng.uniform(-e, e, n), rng.uniform(0.0, h, n)])
    d = rng.normal(size=(3, n))
    d /= np.linalg.norm(d, axis=0)
    f = lambda a: mi.Float(a.astype(np.float32))
    return mi.Ray3f(mi.Point3f(*map(f, o)), mi.Vector3f(*map(f, d)))


def _timed(dr, fn):
    """``fn()`` evaluated twice (the first compiles); the second's outputs and CPU seconds."""
    dr.eval(*fn())
    t0 = time.process_time()
    out = fn()
    dr.eval(*out)
    dr.sync_thread()
    return out, time.process_time() - t0


def _flights(mi, dr, tracker, ray, n):
    sampler = mi.load_dict({"type": "independent"})
    valid, t0, t1 = tracker.segment(ray, mi.Float(np.inf))

    def run():
        sampler.seed(RAY_SEED, n)
        return tracker.field.free_flight(sampler, ray, t0, t1, valid)

    (collided, _, tentative, lookups), seconds = _timed(dr, run)
    real = max(int(np.sum(np.array(collided))), 1)
    return {"tentative_per_real": float(np.sum(np.array(tentative))) / real,
            "lookups_per_real": float(np.sum(np.array(lookups))) / real,
            "collision_fraction": real / n, "us_per_flight": 1e6 * seconds / n}


def _shadows(mi, dr, tracker, ray, n):
    sampler = mi.load_dict({"type": "independent"})
    valid, t0, t1 = tracker.segment(ray, mi.Float(np.inf))

    def run():
        sampler.seed(RAY_SEED + 1, n)
        return tracker.field.transmittance(sampler, ray, t0, t1, valid)

    (tr, points), seconds = _timed(dr, run)
    tr = np.array(tr, dtype=np.float64).reshape(SHADOW_RAYS, REPEATS)
    mean = tr.mean(1)
    keep = mean > 0.0
    relvar = float(np.mean(tr[keep].var(1, ddof=1) / mean[keep] ** 2))
    per = seconds / n
    return {"relative_variance": relvar, "lookups_per_ray": float(np.mean(np.array(points))),
            "us_per_ray": 1e6 * per, "efficiency": 1.0 / (relvar * per), "mean_T": float(mean.mean())}


def bench_field(args) -> dict:
    """The figures of the module docstring, printed as a table; a JSON-able dict."""
    from hazestudy.infra.mitsuba_env import mitsuba
    from plugins import field_tracking
    from plugins.haze_tracking import SlabTracker

    mi = mitsuba()
    import drjit as dr  # noqa: PLC0415 - loaded by mitsuba()

    rng = np.random.default_rng(RAY_SEED)
    field = patchy_field()
    with tempfile.TemporaryDirectory(prefix="hazestudy-field-") as tmp:
        path = Path(tmp) / "field.npy"
        np.save(path, field)
        medium = mi.load_dict({"type": "hazeslab", "sigma_t": 1.0 / MFP_M, "albedo": 0.9, "extent": BOX[0],
                               "top": BOX[1], "density_file": str(path)})
    ray = _rays(mi, RAYS, rng)
    shadow = _rays(mi, SHADOW_RAYS, rng)
    shadow = mi.Ray3f(*(type(v)(*(dr.repeat(c, REPEATS) for c in v)) for v in (shadow.o, shadow.d)))
    gaps = float(np.mean(field == 0.0))
    print(f"bench field: {field.shape} voxels (z, y, x), mean {field.mean():.3f}, max {field.max():.2f}, "
          f"CV of the non-zero {field[field > 0].std() / field[field > 0].mean():.2f}, {gaps:.0%} clear; "
          f"box {2 * BOX[0]:g} x {2 * BOX[0]:g} x {BOX[1]:g} m, mfp {MFP_M:g} m at d = 1")
    rows = []
    for block in BLOCKS:
        b = block or max(field.shape)
        row = {"block": block or "global", "cells": list(medium.field.cells(b))}
        for control in field_tracking.CONTROLS:
            tracker = SlabTracker(mi, medium, block=b)
            tracker.field = field_tracking.FieldTracker(tracker, b, control=control)
            if control == field_tracking.CONTROLS[0]:
                row["flights"] = _flights(mi, dr, tracker, ray, RAYS)
            row[f"shadow_{control}"] = _shadows(mi, dr, tracker, shadow, SHADOW_RAYS * REPEATS)
        rows.append(row)
        fl, sd, sm = row["flights"], row["shadow_mid"], row["shadow_min"]
        print(f"  block {str(row['block']):>6}: flights {fl['tentative_per_real']:6.2f} tentative, "
              f"{fl['lookups_per_real']:6.2f} lookups per real collision, {fl['us_per_flight']:6.2f} us; "
              f"shadow (mid) relvar {sd['relative_variance']:.3g}, {sd['lookups_per_ray']:5.1f} lookups, "
              f"{sd['us_per_ray']:5.2f} us, efficiency {sd['efficiency']:.3g}; (min) relvar "
              f"{sm['relative_variance']:.3g}, efficiency {sm['efficiency']:.3g}")
    base = rows[-1]
    for row in rows:
        row["flight_speedup_vs_global"] = base["flights"]["us_per_flight"] / row["flights"]["us_per_flight"]
        # against the better control under one global bound (the minimum there)
        best = max(base["shadow_mid"]["efficiency"], base["shadow_min"]["efficiency"])
        row["shadow_efficiency_vs_global"] = row["shadow_mid"]["efficiency"] / best
    print("  vs one global bound: flights " + ", ".join(f"{r['block']}: {r['flight_speedup_vs_global']:.2f}x"
                                                      for r in rows)
          + "; shadow efficiency " + ", ".join(f"{r['block']}: {r['shadow_efficiency_vs_global']:.2f}x" for r in rows))
    return {"field": {"shape": list(field.shape), "mean": float(field.mean()), "max": float(field.max()),
                      "clear_fraction": gaps, "cv": CV, "box_m": list(BOX), "mfp_m": MFP_M},
            "rays": RAYS, "shadow_rays": SHADOW_RAYS, "repeats": REPEATS, "rows": rows}
