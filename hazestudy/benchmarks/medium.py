"""``hazestudy bench medium``: the haze plugin against Mitsuba's grid medium (throughput,
equal-noise speed-up, cost against optical thickness)."""

from __future__ import annotations

import resource
import statistics
import time

import numpy as np

from analysis import constants as C
from hazestudy.checks import slabscenes as S
from hazestudy.infra.mitsuba_env import mitsuba

#: Medium benchmark defaults: the study's layer scaled down to a quick image.
BENCH_WIDTH_PX = 48
BENCH_SPP = 16
BENCH_PASSES = 4
BENCH_REPEATS = 3
#: Layer for the throughput comparison: exponential, h = 100 m, lambda = 10 m at the ground.
BENCH_LAYER = dict(bottom=0.0, top=C.LAYER_TOP_M, extent=500.0, profile="exponential",
                   scale_height=C.SCALE_HEIGHT_M)
#: z-cells of the grid medium: linear-interpolation error (dz/H)^2/8 ~ 2e-6 at H = 50 m.
BENCH_GRID_NZ = 512
#: Optical thicknesses of the cost-growth sweep [1].
BENCH_TAUS = (1.0, 3.0, 10.0, 30.0, 100.0)


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _timed_passes(mi, scene, passes, spp, base_seed):
    """Render ``passes`` independent images; return (per-pass times, stack of images)."""
    imgs, times = [], []
    for k in range(passes):
        # Process CPU time (all Dr.Jit worker threads): robust to other jobs on shared cores.
        t0 = time.process_time()
        img = mi.render(scene, seed=base_seed + k, spp=spp)
        arr = np.asarray(img, dtype=np.float64)  # forces evaluation inside the timing
        times.append(time.process_time() - t0)
        imgs.append(arr)
    return times, np.stack(imgs)


def _medium_variants(S, sigma, albedo, g, layer, nz):
    slab = {k: layer[k] for k in ("bottom", "top", "extent", "profile", "scale_height")}
    grid, _ = S.grid_medium(sigma, albedo, g, layer["bottom"], layer["top"], layer["extent"], layer["profile"],
                            nz=nz, scale_height=layer["scale_height"])
    return {
        "plugin": S.haze_medium(sigma, albedo, g, **slab),
        "plugin_global_majorant": S.haze_medium(sigma, albedo, g, majorant="global", **slab),
        "grid": grid,
    }


