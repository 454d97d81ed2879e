"""Figures of the report (matplotlib, Agg). Each function takes arrays, writes one PNG
and returns its path; the report names the function that made each figure."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402
from .atomic import atomic_path  # noqa: E402

#: A log x axis with at most this many distinct values is ticked at them [1].
MAX_PLAIN_TICKS = 8

#: Common scales of the error maps.
REL_ERR_RANGE = 0.5  #: signed relative error shown at least in [-0.5, 0.5] ...
DE00_RANGE = 10.0  #: ... CIEDE2000 at least in [0, 10]; wider where the data reach further
#: Percentile of the maps' values the colour scales reach, so that they do not saturate [%].
MAP_SCALE_PERCENTILE = 99.5
#: The side-by-side CIEDE2000 maps use one logarithmic scale for every method, from the
#: lowest method's DE00_LOG_LOW_PERCENTILE-th percentile (not below DE00_LOG_MIN) to the
#: top of the common scale, so that errors 0.001, 3 and 25 apart all show [%], [CIEDE2000].
DE00_LOG_LOW_PERCENTILE = 10.0
DE00_LOG_MIN = 1e-4
DPI = 110


def _save(fig, path) -> Path:
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=DPI, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def _finish(fig, ax, path, title: str, xlabel: str, ylabel: str, grid_which: str = "both") -> Path:
    """Labels, title, legend and grid shared by the line plots; writes the PNG."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the axes: hides no data
    ax.grid(alpha=0.3, which=grid_which)
    return _save(fig, path)


def tonemap(rgb: np.ndarray, exposure: float) -> np.ndarray:
    """Linear radiance to display sRGB in [0, 1] with a common exposure (no per-image scaling)."""
    x = np.clip(np.nan_to_num(rgb, nan=0.0) * exposure, 0.0, None)
    x = x / (1.0 + x)  # Reinhard: keeps bright sky and dark haze both visible
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).clip(0, 1)


def side_by_side(path, title: str, reference: np.ndarray, models: dict, rel_err: dict, de00: dict,
                 undecided: np.ndarray | None = None, excluded: np.ndarray | None = None) -> Path:
    """Reference and model images (common exposure), signed relative error and CIEDE2000
    maps (common scales). ``undecided`` pixels (reference too noisy) are hatched grey."""
    names = list(models)
    ncol = len(names) + 1
    fig, axes = plt.subplots(3, ncol, figsize=(3.0 * ncol, 9.3), squeeze=False)
    ref_lum = np.nanmean(reference, axis=-1)
    exposure = 1.0 / max(np.nanpercentile(ref_lum, 90), 1e-12)
    panels = [("reference", reference)] + [(n, models[n]) for n in names]
    for ax, (name, img) in zip(axes[0], panels):
        ax.imshow(tonemap(img, exposure), interpolation="nearest")
        ax.set_title(name, fontsize=9)
    rel_im = de_im = None
    rel_all = np.concatenate([np.abs(np.nanmean(rel_err[n], axis=-1)).ravel() for n in names]) if names else [0]
    de_all = np.concatenate([np.asarray(de00[n]).ravel() for n in names]) if names else [0]
    rel_max = max(REL_ERR_RANGE, float(np.nanpercentile(rel_all, MAP_SCALE_PERCENTILE)))
    de_max = max(DE00_RANGE, float(np.nanpercentile(de_all, MAP_SCALE_PERCENTILE)))
    de_norm = matplotlib.colors.LogNorm(vmin=de00_log_floor(de00, de_max), vmax=de_max, clip=True)
    for j, name in enumerate(names, 1):
        rel_im = axes[1, j].imshow(np.nanmean(rel_err[name], axis=-1), cmap="RdBu_r", vmin=-rel_max,
                                   vmax=rel_max, interpolation="nearest")
        de_im = axes[2, j].imshow(np.maximum(de00[name], de_norm.vmin), cmap="magma", norm=de_norm,
                                  interpolation="nearest")
        axes[1, j].set_title(f"{name}: rel. error", fontsize=8)
        axes[2, j].set_title(f"{name}: CIEDE2000", fontsize=8)
        if undecided is not None and np.any(undecided):
            for ax in (axes[1, j], axes[2, j]):
                ax.contourf(undecided.astype(float), levels=[0.5, 1.5], colors="none", hatches=["////"])
        if excluded is not None and np.any(excluded):
            for ax in (axes[1, j], axes[2, j]):
                ax.contourf(excluded.astype(float), levels=[0.5, 1.5], colors="none", hatches=["xx"])
    axes[1, 0].text(0.5, 0.5, "signed relative error\n(model - ref) / ref\nhatched: reference\ntoo noisy to decide\ncrossed: left out\n(edges, finite box)",
                    ha="center", va="center", fontsize=8, transform=axes[1, 0].transAxes)
    axes[2, 0].text(0.5, 0.5, "CIEDE2000 of what\nthe display shows\nwhite = scene white\nlog scale, one for all\n"
                    "1 = just noticeable",
                    ha="center", va="center", fontsize=8, transform=axes[2, 0].transAxes)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if rel_im is not None:
        fig.colorbar(rel_im, ax=list(axes[1, 1:]), shrink=0.8, pad=0.01)
        cbar = fig.colorbar(de_im, ax=list(axes[2, 1:]), shrink=0.8, pad=0.01)
        cbar.ax.axhline(1.0, color="c", lw=1.5)  # one just-noticeable difference
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def de00_log_floor(de00: dict, top: float) -> float:
    """Bottom of the side-by-side CIEDE2000 log scale: the lowest method's
    DE00_LOG_LOW_PERCENTILE-th percentile of its positive values (not below DE00_LOG_MIN,
    and at least three decades under ``top``)."""
    lows = [float(np.nanpercentile(v[v > 0], DE00_LOG_LOW_PERCENTILE))
            for v in (np.asarray(x, float).ravel() for x in de00.values()) if np.any(v > 0)]
    low = min(lows) if lows else top * 1e-3
    return float(max(DE00_LOG_MIN, min(low, top * 1e-3)))


