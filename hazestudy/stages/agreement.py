"""The path tracer against discrete ordinates, pixel by pixel: chi^2 of the z-scores, a
bias test and a named cause for every disagreement."""

from __future__ import annotations

import numpy as np
from scipy import stats

from analysis import figures, metrics, report as R
from plugins.haze_medium import optical_depth

from hazestudy.infra import paths
from hazestudy.engines.renderfile import load_passes
from .context import Context
from .pixels import exact_pixels, valid_pixels

#: The agreement test: chi^2/dof of the per-pixel z-scores, divided by its expectation
#: nu/(nu - 2) for z with a variance estimated from K passes (Student t, nu = K - 1), must
#: lie in this range over at least AGREE_MIN_PIXELS pixels.
AGREE_CHI2_RANGE = (0.8, 1.25)
AGREE_MIN_PIXELS = 256
#: A disagreement whose median z-score lies below this (the typical pixel low, a few far
#: high) is the signature of heavy-tailed path weights, and is named so [1].
HEAVY_TAIL_MEDIAN_Z = -0.3
#: A mean relative difference within this many standard errors of 0 shows no bias [1].
AGREE_BIAS_SE = 3.0


def _regime(params: dict, kind: str) -> dict:
    tau = float(np.mean(optical_depth(0.0, np.inf, 1.0 / np.asarray(params["mfp"], float), 0.0, params["h"],
                                      params["profile"], params["scale_height"], params["edge_width"])))
    az = abs((float(params["sun_azimuth"]) + 180.0) % 360.0 - 180.0)
    return {"tau": tau, "albedo": float(np.mean(params["albedo"])), "g": float(params["g"]),
            "sun_elevation": float(params["sun_elevation"]), "profile": params["profile"],
            "eye": "probe" if kind == "probe" else ("above" if params["eye_z"] > params["h"] else "inside"),
            "view": "toward" if az < 45 else "away" if az > 135 else "across"}


def agreement(ctx: Context) -> None:
    """Per pixel, the path tracer (mean, variance from its passes) against its pixel-aligned
    discrete-ordinates twin, on the pixels where the twin is exact (probe; rays ending on
    sky or ground; valid): chi^2/dof of the z-scores against its expectation, the mean
    relative difference, and on target panels the panel approximation's difference
    against the panel's size in mean free paths."""
    rows, panels = [], []
    for twin in ctx.study.twins():
        src = twin.twin_of
        if ctx.study.job(src).group == "stability":  # too few passes to test: the stability audit compares them
            continue
        if twin.id not in ctx.renders or src not in ctx.renders:
            continue
        layers, meta = ctx.read(src)
        det = np.nanmean(ctx.read(twin.id)[0][""], -1)
        passes = load_passes(layers)
        m = np.nanmean(layers[""], -1)
        var = metrics.channel_mean_variance(layers["var"], passes)
        K = len(passes) if passes is not None else int(meta.get("passes") or 2)
        if src in ctx.geometry:
            geom = ctx.geometry[src]
            ok = valid_pixels(layers[""], geom)
            exact = ok & exact_pixels(geom)
            panel = ok & ~exact
        else:  # the probe: every pixel
            exact, panel = np.isfinite(m), np.zeros(m.shape, bool)
        stat = pixel_statistics(m, det, var, exact, K)
        has_panels = ctx.specs.get(src) is not None and bool(ctx.specs[src].targets)
        rows.append({"case": src, "kind": twin.kind, **_regime(meta["params"], twin.kind), **stat,
                     "cause": cause(stat, has_panels, meta["params"]) if stat["verdict"] == "DISAGREE" else "",
                     "excluded_box": int(ctx.numbers.get("box_clipped_pixels", {}).get(src, 0))})
        spec = ctx.specs.get(src)
        panels += panel_rows(src, spec.targets if spec is not None else [], m, det, var, panel,
                             float(np.mean(meta["params"]["mfp"])))
    ctx.numbers["agreement"] = {"rows": rows, "panels": panels, "chi2_range": list(AGREE_CHI2_RANGE),
                                "min_pixels": AGREE_MIN_PIXELS}
    _figures(ctx, rows, panels)


