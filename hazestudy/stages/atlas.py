"""The failure atlas: where the cheap model holds and where it fails, binned by path
length, view elevation, azimuth from the sun, scattering angle and sun elevation; the
verdict map. Pixels come from a handful of designed images: every statistic knows which
image (render, duplicates dropped) and which source (study scene or sweep) a pixel is
from, pooled figures weight the sources equally, and a bin is decided over its images
(:func:`analysis.metrics.bin_decision`)."""

from __future__ import annotations

import numpy as np

from analysis import figures, metrics, perception

from hazestudy.scenes.params import PARAMS
from hazestudy.study.plan import EYE_DEPTH_PARAM
from .context import Context
from .parameters import SHOWN_ORDER, shown_for
from .pixels import ALL_CASES, CASES

#: Bins of the failure atlas: in-haze path length in mean free paths, and view elevation.
ATLAS_D_BINS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf])


ATLAS_PHI_BINS = np.array([-90.0, -45.0, -20.0, -5.0, 5.0, 20.0, 45.0, 90.0])


#: View azimuth from the sun [deg] and sun elevation [deg] bins.
ATLAS_AZ_BINS = np.array([0.0, 15.0, 45.0, 75.0, 105.0, 135.0, 165.0, 180.0001])


ATLAS_SUN_BINS = np.array([0.0, 7.5, 15.0, 30.0, 50.0, 70.0, 90.0001])


#: Scattering angle [deg] bins: the angle between the view direction and the sun's.
ATLAS_SCATTER_BINS = np.array([0.0, 10.0, 20.0, 30.0, 45.0, 60.0, 90.0, 120.0, 150.0, 180.0001])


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
    return [(c, sel) for c, _, sel in _bins(x, y, mask, bins, log)]


def _bins(x, y, mask, bins, log: bool):
    """(plotting position, (low, high) edges, pixel mask) of every bin with >= 3 finite ``y``."""
    out = []
    for a, b, c in zip(bins[:-1], bins[1:], bin_centres(bins, log)):
        sel = mask & (x >= a) & (x < b) & np.isfinite(y)
        if np.count_nonzero(sel) >= 3:
            out.append((float(c), (float(a), float(b)), sel))
    return out


def binned(x, y, mask, bins, log: bool, source=None, image=None, noise=None, threshold=None) -> dict:
    """Per bin of ``x`` (bins with < 3 pixels dropped): the median, 16/84 % and p90/p95 of
    ``y``, weighted by :func:`analysis.metrics.stratified_weights` (every source equal,
    every image within it equal) where ``source`` and ``image`` are given, else every
    pixel equal; the pixel and image counts; the weighted median of ``noise``; and with a
    ``threshold``, each bin's :func:`analysis.metrics.bin_decision`."""
    out = {"x": [], "edges": [], "median": [], "p16": [], "p84": [], "p90": [], "p95": [], "n": [], "images": []}
    if noise is not None:
        out["noise_median"] = []
    if threshold is not None:
        out["verdict"] = []
    for c, edges, sel in _bins(x, y, mask, bins, log):
        w = (metrics.stratified_weights(source[sel], image[sel]) if source is not None
             else np.ones(np.count_nonzero(sel)))
        med, p16, p84, p90, p95 = metrics.weighted_percentile(y[sel], w, [50, 16, 84, 90, 95]).tolist()
        for k, val in zip(("x", "edges", "median", "p16", "p84", "p90", "p95", "n"),
                          (c, list(edges), med, p16, p84, p90, p95, int(np.count_nonzero(sel)))):
            out[k].append(val)
        out["images"].append(len(set(image[sel].tolist())) if image is not None else None)
        if noise is not None:
            out["noise_median"].append(float(metrics.weighted_percentile(noise[sel], w, 50)[0]))
        if threshold is not None:
            out["verdict"].append(metrics.bin_decision(y[sel], noise[sel], image[sel], threshold, weights=w))
    return out


def unique_images(pixels: list[dict]) -> tuple[list[dict], dict]:
    """The atlas rows with every image counted once: rows whose render is the same (the
    same ``image`` key, the render's content digest, not its name: ``sweep/sun_azimuth/0``
    is ``scene/inside``) are kept once, the first one. Returns the rows and, per image,
    the job ids that share it."""
    seen, keep, jobs = set(), [], {}
    for r in pixels:
        jobs.setdefault(r["image"], [])
        if r["job"] not in jobs[r["image"]]:
            jobs[r["image"]].append(r["job"])
        if (r["method"], r["image"]) not in seen:
            seen.add((r["method"], r["image"]))
            keep.append(r)
    return keep, jobs


