"""The corner plot of a posterior."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from analysis.atomic import atomic_path


#: Unit of each fitted parameter, by the name before any channel or group suffix
#: (``mfp_r``, ``s[inside]``): radiances are the renders' (sun irradiance in W m^-2).
PARAM_UNITS = {"mfp": "m", "delta": "1/m", "n0": "W m^-2 sr^-1", "a": "1", "s": "1, relative", "t": "CIELAB"}


def axis_label(name: str, log: bool) -> str:
    """``log10 mfp [m]``: the parameter, its unit, and whether the axis is log10."""
    base = name.split("[")[0].split("_")[0]
    unit = PARAM_UNITS.get(base)
    return ("log10 " if log else "") + name + (f" [{unit}]" if unit else "")


def corner_plot(samples: dict, path, title: str = "") -> Path:
    """Corner plot (matplotlib): 1-D histograms on the diagonal, 2-D below; log axes for
    positive parameters spanning more than a factor 3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, x = samples["names"], np.asarray(samples["values"])
    k = len(names)
    logs = [bool(np.all(x[:, i] > 0) and x[:, i].max() > 3 * x[:, i].min()) for i in range(k)]
    y = np.where(logs, np.log10(np.where(x > 0, x, 1.0)), x)
    fig, axes = plt.subplots(k, k, figsize=(1.6 * k + 1, 1.6 * k + 1), squeeze=False)
    for i in range(k):
        for j in range(k):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(y[:, i], bins=40, color="0.3", histtype="step")
                ax.set_yticks([])
            else:
                ax.hist2d(y[:, j], y[:, i], bins=30, cmap="Greys")
            if i == k - 1:
                ax.set_xlabel(axis_label(names[j], logs[j]), fontsize=7)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(axis_label(names[i], logs[i]), fontsize=7)
            elif j > 0:
                ax.set_yticklabels([])
            ax.tick_params(labelsize=6)
    fig.suptitle(f"posterior {title} (analysis/calibration)", fontsize=9)
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return path