def pixel_statistics(m, det, var, exact, passes: int) -> dict:
    """The agreement of a path-traced channel-mean image ``m`` (variance ``var`` of the
    mean, from ``passes`` passes) with the noise-free ``det`` on the ``exact`` pixels."""
    nu = passes - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (m - det) / np.sqrt(var)
        rel = (m - det) / det
    sel = exact & np.isfinite(z) & (var > 0)
    n = int(np.count_nonzero(sel))
    expect = nu / (nu - 2) if nu > 2 else float("nan")
    chi2 = float(np.mean(z[sel] ** 2)) / expect if n else float("nan")
    relsel = sel & np.isfinite(rel)
    bias = float(np.mean(rel[relsel])) if relsel.any() else float("nan")
    bias_se = float(np.std(rel[relsel], ddof=1) / np.sqrt(relsel.sum())) if relsel.sum() > 1 else float("nan")
    lo, hi = AGREE_CHI2_RANGE
    no_bias = bool(np.isfinite(bias_se) and abs(bias) <= AGREE_BIAS_SE * bias_se)
    verdict = ("too few passes" if not np.isfinite(chi2) else "too few pixels" if n < AGREE_MIN_PIXELS else
               "agree" if lo <= chi2 <= hi and no_bias else "DISAGREE")
    return {"pixels": n, "passes": passes, "chi2_dof": chi2,
            "median_z": float(np.median(z[sel])) if n else float("nan"),
            # median z^2 against its Student-t expectation: insensitive to a few extreme pixels
            "robust_chi2": float(np.median(z[sel] ** 2) / stats.f.median(1, nu)) if n and nu > 0 else float("nan"),
            "frac_z_gt_3": float(np.mean(np.abs(z[sel]) > 3)) if n else float("nan"),
            "mean_rel_diff": bias, "mean_rel_diff_se": bias_se, "no_bias": no_bias, "verdict": verdict}


def cause(stat: dict, has_panels: bool, params: dict) -> str:
    """The named cause of a disagreement, from its statistics (or "not explained")."""
    lo, hi = AGREE_CHI2_RANGE
    if has_panels:
        darker = stat["mean_rel_diff"] < 0
        return (f"likely the target panels (albedo {R.fmt(np.mean(params['target_albedo']))}, the ground's "
                f"{R.fmt(np.mean(params['ground_albedo']))}; black backs: Mitsuba's diffuse BSDF is one-sided) "
                f"{'absorb' if darker else 'reflect more'} light within the diffusion length 1/sigma_tr of them and "
                f"{'darken' if darker else 'brighten'} the field around them ({stat['mean_rel_diff']:+.2%}); the "
                f"plane-parallel solution has no panels (the control with panels of albedo 1 shows how much of it "
                f"is their front; a panel-free render of the same view has not been made)")
    if stat["median_z"] < HEAVY_TAIL_MEDIAN_Z:
        return (f"heavy-tailed path weights: the median pixel lies low (median z = {stat['median_z']:.2g}) while a "
                f"few lie far high, so the per-pass variance misses the rare large contributions; a "
                f"convergence, not a bias, question (more samples move it toward agreement)")
    if stat["no_bias"] and lo <= stat["robust_chi2"] <= hi:
        return (f"no bias (mean relative difference {stat['mean_rel_diff']:+.2%} ± {stat['mean_rel_diff_se']:.2%}) "
                f"and the typical pixel as expected (median z^2 / its expectation = {stat['robust_chi2']:.2f}): the "
                f"excess chi^2 comes from a few pixels whose variance, estimated from {stat['passes']} passes of "
                f"heavy-tailed path weights, is too small")
    return "not explained"


def panel_rows(case: str, targets: list, m, det, var, panel, mfp: float) -> list[dict]:
    """Path tracer minus plane-parallel on each target panel's pixels, against its width."""
    out = []
    for t in targets:
        x0, x1, y0, y1 = t["pixels"]
        blk = np.zeros(m.shape, bool)
        blk[y0:y1, x0:x1] = True
        blk &= panel
        if not blk.any():
            continue
        size = float(np.linalg.norm(np.subtract(t["corners"][1], t["corners"][0])))
        d = float(np.mean(m[blk] - det[blk]) / np.mean(det[blk]))
        se = float(np.sqrt(np.sum(var[blk])) / blk.sum() / np.mean(det[blk]))
        out.append({"case": case, "panel": [t["row"], t["column"]], "size_mfp": size / mfp,
                    "distance_mfp": t["distance_mfp"], "rel_diff": d, "rel_diff_se": se})
    return out


def _figures(ctx: Context, rows: list, panels: list) -> None:
    out_fig = paths.report_dir(ctx.out)
    if rows:
        path = figures.agreement(out_fig / "agreement.png", rows, AGREE_CHI2_RANGE)
        ctx.figures["agreement"] = (path, "Path tracer against discrete ordinates, per case: chi^2/dof of the "
                                          "per-pixel z-scores over the pixels where the discrete-ordinates image is "
                                          "exact, divided by its expectation nu/(nu-2) (grey band: accepted range), "
                                          "and the mean relative difference with its standard error.",
                                    "analysis.figures.agreement")
    if panels:
        path = figures.panel_approximation(out_fig / "panel_approximation.png", panels)
        ctx.figures["panel_approximation"] = (
            path, "The panel approximation: path tracer minus plane-parallel on target-panel pixels (relative to the "
                  "plane-parallel value, error bars one standard error) against the panel's width in mean free "
                  "paths; the plane-parallel value ignores the light the panel itself shadows and reflects.",
            "analysis.figures.panel_approximation")
