"""The path tracer against discrete ordinates, pixel by pixel: chi^2 of the z-scores, a
bias test and a named cause for every disagreement."""

from __future__ import annotations

import numpy as np

from analysis.passes import mean_and_variance
from analysis import agreement as A, figures, metrics, report as R
from plugins.haze_medium import optical_depth

from hazestudy.infra import paths
from hazestudy.engines.renderfile import load_passes
from .context import Context
from .pixels import exact_pixels, valid_pixels

#: A disagreement whose median z-score lies below this (the typical pixel low, a few far
#: high) is the signature of heavy-tailed path weights, and is named so [1].
HEAVY_TAIL_MEDIAN_Z = -0.3


def _regime(params: dict, kind: str) -> dict:
    tau = float(np.mean(optical_depth(0.0, np.inf, 1.0 / np.asarray(params["mfp"], float), 0.0, params["h"],
                                      params["profile"], params["scale_height"], params["edge_width"])))
    az = abs((float(params["sun_azimuth"]) + 180.0) % 360.0 - 180.0)
    return {"tau": tau, "albedo": float(np.mean(params["albedo"])), "g": float(params["g"]),
            "sun_elevation": float(params["sun_elevation"]), "profile": params["profile"],
            "eye": "probe" if kind == "probe" else ("above" if params["eye_z"] > params["h"] else "inside"),
            "view": "toward" if az < 45 else "away" if az > 135 else "across"}


def _channel_mean(layers, meta):
    """Channel-mean image, its variance of the mean, the passes' channel means (K, H, W) and K."""
    passes = load_passes(layers)
    var = metrics.channel_mean_variance(layers["var"], passes)
    K = len(passes) if passes is not None else int(meta.get("passes") or 2)
    return np.nanmean(layers[""], -1), var, (None if passes is None else passes.mean(-1)), K


def agreement(ctx: Context) -> None:
    """Per pixel, the path tracer (mean, variance from its passes) against its pixel-aligned
    discrete-ordinates twin, on the pixels where the twin is exact (probe; rays ending on
    sky or ground; valid): chi^2/dof of the z-scores against its expectation, the mean
    relative difference, and on target panels the panel approximation's difference
    against the panel's size in mean free paths."""
    rows, panels = [], []
    effects, effect_maps = panel_effects(ctx)
    for twin in ctx.study.twins():
        src = twin.twin_of
        if ctx.study.job(src).group == "stability":  # too few passes to test: the stability audit compares them
            continue
        if twin.id not in ctx.renders or src not in ctx.renders:
            continue
        layers, meta = ctx.read(src)
        det = np.nanmean(ctx.read(twin.id)[0][""], -1)
        m, var, pass_means, K = _channel_mean(layers, meta)
        if src in ctx.geometry:
            geom = ctx.geometry[src]
            ok = valid_pixels(layers[""], geom)
            exact = ok & exact_pixels(geom)
            panel = ok & ~exact
        else:  # the probe: every pixel
            exact, panel = np.isfinite(m), np.zeros(m.shape, bool)
        stat = pixel_statistics(m, det, var, exact, K)
        stat["passes_test"] = pass_diagnostics(pass_means, det, exact)
        has_panels = ctx.specs.get(src) is not None and bool(ctx.specs[src].targets)
        rows.append({"case": src, "kind": twin.kind, **_regime(meta["params"], twin.kind), **stat,
                     "cause": (cause(stat, has_panels, meta["params"], _effect_for(effects, twin.kind), src)
                               if stat["verdict"] == "DISAGREE" else ""),
                     "excluded_box": int(ctx.numbers.get("box_clipped_pixels", {}).get(src, 0))})
        spec = ctx.specs.get(src)
        panels += panel_rows(src, spec.targets if spec is not None else [], m, det, var, panel,
                             float(np.mean(meta["params"]["mfp"])))
    ctx.numbers["agreement"] = {"rows": rows, "panels": panels, "alpha": A.ALPHA,
                                "resolvable_excess": A.RESOLVABLE_EXCESS, "panel_effect": effects}
    _figures(ctx, rows, panels)
    _panel_effect_figure(ctx, effects, effect_maps)