#: Floor of a logarithmic error axis where every value lies above it [error units]; a
#: series that reaches lower (the table method's 1e-4 relative error) lowers the floor to
#: the decade below its smallest positive value, down to LOG_ERROR_MIN, so none is clipped.
LOG_ERROR_FLOOR = 1e-3
LOG_ERROR_MIN = 1e-8


def log_floor(series: dict) -> float:
    """Bottom of a logarithmic error axis: :data:`LOG_ERROR_FLOOR`, or the decade below the
    smallest positive median or band value of ``series`` where that is lower (never below
    :data:`LOG_ERROR_MIN`)."""
    vals = np.concatenate([np.ravel(np.asarray(v, dtype=np.float64)) for s in series.values() for v in s[1:]]
                          or [np.array([np.nan])])
    pos = vals[np.isfinite(vals) & (vals > 0)]
    if not pos.size or pos.min() >= LOG_ERROR_FLOOR:
        return LOG_ERROR_FLOOR
    return max(LOG_ERROR_MIN, 10.0 ** np.floor(np.log10(pos.min())))


def binned_error(path, title: str, xlabel: str, series: dict, thresholds=(1.0, 2.0), ylabel="CIEDE2000",
                 logx: bool = False, categories: list | None = None, logy: bool = False) -> Path:
    """Error (median and 16-84 % band) against a binned quantity, one line per series.

    ``series``: label -> (x_centres, median, p16, p84). Horizontal lines at
    ``thresholds`` (just-noticeable differences). ``logy``: a logarithmic error axis
    from :data:`LOG_ERROR_FLOOR`, so methods a thousand times apart both show."""
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for label, (x, med, lo, hi) in series.items():
        if "noise" in label:  # the references' own noise: a reference line, not a result
            ax.plot(x, med, color="0.4", ls=":", lw=1.5, label=label)
            continue
        line, = ax.plot(x, med, marker="o", ms=3, label=label)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
    for t in thresholds or ():
        ax.axhline(t, color="k", lw=0.8, ls="--")
        ax.text(0.0, t, f" {t:g}", va="bottom", fontsize=7, transform=ax.get_yaxis_transform())
    if logx:
        ax.set_xscale("log")
        # the log axis's own minor labels (2x10^1, 3x10^1, ...) overlap the major ones: none;
        # a few swept values are ticked and labelled plainly instead
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        xs = sorted({float(v) for x, *_ in series.values() for v in np.atleast_1d(x) if np.isfinite(v) and v > 0})
        if 0 < len(xs) <= MAX_PLAIN_TICKS:
            ax.set_xticks(xs, [f"{v:.3g}" for v in xs], fontsize=7)
    if logy:
        ax.set_yscale("log")
        ax.set_ylim(bottom=log_floor(series))
    if categories:
        ax.set_xticks(range(len(categories)), categories)
        ax.set_xlim(-0.5, len(categories) - 0.5)
    return _finish(fig, ax, path, title, xlabel, ylabel, grid_which="major")


