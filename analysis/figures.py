"""Figures of the report (matplotlib, Agg). Each function takes arrays, writes one PNG
and returns its path; the report names the function that made each figure."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: Common scales of the error maps.
REL_ERR_RANGE = 0.5  #: signed relative error shown in [-0.5, 0.5]
DE00_RANGE = 10.0  #: CIEDE2000 shown in [0, 10]
DPI = 110


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _finish(fig, ax, path, title: str, xlabel: str, ylabel: str, grid_which: str = "both") -> Path:
    """Labels, title, legend and grid shared by the line plots; writes the PNG."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, framealpha=0.6)
    ax.grid(alpha=0.3, which=grid_which)
    return _save(fig, path)


def tonemap(rgb: np.ndarray, exposure: float) -> np.ndarray:
    """Linear radiance to display sRGB in [0, 1] with a common exposure (no per-image scaling)."""
    x = np.clip(np.nan_to_num(rgb, nan=0.0) * exposure, 0.0, None)
    x = x / (1.0 + x)  # Reinhard: keeps bright sky and dark haze both visible
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).clip(0, 1)


def side_by_side(path, title: str, reference: np.ndarray, models: dict, rel_err: dict, de00: dict,
                 undecided: np.ndarray | None = None) -> Path:
    """Reference and model images (common exposure), signed relative error and CIEDE2000
    maps (common scales). ``undecided`` pixels (reference too noisy) are hatched grey."""
    names = list(models)
    ncol = len(names) + 1
    fig, axes = plt.subplots(3, ncol, figsize=(2.3 * ncol, 7.2), squeeze=False)
    ref_lum = np.nanmean(reference, axis=-1)
    exposure = 1.0 / max(np.nanpercentile(ref_lum, 90), 1e-12)
    panels = [("reference", reference)] + [(n, models[n]) for n in names]
    for ax, (name, img) in zip(axes[0], panels):
        ax.imshow(tonemap(img, exposure), interpolation="nearest")
        ax.set_title(name, fontsize=9)
    rel_im = de_im = None
    for j, name in enumerate(names, 1):
        rel_im = axes[1, j].imshow(np.nanmean(rel_err[name], axis=-1), cmap="RdBu_r", vmin=-REL_ERR_RANGE,
                                   vmax=REL_ERR_RANGE, interpolation="nearest")
        de_im = axes[2, j].imshow(de00[name], cmap="magma", vmin=0, vmax=DE00_RANGE, interpolation="nearest")
        axes[1, j].set_title(f"{name}: rel. error", fontsize=8)
        axes[2, j].set_title(f"{name}: CIEDE2000", fontsize=8)
        if undecided is not None and np.any(undecided):
            for ax in (axes[1, j], axes[2, j]):
                ax.contourf(undecided.astype(float), levels=[0.5, 1.5], colors="none", hatches=["////"])
    axes[1, 0].text(0.5, 0.5, "signed relative error\n(model - ref) / ref\nhatched: reference\ntoo noisy to decide",
                    ha="center", va="center", fontsize=8, transform=axes[1, 0].transAxes)
    axes[2, 0].text(0.5, 0.5, "CIEDE2000\nwhite = light at\nthe layer top\n1 = just noticeable",
                    ha="center", va="center", fontsize=8, transform=axes[2, 0].transAxes)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if rel_im is not None:
        fig.colorbar(rel_im, ax=list(axes[1, 1:]), shrink=0.8, pad=0.01)
        fig.colorbar(de_im, ax=list(axes[2, 1:]), shrink=0.8, pad=0.01)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def binned_error(path, title: str, xlabel: str, series: dict, thresholds=(1.0, 2.0), ylabel="CIEDE2000",
                 logx: bool = False) -> Path:
    """Error (median and 16-84 % band) against a binned quantity, one line per series.

    ``series``: label -> (x_centres, median, p16, p84). Horizontal lines at
    ``thresholds`` (just-noticeable differences)."""
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for label, (x, med, lo, hi) in series.items():
        if "noise" in label:  # the references' own noise: a reference line, not a result
            ax.plot(x, med, color="0.4", ls=":", lw=1.5, label=label)
            continue
        line, = ax.plot(x, med, marker="o", ms=3, label=label)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
    for t in thresholds or ():
        ax.axhline(t, color="k", lw=0.8, ls="--")
        ax.text(ax.get_xlim()[0], t, f" {t:g}", va="bottom", fontsize=7)
    if logx:
        ax.set_xscale("log")
    return _finish(fig, ax, path, title, xlabel, ylabel, grid_which="major")


def error_vs_time(path, title: str, ref_time: np.ndarray, ref_err: np.ndarray, models: dict) -> Path:
    """Reference error against render time (log-log, with a t^-1/2 line through the last
    point) and each model's (evaluation time, error) on the same axes."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    ax.loglog(ref_time, ref_err, "o-", label="reference (path tracing)")
    if len(ref_time):
        t = np.geomspace(min(ref_time) / 3, max(max(ref_time) * 100, 1), 50)
        ax.loglog(t, ref_err[-1] * np.sqrt(ref_time[-1] / t), "k:", lw=1, label=r"$\propto t^{-1/2}$")
    for name, (t_eval, err) in models.items():
        ax.loglog([t_eval], [err], "s", ms=7, label=f"model: {name}")
        ax.axhline(err, lw=0.6, ls="--", color=ax.lines[-1].get_color())
    return _finish(fig, ax, path, title, "time [s]", "RMS relative error")


def profile(path, title: str, depth: np.ndarray, series: dict, fits: dict) -> Path:
    """Light profile N(dz) with error bars and fitted curves (log y)."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for label, (n, err) in series.items():
        ax.errorbar(depth, n, yerr=err, fmt="o", ms=3, capsize=2, label=label)
    z = np.linspace(0, max(depth) * 1.02, 200)
    for label, fn in fits.items():
        ax.plot(z, fn(z), lw=1, ls="--" if "linear" in label else "-", label=label)
    ax.set_yscale("log")
    return _finish(fig, ax, path, title, "depth below the layer top dz [m]", "mean radiance N")