def _pool(rows: list[dict]) -> dict:
    """The rows' per-pixel arrays concatenated, with each pixel's image and source."""
    cat = lambda key, m=None: np.concatenate([(r[key][m] if m else r[key]).ravel() for r in rows])  # noqa: E731
    out = {k: cat(k) for k in ("d_over_mfp", "phi_deg", "azimuth_deg", "scatter_deg", "sun_elevation_deg", "de00",
                               "abs_rel", "case")}
    out["noise_de00"], out["noise_abs_rel"] = cat("noise", "de00"), cat("noise", "abs_rel")
    out["mask"] = cat("mask").astype(bool)
    # labels as integer codes (fast to compare), their names beside
    out["image_names"] = list(dict.fromkeys(r["image"] for r in rows))
    out["source_names"] = list(dict.fromkeys(r["source"] for r in rows))
    out["image"] = np.concatenate([np.full(r["de00"].size, out["image_names"].index(r["image"])) for r in rows])
    out["source"] = np.concatenate([np.full(r["de00"].size, out["source_names"].index(r["source"])) for r in rows])
    return out


def _decision_text() -> str:
    return (f"a bin holds where every one of its images (at least {metrics.MIN_IMAGES}, each with at least "
            f"{metrics.MIN_IMAGE_PIXELS} pixels in it) keeps its {metrics.DECIDE_PERCENTILE:g}th-percentile CIEDE2000 "
            f"at or below {HOLDS_DE00:g}, its pixels' errors moved up by {metrics.BIN_NOISE_Z:g} reference standard "
            f"errors; it fails where every image's percentile is above, moved down; else undecided")


