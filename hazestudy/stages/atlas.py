"""The failure atlas: where the cheap model holds and where it fails, binned by path
length, view elevation, azimuth from the sun and sun elevation; the verdict map."""

from __future__ import annotations

import numpy as np

from analysis import figures, metrics, perception

from .context import Context
from .parameters import SHOWN_ORDER, shown_for
from .pixels import ALL_CASES, CASES

#: Bins of the failure atlas: in-haze path length in mean free paths, and view elevation.
ATLAS_D_BINS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf])


ATLAS_PHI_BINS = np.array([-90.0, -45.0, -20.0, -5.0, 5.0, 20.0, 45.0, 90.0])


#: View azimuth from the sun [deg] and sun elevation [deg] bins.
ATLAS_AZ_BINS = np.array([0.0, 15.0, 45.0, 75.0, 105.0, 135.0, 165.0, 180.0001])


ATLAS_SUN_BINS = np.array([0.0, 7.5, 15.0, 30.0, 50.0, 70.0, 90.0001])


def bin_centres(bins: np.ndarray, log: bool) -> np.ndarray:
    """Plotting positions of bins: geometric means (log) or midpoints; open ends extended."""
    a, b = bins[:-1], bins[1:]
    if not log:
        return 0.5 * (a + b)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.sqrt(a * b)
    return np.where(a <= 0, 0.5 * b, np.where(np.isfinite(b), c, 1.5 * a))


def bin_masks(x, y, mask, bins, log: bool = False) -> list[tuple[float, np.ndarray]]:
    """(plotting position, pixel mask) of every bin of ``x`` with at least 3 finite ``y``."""
    out = []
    for a, b, c in zip(bins[:-1], bins[1:], bin_centres(bins, log)):
        sel = mask & (x >= a) & (x < b) & np.isfinite(y)
        if np.count_nonzero(sel) >= 3:
            out.append((float(c), sel))
    return out


def binned(x, y, mask, bins, log: bool) -> dict:
    """Median and 16/84 percentiles of ``y`` in bins of ``x`` (bins with < 3 pixels dropped)."""
    out = {"x": [], "median": [], "p16": [], "p84": [], "n": []}
    for c, sel in bin_masks(x, y, mask, bins, log):
        v = y[sel]
        for k, val in zip(out, (c, *np.percentile(v, [50, 16, 84]).tolist(), int(v.size))):
            out[k].append(val)
    return out