def _without_target_rows(over: dict) -> dict:
    return {k: v for k, v in over.items() if k != "target_rows"}


def _panel_pairs(ctx: Context) -> list[tuple]:
    """(with panels, without) agreement jobs: the same kind, settings and parameters but for
    ``target_rows``, which is 0 in the second (the panel-free control of the same view)."""
    jobs = [j for j in ctx.study.jobs if j.group == "agreement" and j.engine == "mitsuba" and j.id in ctx.specs]
    pairs = []
    for bare in jobs:
        if ctx.specs[bare.id].params.get("target_rows") != 0:
            continue
        for full in jobs:
            if (full is not bare and full.kind == bare.kind and full.settings == bare.settings
                    and ctx.specs[full.id].targets
                    and _without_target_rows(full.overrides) == _without_target_rows(bare.overrides)):
                pairs.append((full, bare))
                break
    return pairs


def panel_effects(ctx: Context) -> tuple[list[dict], list[dict]]:
    """The panels' effect on the field around them, measured: for each (with, without) pair
    the per-pixel statistics of both against their discrete-ordinates twins on the same
    pixels (sky and ground off the panels, valid in both), and the with-minus-without
    difference per pixel, its variance from the per-pass differences (the two share their
    seeds, so their noise is correlated and the passes' differences measure it)."""
    twin_of = {t.twin_of: t.id for t in ctx.study.twins()}
    out, maps = [], []
    for full, bare in _panel_pairs(ctx):
        ids = (full.id, bare.id, twin_of.get(full.id), twin_of.get(bare.id))
        if not all(i in ctx.renders for i in ids) or not all(i in ctx.geometry for i in ids[:2]):
            continue
        (lw, mw), (lb, mb) = ctx.read(full.id), ctx.read(bare.id)
        m_w, var_w, p_w, K = _channel_mean(lw, mw)
        m_b, var_b, p_b, K_b = _channel_mean(lb, mb)
        det_w, det_b = (np.nanmean(ctx.read(i)[0][""], -1) for i in ids[2:])
        gw, gb = ctx.geometry[full.id], ctx.geometry[bare.id]
        off_panels = valid_pixels(lw[""], gw) & exact_pixels(gw)
        sel = off_panels & valid_pixels(lb[""], gb) & exact_pixels(gb)
        on_panels = valid_pixels(lw[""], gw) & ~exact_pixels(gw) & valid_pixels(lb[""], gb)
        with_stat = pixel_statistics(m_w, det_w, var_w, sel, K)
        bare_stat = pixel_statistics(m_b, det_b, var_b, sel, K_b)
        bare_all = pixel_statistics(m_b, det_b, var_b, valid_pixels(lb[""], gb) & exact_pixels(gb), K_b)
        if p_w is not None and p_b is not None and len(p_w) == len(p_b) and len(p_w) >= 2:
            d = p_w - p_b
            diff, diff_var = mean_and_variance(d)
        else:  # no passes stored: independent errors, an upper bound for renders sharing seeds
            diff, diff_var = m_w - m_b, var_w + var_b
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = diff / det_b
        n = int(np.count_nonzero(sel & np.isfinite(rel)))
        ok = sel & np.isfinite(rel)
        mean_rel = float(np.mean(rel[ok])) if n else float("nan")
        mean_rel_se = float(np.sqrt(np.sum(diff_var[ok] / det_b[ok] ** 2)) / n) if n else float("nan")
        # pixels whose paths met no panel in any pass are identical in both (shared seeds): z undefined
        moved = ok & (diff_var > 0)
        z = diff[moved] / np.sqrt(diff_var[moved])
        out.append({"with": full.id, "without": bare.id, "kind": full.kind, "pixels": n, "passes": K,
                    "target_albedo": float(np.mean(ctx.specs[full.id].params["target_albedo"])),
                    "panel_pixels": int(np.count_nonzero(on_panels)),
                    "with_vs_disort": with_stat, "without_vs_disort": bare_stat,
                    "without_vs_disort_all_pixels": bare_all,
                    "with_minus_without_rel": mean_rel, "with_minus_without_rel_se": mean_rel_se,
                    "with_minus_without_z": mean_rel / mean_rel_se if mean_rel_se > 0 else float("nan"),
                    "with_minus_without_median_z": float(np.median(z)) if z.size else float("nan"),
                    "identical_pixels": int(np.count_nonzero(ok & (diff_var == 0) & (diff == 0))),
                    "share_of_deficit": (mean_rel / with_stat["mean_rel_diff"]
                                         if with_stat["mean_rel_diff"] else float("nan"))})
        maps.append({"with": full.id, "without": bare.id, "rel_with": (m_w - det_w) / det_w,
                     "rel_without": (m_b - det_b) / det_b, "rel_diff": rel, "sel": sel, "on_panels": on_panels})
    return out, maps


