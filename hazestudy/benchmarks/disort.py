"""``hazestudy bench disort``: seconds per discrete-ordinates image against the path
tracer's time to reach 1 % median per-pixel relative standard error on the same scene.

The path tracer is measured at a small size (``--width`` px square, ``--passes`` x
``--spp``) and scaled: its cost grows with pixels x samples and its variance falls as
1 / samples, so ``t(1 %, N px) = t_measured * (N / n_measured) * (r_measured / 0.01)^2``
with ``r`` the median relative standard error of the channel mean. Wall-clock seconds
on this machine (both engines use its cores: Dr.Jit all of them, the solver one).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from analysis import metrics
from analysis.passes import mean_and_variance

from hazestudy.engines import disort as disort_render
from hazestudy.infra.mitsuba_env import mitsuba
from hazestudy.engines.renderfile import load_passes
from hazestudy.scenes import resolve

#: Image scenes of the benchmark.
BENCH_KINDS = ("inside", "inside_up", "above_down")
#: Sizes of the discrete-ordinates images [px per side].
BENCH_DISORT_SIZES = (128, 512)
#: Target median relative standard error of the path tracer [1].
TARGET_REL_SE = 0.01


def _disort_seconds(kind: str, size: int, repeats: int) -> float:
    spec = resolve(kind, {"width": size, "height": size})
    times = []
    for _ in range(repeats):
        disort_render._solve.cache_clear()
        t0 = time.perf_counter()
        disort_render.image(spec)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _mitsuba_to_target(mi, kind: str, width: int, spp: int, passes: int, seed: int = 0) -> dict:
    spec = resolve(kind, {"width": width, "height": width})
    scene = spec.load(spp=spp)
    imgs, t0 = [], time.perf_counter()
    for k in range(passes):
        imgs.append(np.array(mi.render(scene, seed=seed + k, spp=spp), dtype=np.float64)[..., :3])
    wall = time.perf_counter() - t0
    stack = np.stack(imgs)
    mean, var = mean_and_variance(stack)
    rel = metrics.relative_std(mean.mean(-1), metrics.channel_mean_variance(var, load_passes(
        {f"pass.{k}": im for k, im in enumerate(stack)})))
    r = float(np.nanmedian(rel[rel > 0]))
    return {"width": width, "spp": spp, "passes": passes, "wall_s": wall, "median_rel_se": r,
            "seconds_to_target_per_px": wall / width**2 * (r / TARGET_REL_SE) ** 2}


def bench_disort(args) -> dict:
    mi = mitsuba()
    out = {}
    print(f"discrete ordinates vs path tracing to {TARGET_REL_SE:.0%} median relative s.e. (wall seconds; "
          f"path tracer measured at {args.width}x{args.width}, {args.passes} x {args.spp} spp, scaled)")
    for kind in BENCH_KINDS:
        row = {"disort_s": {}, "mitsuba": _mitsuba_to_target(mi, kind, args.width, args.spp, args.passes)}
        for size in BENCH_DISORT_SIZES:
            row["disort_s"][size] = _disort_seconds(kind, size, args.repeats if size <= 128 else 1)
        per_px = row["mitsuba"]["seconds_to_target_per_px"]
        row["mitsuba_to_target_s"] = {size: per_px * size**2 for size in BENCH_DISORT_SIZES}
        row["ratio"] = {size: row["mitsuba_to_target_s"][size] / row["disort_s"][size] for size in BENCH_DISORT_SIZES}
        out[kind] = row
        for size in BENCH_DISORT_SIZES:
            print(f"  {kind:<11} {size}x{size}: disort {row['disort_s'][size]:7.2f} s; path tracer to 1 %: "
                  f"{row['mitsuba_to_target_s'][size]:9.0f} s (measured r = {row['mitsuba']['median_rel_se']:.3f} in "
                  f"{row['mitsuba']['wall_s']:.1f} s); ratio {row['ratio'][size]:.0f}x", flush=True)
    return out


__all__ = ["bench_disort"]