def bench_medium(args) -> dict:
    """Plugin vs ``heterogeneous`` + ``gridvolume``: throughput, noise, cost vs thickness, memory.

    Times are process CPU seconds (all render threads together), so paths/s are per
    CPU-second; medians over repeats. Variance ratios are medians over pixels of the
    per-pixel single-pass variances; the equal-noise speed-up is time ratio x variance
    ratio (efficiency 1/(variance x time)).
    """
    mi = mitsuba()

    w, spp, passes, repeats = args.width, args.spp, args.passes, args.repeats
    out = {"width_px": w, "spp": spp, "passes": passes, "repeats": repeats, "rr_depth": C.RR_DEPTH,
           "peak_rss_mib_start": _peak_rss_mib()}
    sigma, albedo, g = 1.0 / C.MEAN_FREE_PATH_M, C.ALBEDO, C.HG_G
    box = {k: BENCH_LAYER[k] for k in ("bottom", "top", "extent", "profile")}
    cameras = {
        "eye_above": dict(eye=(0.0, 0.0, C.EYE_ABOVE_Z_M), target=(0.0, 200.0, 0.0)),
        "eye_inside": dict(eye=(0.0, 0.0, C.EYE_INSIDE_Z_M), target=(0.0, 100.0, C.EYE_INSIDE_Z_M)),
    }
    print(f"medium: exponential layer h={BENCH_LAYER['top']:g} m, H={BENCH_LAYER['scale_height']:g} m, "
          f"lambda={C.MEAN_FREE_PATH_M:g} m at ground, albedo {albedo}, g {g}; {w}x{w} px, {spp} spp, "
          f"{passes} passes x {repeats} repeats, grid nz={BENCH_GRID_NZ}")
    out["throughput"] = {}
    for cam_name, cam in cameras.items():
        res = {}
        for name, med in _medium_variants(S, sigma, albedo, g, BENCH_LAYER, BENCH_GRID_NZ).items():
            rss0 = _peak_rss_mib()
            scene = mi.load_dict(S.haze_view_scene(med, box, spp, width=w, height=w, **cam))
            t0 = time.perf_counter()
            mi.render(scene, seed=10_000, spp=spp)  # JIT compilation, not timed
            compile_s = time.perf_counter() - t0
            rep_times, stacks = [], []
            for r in range(repeats):
                times, stack = _timed_passes(mi, scene, passes, spp, base_seed=1000 * (r + 1))
                rep_times.append(statistics.median(times))
                stacks.append(stack)
            stack = np.concatenate(stacks)[..., 0]
            t = statistics.median(rep_times)
            var = stack.var(0, ddof=1)  # per-pixel variance of one pass
            res[name] = {"median_pass_s": t, "paths_per_s": w * w * spp / t, "compile_s": compile_s,
                         "mean": float(stack.mean()), "var": var, "peak_rss_mib": _peak_rss_mib(),
                         "rss_growth_mib": _peak_rss_mib() - rss0}
            del scene
        ref = res["grid"]
        noisy = ref["var"] > 0
        for name, r in res.items():
            r["time_ratio_vs_grid"] = ref["median_pass_s"] / r["median_pass_s"]
            r["variance_ratio_vs_grid"] = float(np.median(ref["var"][noisy] / np.maximum(r["var"][noisy], 1e-30)))
            # Efficiency 1/(variance x time): speed-up at equal noise.
            r["equal_noise_speedup_vs_grid"] = r["time_ratio_vs_grid"] * r["variance_ratio_vs_grid"]
            r.pop("var")
            print(f"  {cam_name:10s} {name:24s} {r['paths_per_s']:10.0f} paths/CPU-s  pass {r['median_pass_s']:.3f} CPU-s  "
                  f"x{r['time_ratio_vs_grid']:.2f} time, x{r['variance_ratio_vs_grid']:.2f} 1/var, "
                  f"x{r['equal_noise_speedup_vs_grid']:.2f} at equal noise (vs grid); mean {r['mean']:.4f}; "
                  f"peak RSS {r['peak_rss_mib']:.0f} MiB")
        out["throughput"][cam_name] = res

    out["cost_vs_thickness"] = _cost_vs_thickness(mi, args.taus, max(8, w // 2), spp, repeats, g)
    out["peak_rss_mib_end"] = _peak_rss_mib()
    print(f"  peak RSS of the process: {out['peak_rss_mib_end']:.0f} MiB")
    return out


def _cost_vs_thickness(mi, taus_in, cw: int, spp: int, repeats: int, g: float) -> dict:
    """CPU seconds per path of the plugin against the layer's optical thickness, and the
    power law fitted to it (uniform layer 10 m thick, eye 5 m above it)."""
    taus, costs = [], []
    top = 10.0
    layer = dict(bottom=0.0, top=top, extent=200.0, profile="uniform")
    for tau in taus_in:
        med = S.haze_medium(tau / top, C.ALBEDO, g, **layer)
        scene = mi.load_dict(S.haze_view_scene(med, layer, spp, width=cw, height=cw, eye=(0.0, 0.0, top + 5.0),
                                               target=(0.0, 20.0, 0.0)))
        mi.render(scene, seed=1, spp=spp)
        times, _ = _timed_passes(mi, scene, repeats, spp, base_seed=50)
        t = statistics.median(times)
        taus.append(tau)
        costs.append(t / (cw * cw * spp))
        print(f"  optical thickness {tau:6.1f}: {1e6 * costs[-1]:8.3f} CPU-us/path ({cw * cw * spp / t:10.0f} paths/CPU-s)")
    slope = float(np.polyfit(np.log(taus), np.log(costs), 1)[0]) if len(taus) > 1 else float("nan")
    print(f"  cost ~ tau^{slope:.2f} (least squares in log-log over tau = {', '.join(f'{t:g}' for t in taus)})")
    return {"taus": taus, "s_per_path": costs, "power_law_exponent": slope, "albedo": C.ALBEDO, "g": g,
            "profile": "uniform"}