def error_vs_time(path, title: str, ref_time: np.ndarray, ref_err: np.ndarray, models: dict) -> Path:
    """The path tracer's measured error against render time (log-log) and each model's
    (evaluation time, error); ``models``: name -> (time, error, crossover dict of
    :func:`analysis.metrics.crossover_measured`). Crossovers inside the measured range are
    drawn where the model's error line meets the path tracer's curve."""
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    ax.loglog(ref_time, ref_err, "o-", label="path tracer, k passes")
    for name, (t_eval, err, cross) in models.items():
        line, = ax.loglog([t_eval], [err], "s", ms=7, label=f"model: {name}")
        ax.axhline(err, lw=0.6, ls="--", color=line.get_color())
        if cross.get("status") == "crossed":
            ax.loglog([cross["time_s"]], [err], "D", ms=7, mfc="none", color=line.get_color())
    return _finish(fig, ax, path, title, "time [s] (model: evaluation; path tracer: rendering)",
                   "RMS relative error vs discrete ordinates")


def profile(path, title: str, depth: np.ndarray, series: dict, fits: dict) -> Path:
    """Light profile N(dz) with error bars and fitted curves (log y)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    colours = dict(zip(series, plt.cm.tab20(np.linspace(0, 1, max(len(series), 1)))))
    for label, (n, err) in series.items():
        ax.errorbar(depth, n, yerr=err, fmt="o", ms=3, capsize=2, label=label, color=colours[label])
    z = np.linspace(0, max(depth) * 1.02, 200)
    for label, fn in fits.items():
        probe = label.rsplit(": ", 1)[0]  # the fit's probe: the same colour as its points
        y = fn(z)
        ax.plot(z[y > 0], y[y > 0], lw=1, ls="--" if "linear" in label else "-", color=colours.get(probe),
                label=label if probe == next(iter(series)) else None)
    ax.set_yscale("log")
    return _finish(fig, ax, path, title, "depth below the layer top dz [m]", "mean radiance N")


def agreement(path, rows: list[dict]) -> Path:
    """Two panels over the agreement cases: normalised chi^2/dof (each case's accepted
    range ``chi2_band`` as a grey bar) and the mean relative difference with one standard error."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 0.28 * len(rows) + 1.6), sharey=True)
    y = np.arange(len(rows))
    labels = [r["case"] for r in rows]
    chi2 = np.array([r["chi2_dof"] for r in rows], float)
    for yi, r in zip(y, rows):
        if r.get("chi2_band") and np.all(np.isfinite(r["chi2_band"])):
            a1.plot(r["chi2_band"], [yi, yi], color="0.8", lw=5, solid_capstyle="butt")
    a1.plot(chi2, y, "o", ms=4)
    if np.any(np.isfinite(chi2) & (chi2 > 0)):  # cases with too few passes have none
        a1.set_xscale("log")
    a1.set_xlabel("chi^2/dof / (nu/(nu-2))")
    a2.axvline(0, color="k", lw=0.8)
    a2.errorbar([r["mean_rel_diff"] for r in rows], y, xerr=[r["mean_rel_diff_se"] for r in rows], fmt="o", ms=4)
    a2.set_xlabel("mean (Mitsuba - DISORT) / DISORT")
    a1.set_yticks(y, labels, fontsize=6)
    a1.invert_yaxis()
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.suptitle("path tracer against discrete ordinates (pixels where the latter is exact)", fontsize=9)
    return _save(fig, path)