def _effect_for(effects: list[dict], kind: str) -> dict | None:
    return next((e for e in effects if e["kind"] == kind), None)


def _panel_effect_figure(ctx: Context, effects: list[dict], maps: list[dict]) -> None:
    """Per pair: path tracer against discrete ordinates with panels, without, and the
    with-minus-without difference (relative to discrete ordinates; panel pixels grey)."""
    if not maps:
        return
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(maps), 3, figsize=(10.5, 3.3 * len(maps)), squeeze=False)
    for row, mp, eff in zip(axes, maps, effects):
        vals = [np.where(mp["sel"], mp[k], np.nan) for k in ("rel_with", "rel_without", "rel_diff")]
        lim = float(np.nanpercentile(np.abs(np.concatenate([v[np.isfinite(v)] for v in vals])), 98)) or 1.0
        titles = (f"with panels - DISORT\nmean {eff['with_vs_disort']['mean_rel_diff']:+.2%}",
                  f"without panels - DISORT\nmean {eff['without_vs_disort']['mean_rel_diff']:+.2%}",
                  f"with - without panels\nmean {eff['with_minus_without_rel']:+.2%} "
                  f"± {eff['with_minus_without_rel_se']:.2%}")
        for ax, v, title in zip(row, vals, titles):
            ax.imshow(np.where(mp["on_panels"], 0.0, np.nan), cmap="Greys", vmin=-1, vmax=1)
            im = ax.imshow(v, cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set_title(title, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.colorbar(im, ax=list(row), fraction=0.02, label="relative to DISORT [1]")
    path = paths.report_dir(ctx.out) / "panel_effect.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=figures.DPI, bbox_inches="tight")
    plt.close(fig)
    kinds = " and ".join(e["kind"] for e in effects)
    ctx.figures["panel_effect"] = (
        path, f"The panels' effect, measured (one row per view: {kinds}): the view path traced with its target "
              f"panels and without them (target_rows = 0), same seeds and settings ({effects[0]['passes']} passes), "
              f"each against its discrete-"
              f"ordinates twin per pixel on the sky and ground pixels off the panels (panel pixels grey), and the "
              f"with-minus-without difference (relative to discrete ordinates; its variance from the per-pass "
              f"differences of the two renders, which share their seeds).",
        "hazestudy.stages.agreement._panel_effect_figure")


def pixel_statistics(m, det, var, exact, passes: int) -> dict:
    """The agreement of a path-traced channel-mean image ``m`` (variance ``var`` of the
    mean, from ``passes`` passes) with the noise-free ``det`` on the ``exact`` pixels
    (:func:`analysis.agreement.compare`)."""
    return A.compare(det, 0.0, None, m, var, passes, exact).as_dict()


#: Passes per half in :func:`pass_diagnostics` below which it is not made: the agreement
#: test's own least number of passes (:data:`analysis.agreement.MIN_PASSES`).
DIAG_MIN_HALF = A.MIN_PASSES
#: The smallest excess of chi^2/dof ÷ its expectation over half the passes that
#: :func:`pass_diagnostics` reads a signature from (Gaussian unbiased passes over 2000
#: pixels gave excesses of -0.002 to +0.04 in tests/test_agreement.py) [1].
DIAG_MIN_EXCESS = 0.1


def pass_diagnostics(passes, det, exact) -> dict:
    """What an excess chi^2 is, from the render's own passes: chi^2/dof ÷ its expectation of
    K/2 passes (the mean over the two halves) against that of K/2 passes of twice the
    samples (consecutive passes merged). A bias b per pixel adds K b^2 / sigma^2 per pass
    count and so doubles the excess when the passes are merged; a variance estimate that
    the Student-t expectation misreads (skewed per-pass estimates: a low pass mean comes
    with a low variance) shrinks it, since the skewness of a pass falls as 1/sqrt(spp).
    Also the median over the pixels of the per-pass skewness."""
    if passes is None or len(passes) // 2 < DIAG_MIN_HALF:
        return {}
    K = len(passes)
    h = K // 2

    def chi(sub):
        m, var = mean_and_variance(sub)
        return pixel_statistics(m, det, var, exact, len(sub))["chi2_dof"]

    halves = float(np.mean([chi(passes[:h]), chi(passes[h:2 * h])]))
    merged = chi(0.5 * (passes[0:2 * h:2] + passes[1:2 * h:2]))
    dev = passes - passes.mean(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        skew = np.mean(dev ** 3, 0) / np.mean(dev ** 2, 0) ** 1.5
    sel = exact & np.isfinite(skew)
    excess, excess_merged = halves - 1.0, merged - 1.0
    return {"half_passes": h, "chi2_half": halves, "chi2_half_double_spp": merged,
            "signature": ("none" if excess < DIAG_MIN_EXCESS else "bias" if excess_merged > excess else "variance"),
            "pass_skewness_median": float(np.median(skew[sel])) if sel.any() else float("nan")}


def cause(stat: dict, has_panels: bool, params: dict, effect: dict | None = None, case: str | None = None) -> str:
    """The named cause of a disagreement of render ``case``, from its statistics (or "not
    explained"); ``effect``: the measured panel effect of the same kind (:func:`panel_effects`),
    which is this row's own measurement only where ``case`` is its render with panels."""
    if has_panels and effect is not None and case is not None and case != effect["with"]:
        d, dse = effect["with_minus_without_rel"], effect["with_minus_without_rel_se"]
        return (f"likely the target panels (albedo {R.fmt(np.mean(params['target_albedo']))}): this render differs by "
                f"{stat['mean_rel_diff']:+.2%} ± {stat['mean_rel_diff_se']:.2%} and has no panel-free twin of its own; "
                f"the panels' effect was measured on {effect['with']} against {effect['without']} "
                f"(panels of albedo {R.fmt(effect['target_albedo'])}): {d:+.2%} ± {dse:.2%}, another configuration")
    if has_panels and effect is not None:
        w, b = effect["with_vs_disort"], effect["without_vs_disort"]
        bare_ok = b["verdict"] == "agree"
        d, dse = effect["with_minus_without_rel"], effect["with_minus_without_rel_se"]
        measured = abs(d) > w["bias_limit"] * dse  # the agreement test's own bias limit
        return (f"{'the target panels, measured' if bare_ok and measured else 'not the panels alone' if measured else 'not the panels'}"
                f": the same view without panels ({effect['without']}, target_rows = 0, same seeds and settings as "
                f"{effect['with']}) "
                f"{'agrees' if bare_ok else 'disagrees'} with discrete ordinates (mean relative difference "
                f"{b['mean_rel_diff']:+.2%} ± {b['mean_rel_diff_se']:.2%}, chi^2/dof ÷ its expectation "
                f"{b['chi2_dof']:.2f}) on the {effect['pixels']} sky and ground pixels where with panels it differs "
                f"by {w['mean_rel_diff']:+.2%} ± {w['mean_rel_diff_se']:.2%}; with minus without on the same pixels "
                f"{d:+.2%} ± {dse:.2%} ({effect['with_minus_without_z']:+.1f} s.e.; panels of albedo "
                f"{R.fmt(effect['target_albedo'])} there, {R.fmt(np.mean(params['target_albedo']))} here): the "
                f"panels (black backs: Mitsuba's diffuse BSDF is one-sided) "
                f"{'absorb' if d < 0 else 'reflect'} light the plane-parallel solution keeps in the field")
    if has_panels:
        darker = stat["mean_rel_diff"] < 0
        return (f"likely the target panels (albedo {R.fmt(np.mean(params['target_albedo']))}, the ground's "
                f"{R.fmt(np.mean(params['ground_albedo']))}; black backs: Mitsuba's diffuse BSDF is one-sided) "
                f"{'absorb' if darker else 'reflect more'} light within the diffusion length 1/sigma_tr of them and "
                f"{'darken' if darker else 'brighten'} the field around them ({stat['mean_rel_diff']:+.2%}); the "
                f"plane-parallel solution has no panels (the control with panels of albedo 1 shows how much of it "
                f"is their front; a panel-free render of the same view has not been made)")
    diag = stat.get("passes_test") or {}
    if stat["no_bias"] and diag.get("signature") == "variance":
        return (f"skewed per-pass estimates, not a bias (measured on this render's passes): the mean relative "
                f"difference is {stat['mean_rel_diff']:+.2%} ± {stat['mean_rel_diff_se']:.2%}; the Student-t "
                f"expectation nu/(nu-2) holds for Gaussian passes, while here a pass's pixel has median skewness "
                f"{diag['pass_skewness_median']:.2f} (a low pass mean comes with a low variance, so z^2 exceeds it); "
                f"chi^2/dof ÷ its expectation is {diag['chi2_half']:.2f} over {diag['half_passes']} passes and "
                f"{diag['chi2_half_double_spp']:.2f} over {diag['half_passes']} passes of twice the samples (a bias "
                f"would double the excess; a skewness shrinks it, as here)")
    if diag.get("signature") == "bias":
        return (f"a bias's signature (measured on this render's passes): chi^2/dof ÷ its expectation is "
                f"{diag['chi2_half']:.2f} over {diag['half_passes']} passes and {diag['chi2_half_double_spp']:.2f} "
                f"over {diag['half_passes']} passes of twice the samples (the excess grows with the samples, as a "
                f"bias's does); mean relative difference {stat['mean_rel_diff']:+.2%} ± {stat['mean_rel_diff_se']:.2%}")
    if stat["median_z"] < HEAVY_TAIL_MEDIAN_Z:
        return (f"heavy-tailed path weights: the median pixel lies low (median z = {stat['median_z']:.2g}) while a "
                f"few lie far high, so the per-pass variance misses the rare large contributions; a "
                f"convergence, not a bias, question (more samples move it toward agreement)")
    if stat["no_bias"] and stat["chi2_band"][0] <= stat["robust_chi2"] <= stat["chi2_band"][1]:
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
        path = figures.agreement(out_fig / "agreement.png", rows)
        ctx.figures["agreement"] = (path, "Path tracer against discrete ordinates, per case: chi^2/dof of the "
                                          "per-pixel z-scores over the pixels where the discrete-ordinates image is "
                                          "exact, divided by its expectation nu/(nu-2) (grey bars: each case's accepted range, "
                                          "analysis.agreement), "
                                          "and the mean relative difference with its standard error.",
                                    "analysis.figures.agreement")
    if panels:
        path = figures.panel_approximation(out_fig / "panel_approximation.png", panels)
        ctx.figures["panel_approximation"] = (
            path, "The panel approximation: path tracer minus plane-parallel on target-panel pixels (relative to the "
                  "plane-parallel value, error bars one standard error) against the panel's width in mean free "
                  "paths; the plane-parallel value ignores the light the panel itself shadows and reflects.",
            "analysis.figures.panel_approximation")