def verdict_map(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Where the paper's method (with the shipped parameters) holds and fails over the two
    axes that matter most, in-haze path length and view elevation: each cell's verdict
    (:func:`analysis.metrics.bin_verdict`) and its debiased median CIEDE2000."""
    rows = [p for p in pixels if p["method"] == "paper"]
    if not rows:
        return {}
    cat = lambda key, m=None: np.concatenate([(r[key][m] if m else r[key]).ravel() for r in rows])  # noqa: E731
    x, y, e, nz, mask = (cat("d_over_mfp"), cat("phi_deg"), cat("de00"), cat("noise", "de00"),
                         cat("mask").astype(bool))
    rng = np.random.default_rng(ctx.study.seed)
    cells = []
    for i, (x0, x1) in enumerate(zip(ATLAS_D_BINS[:-1], ATLAS_D_BINS[1:])):
        for j, (y0, y1) in enumerate(zip(ATLAS_PHI_BINS[:-1], ATLAS_PHI_BINS[1:])):
            sel = mask & (x >= x0) & (x < x1) & (y >= y0) & (y < y1) & np.isfinite(e)
            if np.count_nonzero(sel) >= 3:
                cells.append({"i": i, "j": j, **metrics.bin_verdict(e[sel], nz[sel], HOLDS_DE00, rng)})
    result = {"x_edges": ATLAS_D_BINS.tolist(), "y_edges": ATLAS_PHI_BINS.tolist(), "cells": cells,
              "threshold": HOLDS_DE00}
    if cells:
        path = figures.verdict_map(out_fig / "glance_map.png", result, "in-haze path length d / lambda",
                                   "view elevation phi [deg]")
        ctx.figures["glance_map"] = (
            path, f"Where the paper's approximation (8) with the shipped parameters holds: colour = median CIEDE2000 "
                  f"of the Weber-Fechner display against the converged reference (noise removed in quadrature), per "
                  f"cell of in-haze path length and view elevation, pixels pooled over the study's scenes; letters: H "
                  f"holds ({100 * (1 - metrics.BIN_ALPHA):g} % interval <= {HOLDS_DE00:g}), F fails (interval above), ? undecided; n = pixels.",
            "analysis.figures.verdict_map")
    return result


#: Atlas axes: per-pixel quantity, axis label, bins, log axis.
ATLAS_AXES = (
    ("d_over_mfp", "in-haze path length d / lambda", ATLAS_D_BINS, True),
    ("phi_deg", "view elevation phi [deg]", ATLAS_PHI_BINS, False),
    ("azimuth_deg", "view azimuth from the sun [deg] (0 toward, 90 across, 180 away)", ATLAS_AZ_BINS, False),
    ("sun_elevation_deg", "sun elevation [deg]", ATLAS_SUN_BINS, False),
)


def pixel_atlas(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Error against each atlas axis, per case and method, pooled over the study's scenes
    (and the sun-position sweeps), with the references' own noise (one standard error,
    same units) and, for CIEDE2000, each bin's verdict (:func:`analysis.metrics.bin_verdict`
    at threshold HOLDS_DE00)."""
    def cat(rows, key, metric=None):
        return np.concatenate([(r[key][metric] if metric else r[key]).ravel() for r in rows])

    rng = np.random.default_rng(ctx.study.seed)
    result = {}
    for quantity, xlabel, bins, logx in ATLAS_AXES:
        for metric, ylabel in (("de00", "CIEDE2000"), ("abs_rel", "|relative error|")):
            series, table = {}, {}
            for method in dict.fromkeys(p["method"] for p in pixels):
                rows = [p for p in pixels if p["method"] == method]
                x, y, noise = cat(rows, quantity), cat(rows, metric), cat(rows, "noise", metric)
                for case in CASES + (ALL_CASES,):
                    mask = cat(rows, "mask").astype(bool)
                    if case != ALL_CASES:
                        mask &= cat(rows, "case") == case
                    b = binned(x, y, mask, bins, logx)
                    if b["x"]:
                        b["noise_median"] = binned(x, noise, mask, bins, logx)["median"]
                        if metric == "de00":
                            b["verdict"] = [metrics.bin_verdict(y[sel], noise[sel], HOLDS_DE00, rng)
                                            for _, sel in bin_masks(x, y, mask, bins)]
                        table[f"{case} | {method}"] = b
                        # the paper's method per case, every other method over all cases
                        if (method == "paper") != (case == ALL_CASES):
                            series[f"{case} | {method}"] = (b["x"], b["median"], b["p16"], b["p84"])
                if method == "paper":
                    nb = binned(x, noise, cat(rows, "mask").astype(bool), bins, logx)
                    if nb["x"] and max(nb["median"]) > 0:
                        series["reference noise, 1 s.e. (all cases)"] = (nb["x"], nb["median"], nb["median"],
                                                                         nb["median"])
            name = f"atlas_{metric}_vs_{quantity}"
            if series:
                path = figures.binned_error(out_fig / f"{name}.png", f"{ylabel} against {xlabel}", xlabel, series,
                                            thresholds=(perception.JND_DE00, HOLDS_DE00) if metric == "de00" else (0.05,),
                                            ylabel=ylabel, logx=logx, logy=True)
                ctx.figures[name] = (path, f"Failure atlas: {ylabel} against {xlabel} (pixels whose path enters the "
                                           f"haze, pooled over the study's scenes on their converged references; "
                                           f"line: median, band: 16-84 %, log scale; dashed: 1 and "
                                           f"{HOLDS_DE00:g} CIEDE2000 or 5 % relative error)",
                                     "analysis.figures.binned_error")
            result[name] = table
    return result


def atlas_overall(pixels: list[dict]) -> dict:
    """Per method, the CIEDE2000 over every atlas pixel (haze pixels of the study's scenes
    and the sun sweeps, all cases pooled): median, 90th percentile and pixel count."""
    out = {}
    for method in dict.fromkeys(p["method"] for p in pixels):
        rows = [p for p in pixels if p["method"] == method]
        e = np.concatenate([r["de00"][r["mask"].astype(bool)].ravel() for r in rows])
        e = e[np.isfinite(e)]
        out[method] = {"median": float(np.median(e)) if e.size else None,
                       "p90": float(np.percentile(e, 90)) if e.size else None, "pixels": int(e.size)}
    return out


def sweep_atlas(ctx: Context, out_fig) -> dict:
    """Median error over haze pixels against each swept parameter."""
    ev = ctx.numbers["evaluation"]
    result = {}
    for name, sw in ctx.study.sweeps.items():
        jobs = [j for j in ctx.study.jobs if j.sweep == name and j.id in ev]
        if not jobs:
            continue
        rows = []
        for j in jobs:
            e = ev[j.id]
            x = j.value
            if name == "optical_thickness":
                x = float(j.value) / float(np.mean(e["physical"]["mfp"]))
            for method, r in e["methods"].items():
                for which, s in r.items():
                    rows.append({"x": x, "method": method, "params": which, "de00_median": s["haze"]["de00"]["median"],
                                 "rel_median": s["haze"]["rel"]["median"], "model_error_fraction":
                                 s["haze"]["attribution"]["model error"]})
        result[name] = {"param": sw["param"], "rows": rows}
        numeric = all(isinstance(r["x"], (int, float)) for r in rows)
        categories = None
        if not numeric:  # e.g. the density profile: categories at positions 0, 1, ...
            categories = list(dict.fromkeys(str(r["x"]) for r in rows))
            rows = [{**r, "x": categories.index(str(r["x"]))} for r in rows]
        series = {}
        # every method with the shipped (joint) parameters, and the paper's own physical guess
        shown = next((w for w in SHOWN_ORDER if any(r["params"] == w for r in rows)), "physical")
        curves = [(m, shown_for(m, shown)) for m in dict.fromkeys(r["method"] for r in rows)] + [("paper", "physical")]
        for method, which in dict.fromkeys(curves):
            pts = sorted((r["x"], r["de00_median"]) for r in rows if r["method"] == method and r["params"] == which)
            if pts:
                xs, ys = zip(*pts)
                series[f"{method} ({which})"] = (list(xs), list(ys), list(ys), list(ys))
        label = "layer optical thickness h / lambda" if name == "optical_thickness" else sw["param"]
        path = figures.binned_error(out_fig / f"sweep_{name}.png", f"median CIEDE2000 of haze pixels vs {label}",
                                    label, series, ylabel="median CIEDE2000",
                                    logx=name == "optical_thickness", categories=categories, logy=True)
        ctx.figures[f"sweep_{name}"] = (path, f"Sweep {name}: median CIEDE2000 over pixels whose path enters the "
                                              f"haze", "analysis.figures.binned_error")
    return result


#: The atlas's threshold: a bin holds where its (noise-debiased) median CIEDE2000 is
#: significantly at or below this, fails where significantly above (metrics.bin_verdict).
HOLDS_DE00 = 2.0 * perception.JND_DE00