def verdict_map(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Where the paper's method (with the shipped parameters) holds and fails over the two
    axes that matter most, in-haze path length and view elevation: each cell's decision
    over its images (:func:`analysis.metrics.bin_decision`)."""
    rows, _ = unique_images([p for p in pixels if p["method"] == "paper"])
    if not rows:
        return {}
    P = _pool(rows)
    x, y, e, nz, mask = P["d_over_mfp"], P["phi_deg"], P["de00"], P["noise_de00"], P["mask"]
    cells = []
    for i, (x0, x1) in enumerate(zip(ATLAS_D_BINS[:-1], ATLAS_D_BINS[1:])):
        for j, (y0, y1) in enumerate(zip(ATLAS_PHI_BINS[:-1], ATLAS_PHI_BINS[1:])):
            sel = mask & (x >= x0) & (x < x1) & (y >= y0) & (y < y1) & np.isfinite(e)
            if np.count_nonzero(sel) >= 3:
                w = metrics.stratified_weights(P["source"][sel], P["image"][sel])
                cells.append({"i": i, "j": j, **metrics.bin_decision(e[sel], nz[sel], P["image"][sel], HOLDS_DE00,
                                                                      weights=w)})
    result = {"x_edges": ATLAS_D_BINS.tolist(), "y_edges": ATLAS_PHI_BINS.tolist(), "cells": cells,
              "threshold": HOLDS_DE00, "quantile": metrics.DECIDE_PERCENTILE, "min_images": metrics.MIN_IMAGES}
    if cells:
        path = figures.verdict_map(out_fig / "glance_map.png", result, "in-haze path length d / lambda [1]",
                                   "view elevation phi [deg]")
        ctx.figures["glance_map"] = (
            path, f"Where the paper's approximation (8) with the shipped parameters holds: colour = the "
                  f"{metrics.DECIDE_PERCENTILE:g}th percentile of the CIEDE2000 of the Weber-Fechner display against "
                  f"the converged reference, per cell of in-haze path length and view elevation, over the study's "
                  f"images with every source (study scene, or one sweep) weighted equally and every image equally "
                  f"within its source (each render once); letters: H holds, F fails, ? undecided ({_decision_text()}); "
                  f"k = images, n = pixels.",
            "analysis.figures.verdict_map")
    return result


#: Atlas axes: per-pixel quantity, axis label, bins, log axis.
ATLAS_AXES = (
    ("d_over_mfp", "in-haze path length d / lambda", ATLAS_D_BINS, True),
    ("phi_deg", "view elevation phi [deg]", ATLAS_PHI_BINS, False),
    ("azimuth_deg", "view azimuth from the sun [deg] (0 toward, 90 across, 180 away)", ATLAS_AZ_BINS, False),
    ("scatter_deg", "scattering angle: view direction to the sun's direction [deg] (0 into the sun)",
     ATLAS_SCATTER_BINS, False),
    ("sun_elevation_deg", "sun elevation [deg]", ATLAS_SUN_BINS, False),
)

#: What each atlas axis really varies (the report states it beside the axis's table).
ATLAS_AXIS_NOTES = {
    "d_over_mfp": "the geometric length of the view ray inside the layer in mean free paths (the paper's d / lambda); "
                  "it mixes eye depth, view elevation and object distance, which the images vary together",
    "phi_deg": "the elevation of the view ray above the horizon; the sun enters only through the other axes",
    "azimuth_deg": "the horizontal angle between the view direction and the sun's azimuth only; it is not the "
                   "scattering angle: at sun elevation 30 deg a view at azimuth 0 is still 30 deg or more from the sun",
    "scatter_deg": "the angle between the view direction and the direction toward the sun, i.e. the angle sunlight "
                   "scattered once into the eye turns through (0: forward scattering into the sun's glare, 180: "
                   "backscatter); a camera whose field of view does not contain the sun never reaches 0, and "
                   "the range each source covers is listed",
    "sun_elevation_deg": "the sun's elevation of the image a pixel is from: it is constant per image, so this axis "
                         "has as many independent points as there are sun elevations among the images",
}


def _coverage(P: dict) -> dict:
    """Per atlas axis and source, the [min, max] of the axis over the source's haze pixels."""
    out = {}
    for quantity, *_ in ATLAS_AXES:
        out[quantity] = {}
        for code, src in enumerate(P["source_names"]):
            sel = P["mask"] & (P["source"] == code) & np.isfinite(P[quantity])
            if np.any(sel):
                out[quantity][src] = [float(np.min(P[quantity][sel])), float(np.max(P[quantity][sel]))]
    return out


def pixel_atlas(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Error against each atlas axis, per case and method, over the study's scenes and the
    sun-position sweeps (each render once), every statistic weighted so that each source
    (study scene, or sweep) counts equally and each image equally within it, with the
    references' own noise (one standard error, same units) and, for CIEDE2000, each bin's
    decision over its images (:func:`analysis.metrics.bin_decision` at HOLDS_DE00)."""
    rows_all, image_jobs = unique_images(pixels)
    pools = {m: _pool([p for p in rows_all if p["method"] == m]) for m in dict.fromkeys(p["method"] for p in rows_all)}
    result = {}
    for quantity, xlabel, bins, logx in ATLAS_AXES:
        for metric, ylabel in (("de00", "CIEDE2000"), ("abs_rel", "|relative error|")):
            series, table = {}, {}
            for method, P in pools.items():
                x, y, noise = P[quantity], P[metric], P[f"noise_{metric}"]
                for case in CASES + (ALL_CASES,):
                    mask = P["mask"] if case == ALL_CASES else P["mask"] & (P["case"] == case)
                    b = binned(x, y, mask, bins, logx, P["source"], P["image"], noise,
                               HOLDS_DE00 if metric == "de00" else None)
                    if b["x"]:
                        table[f"{case} | {method}"] = b
                        # the paper's method per case and pooled (the curve the verdicts decide on),
                        # every other method over all cases
                        if method == "paper" or case == ALL_CASES:
                            series[f"{case} | {method}"] = (b["x"], b["median"], b["p16"], b["p84"])
                if method == "paper":
                    nb = binned(x, noise, P["mask"], bins, logx, P["source"], P["image"])
                    if nb["x"] and max(nb["median"]) > 0:
                        series["reference noise, 1 s.e. (all cases)"] = (nb["x"], nb["median"], nb["median"],
                                                                         nb["median"])
            name = f"atlas_{metric}_vs_{quantity}"
            if series:
                path = figures.binned_error(out_fig / f"{name}.png", f"{ylabel} against {xlabel}", xlabel, series,
                                            thresholds=(perception.JND_DE00, HOLDS_DE00) if metric == "de00" else (0.05,),
                                            ylabel=ylabel, logx=logx, logy=True)
                ctx.figures[name] = (path, f"Failure atlas: {ylabel} against {xlabel} (pixels whose path enters the "
                                           f"haze, on the converged references of the study's scenes and sun sweeps (discrete ordinates; "
                                           f"the scenes inside and above_down on their 3-D references, section 1c), "
                                           f"each render once; every source, a study scene or one sweep, weighted "
                                           f"equally and every image equally within its source, so the sun sweeps "
                                           f"of one scene count as one source; line: weighted median, band: "
                                           f"16-84 %, log scale; dashed: 1 and {HOLDS_DE00:g} CIEDE2000 or 5 % "
                                           f"relative error)", "analysis.figures.binned_error")
            result[name] = table
    paper, _ = unique_images([p for p in pixels if p["method"] == "paper"])
    result["images"] = {"count": len(image_jobs), "jobs_by_image": image_jobs,
                        "duplicates_dropped": {im: js[1:] for im, js in image_jobs.items() if len(js) > 1},
                        "sources": sorted({p["source"] for p in paper}),
                        "coverage": _coverage(_pool(paper)) if paper else {},
                        "axis_notes": ATLAS_AXIS_NOTES,
                        "rule": {"threshold": HOLDS_DE00, "quantile": metrics.DECIDE_PERCENTILE,
                                 "min_images": metrics.MIN_IMAGES, "min_image_pixels": metrics.MIN_IMAGE_PIXELS,
                                 "noise_z": metrics.BIN_NOISE_Z, "text": _decision_text()}}
    return result


#: The eye's regimes of :func:`atlas_overall` (the cases of :data:`CASES` whose eye is there).
EYE_REGIMES = {"inside": tuple(c for c in CASES if c.startswith("eye in")),
               "above": tuple(c for c in CASES if c.startswith("eye above"))}


def atlas_overall(pixels: list[dict]) -> dict:
    """Per method, the CIEDE2000 over every atlas pixel (haze pixels of the study's scenes
    and the sun sweeps, each render once, all cases pooled): median, p90 and p95 with
    every source weighted equally and every image equally within it (``weighting``), the
    same unweighted, and the pixel, image and source counts; ``regimes``: the same over the
    pixels of each eye regime of :data:`EYE_REGIMES` (weighted alike within it)."""
    out = {}
    rows_all, _ = unique_images(pixels)
    for method in dict.fromkeys(p["method"] for p in rows_all):
        P = _pool([p for p in rows_all if p["method"] == method])
        sel = P["mask"] & np.isfinite(P["de00"])
        out[method] = _overall(P, sel)
        if out[method]["pixels"]:
            out[method]["regimes"] = {r: _overall(P, sel & np.isin(P["case"], cases))
                                      for r, cases in EYE_REGIMES.items()}
    return out


def _overall(P: dict, sel: np.ndarray) -> dict:
    e = P["de00"][sel]
    if not e.size:
        return {"median": None, "p90": None, "p95": None, "pixels": 0}
    w = metrics.stratified_weights(P["source"][sel], P["image"][sel])
    med, p90, p95 = metrics.weighted_percentile(e, w, [50, 90, 95]).tolist()
    return {"median": med, "p90": p90, "p95": p95, "pixels": int(e.size),
            "images": len(set(P["image"][sel].tolist())), "sources": len(set(P["source"][sel].tolist())),
            "unweighted": {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)),
                           "p95": float(np.percentile(e, 95))},
            "weighting": "every source (study scene, or one sweep) equally, every image equally within "
                         "its source, every pixel equally within its image"}


def axis_label(param: str) -> str:
    """A map or sweep parameter with its unit: the scene layer's (``h [m]``), or the
    study's eye depth below the layer top in mean free paths."""
    if param == EYE_DEPTH_PARAM:
        return "eye depth below the layer top (h - eye_z) / lambda [1]"
    unit = PARAMS[param].unit if param in PARAMS else ""
    return f"{param} [{unit or '1'}]"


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
                                 "de00_p90": s["haze"]["de00"]["p90"], "rel_median": s["haze"]["rel"]["median"], "model_error_fraction":
                                 s["haze"]["attribution"]["model error"]})
        result[name] = {"param": sw["param"], "base": sw["base"], "set": sw.get("set") or {}, "rows": rows}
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
        label = "layer optical thickness h / lambda [1]" if name == "optical_thickness" else axis_label(sw["param"])
        path = figures.binned_error(out_fig / f"sweep_{name}.png", f"median CIEDE2000 of haze pixels vs {label}",
                                    label, series, ylabel="median CIEDE2000",
                                    logx=name == "optical_thickness", categories=categories, logy=True)
        fixed = "".join(f", {k} = {v}" for k, v in (sw.get("set") or {}).items())
        ctx.figures[f"sweep_{name}"] = (path, f"Sweep {name}: median CIEDE2000 over pixels whose path enters the "
                                              f"haze (base scene {sw['base']}{fixed}; {label} varied)",
                                        "analysis.figures.binned_error")
    return result


#: The atlas's threshold: a bin holds where every one of its images keeps its
#: DECIDE_PERCENTILE CIEDE2000 at or below this (metrics.bin_decision).
HOLDS_DE00 = 2.0 * perception.JND_DE00