def panel_approximation(path, panels: list[dict]) -> Path:
    """Relative difference on target panels against the panel width in mean free paths."""
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for case in dict.fromkeys(p["case"] for p in panels):
        ps = [p for p in panels if p["case"] == case]
        ax.errorbar([p["size_mfp"] for p in ps], [p["rel_diff"] for p in ps], yerr=[p["rel_diff_se"] for p in ps],
                    fmt="o", ms=3, capsize=2, label=case)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("panel width / lambda")
    ax.set_ylabel("(Mitsuba - plane-parallel) / plane-parallel")
    ax.set_title("panel approximation", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the axes: hides no point
    return _save(fig, path)


def verdict_map(path, grid: dict, xlabel: str, ylabel: str) -> Path:
    """A 2-D map of bin verdicts: colour = the cell's statistic (CIEDE2000, a colour map
    that does not saturate below 4x the threshold), letter = verdict, n = pixels."""
    xe = np.asarray(grid.get("x_edges") or np.arange(len(grid["x_labels"]) + 1), float)
    ye = np.asarray(grid.get("y_edges") or np.arange(len(grid["y_labels"]) + 1), float)
    vals = np.full((len(ye) - 1, len(xe) - 1), np.nan)
    for c in grid["cells"]:
        vals[c["j"], c["i"]] = c["stat"]
    fig, ax = plt.subplots(figsize=(7.6, 5.0))
    vmax = max(4 * grid["threshold"], float(np.nanmax(vals)) if np.isfinite(vals).any() else 1.0)
    im = ax.imshow(vals, origin="lower", cmap="viridis", vmin=0, vmax=vmax, aspect="auto")
    letter = {"holds": "H", "fails": "F", "undecided": "?"}
    for c in grid["cells"]:
        count = f"k={c['images']}\nn={c.get('n_all', c['n'])}" if "images" in c else f"n={c['n']}"  # one per line: fits a cell
        stat = f"{c['stat']:.2g}" if np.isfinite(c["stat"]) else "—"
        ax.text(c["i"], c["j"], f"{letter[c['verdict']]}\n{stat}\n{count}", ha="center", va="center",
                fontsize=6, color="w" if c["stat"] < 0.6 * vmax else "k")
    fmt_edge = lambda v: "∞" if not np.isfinite(v) else f"{v:g}"  # noqa: E731
    xl = grid.get("x_labels") or [f"{fmt_edge(a)}–{fmt_edge(b)}" for a, b in zip(xe[:-1], xe[1:])]
    yl = grid.get("y_labels") or [f"{a:g}–{b:g}" for a, b in zip(ye[:-1], ye[1:])]
    ax.set_xticks(np.arange(len(xl)), xl, fontsize=7, rotation=30)
    ax.set_yticks(np.arange(len(yl)), yl, fontsize=7)
    q = grid.get("quantile", 50.0)
    fig.colorbar(im, ax=ax, label=f"{'median' if q == 50 else f'{q:g}th percentile'} CIEDE2000 [1 = just noticeable]")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"paper's method: H holds (p{q:g} <= {grid['threshold']:g}), F fails, ? undecided", fontsize=9)
    return _save(fig, path)


def contrast(path, rows: list[dict], koschmieder: dict) -> Path:
    """|apparent contrast| of target panels against distance in mean free paths (log y)."""
    fig, ax = plt.subplots(figsize=(5.4, 3.6))
    d = np.linspace(0, max(r["distance_mfp"] for r in rows) * 1.1, 100)
    for row in dict.fromkeys(r["row"] for r in rows):
        rs = sorted((r for r in rows if r["row"] == row), key=lambda r: r["distance_mfp"])
        x = [r["distance_mfp"] for r in rs]
        line, = ax.semilogy(x, [abs(r["reference"]) for r in rs], "o-", label=f"reference, panel row {row}")
        ax.semilogy(x, [abs(r["model"]) for r in rs], "s--", color=line.get_color(), mfc="none",
                    label=f"paper's method, row {row}")
        k = koschmieder[str(row)]
        ax.semilogy(d, abs(k["c0"]) * np.exp(-d), ":", color=line.get_color(), lw=1, label=f"Koschmieder, row {row}")
    ax.axhline(0.02, color="k", lw=0.7, ls=":")
    ax.axvline(next(iter(koschmieder.values()))["visibility_mfp"], color="k", lw=0.7, ls=":")
    return _finish(fig, ax, path, "target contrast against distance", "distance d / lambda", "|C| = |L - L_bg| / L_bg")


#: The patchy figure's lowest error drawn (a noise-net error of 0 on a log scale) [1].
PATCHY_FLOOR = 0.01


def patchy_error_vs_cv(path, title: str, rows: list[dict], methods: list, tolerance: float) -> Path:
    """Patchy haze: each method's per-pixel rms error net of the reference's noise
    (``row["net"]["pixel"][method]["rms_excess"]``) against the field's measured CV, one
    panel per correlation-length class (``row["length_class"]``; rows without one, the
    uniform field, in every panel, the realistic field in its own), the reference's median
    noise as a grey band and ``tolerance`` dotted; log scale, errors below
    :data:`PATCHY_FLOOR` drawn at it; a bin whose verdict is undecided (within two standard
    errors of the tolerance) as an open marker, a decided one filled."""
    floor = PATCHY_FLOOR
    uniform = [r for r in rows if r["kind"] == "uniform"]
    classes = list(dict.fromkeys(r["length_class"] for r in rows if r["length_class"]))
    panels = [(c, uniform + [r for r in rows if r["length_class"] == c]) for c in classes]
    panels += [("realistic", uniform + [r for r in rows if r["kind"] == "realistic"])]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.2), sharey=True, squeeze=False)
    for ax, (name, group) in zip(axes[0], panels):
        group = sorted(group, key=lambda r: r["cv"])
        cv = [r["cv"] for r in group]
        ax.fill_between(cv, floor, [r["noise_median"] for r in group], color="0.85", label="reference noise")
        for m in methods:
            err = [max(r["net"]["pixel"][m]["rms_excess"], floor) for r in group]
            line, = ax.plot(cv, err, "-", lw=1, label=m)
            undecided = np.array([r["net"]["pixel"][m].get("verdict") == "undecided" for r in group])
            x, y = np.asarray(cv), np.asarray(err)
            ax.plot(x[~undecided], y[~undecided], "o", ms=3.5, color=line.get_color())
            ax.plot(x[undecided], y[undecided], "o", ms=4.5, mfc="none", color=line.get_color())
        ax.set_yscale("log")
        ax.axhline(tolerance, ls=":", color="k", lw=1)
        ells = [r["length_m"] for r in group if r["cv"] > 0]
        ax.set_title(f"{name} (ell {min(ells):.3g}-{max(ells):.3g} m)" if ells else name, fontsize=8)
        ax.set_xlabel("measured CV")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(f"rms error net of noise [relative; floor {floor:g}]")
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def coverage_curves(path, title: str, curves: dict, levels: dict) -> Path:
    """Coverage against the posterior probability of the interval: for each quantity, the
    fraction of the check's fits whose known answer lies inside the posterior's interval of
    probability c (``curves``: label -> the fits' scores, the smallest c whose interval holds the
    answer: :func:`analysis.calibration.recalibration.score`) against c; a calibrated posterior
    lies on the diagonal, an overconfident one below it. The
    nominal 68 % and 95 % are dotted, and each quantity's recalibrated levels (``levels``:
    label -> (c68, c95)) are marked where its curve crosses them."""
    fig, ax = plt.subplots(figsize=(4.6, 4.0))
    c = np.linspace(0.0, 1.0, 401)
    ax.plot(c, c, "-", color="0.6", lw=1, label="calibrated")
    for label, scores in curves.items():
        s = np.sort(np.asarray(scores, dtype=np.float64))
        line, = ax.plot(c, np.searchsorted(s, c, side="right") / max(s.size, 1), "-", lw=1.3,
                        label=f"{label} ({s.size} fits)")
        for lv, q in zip(levels.get(label, ()), (0.6827, 0.95)):
            ax.plot([lv], [q], "o", ms=4, color=line.get_color())
    for q in (0.6827, 0.95):
        ax.axhline(q, ls=":", color="k", lw=0.8)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    return _finish(fig, ax, path, title, "posterior probability c of the interval about the MAP",
                   "fraction of the check's fits covered", grid_which="major")
