"""The light profile N(dz) inside the layer, from probe renders, and fits of the paper's
exponential (6) against the linear profile that ``grad^2 N = 0`` really gives in 1-D."""

from __future__ import annotations

import numpy as np
from scipy import stats

#: A shape fits a noise-free profile when its largest relative residual is below this [1].
PROFILE_FIT_TOL = 0.02
#: A shape fits a noisy profile when its chi^2 p-value exceeds this [1].
PROFILE_FIT_P = 0.01

#: Depths shallower than this many mean free paths are "near the top edge", where a
#: single exponential is not expected to hold (docs/PHYSICS.md); fits are also made without them.
EDGE_MFP = 2.0


def probe_profile(layers: dict, meta: dict) -> dict:
    """Mean radiance per depth from a probe render (its EXR layers and header, whose
    ``derived.probe`` names the depths and rows per depth): ``z``, ``depth``, ``N`` (n, 3) without the
    direct sun, ``N_var`` (its variance), ``direct_sun`` (n, 3), ``N_total`` = N + direct sun."""
    probe = meta["derived"]["probe"]
    rows = int(probe["rows_per_depth"])
    img, var = np.asarray(layers[""]), np.asarray(layers["var"])
    n = len(probe["z_m"])
    w = img.shape[1]
    blocks = img.reshape(n, rows * w, 3)
    vblocks = var.reshape(n, rows * w, 3)
    N = blocks.mean(axis=1)
    N_var = vblocks.sum(axis=1) / (rows * w) ** 2
    sun = np.asarray(probe["direct_sun"])
    return {"z": np.asarray(probe["z_m"]), "depth": np.asarray(probe["depths_m"]), "N": N, "N_var": N_var,
            "direct_sun": sun, "N_total": N + sun}


def _wls(x, y, sigma, design):
    """Weighted least squares: coefficients, their covariance, chi^2 and degrees of freedom."""
    w = 1.0 / sigma
    a = design * w[:, None]
    coef, *_ = np.linalg.lstsq(a, y * w, rcond=None)
    cov = np.linalg.inv(a.T @ a)
    chi2 = float(np.sum(((design @ coef - y) * w) ** 2))
    return coef, cov, chi2, max(len(y) - design.shape[1], 1)


def fit_profile(depth: np.ndarray, n: np.ndarray, n_err: np.ndarray, mfp: float | None = None) -> dict:
    """Fit ``N = N0 exp(-delta dz)`` (log-linear WLS) and ``N = c0 - c1 dz`` to the
    channel-mean profile; report delta with its standard error and both chi^2/dof."""
    depth = np.asarray(depth, float)
    y = np.asarray(n, float).mean(-1) if np.ndim(n) > 1 else np.asarray(n, float)
    s = np.asarray(n_err, float).mean(-1) if np.ndim(n_err) > 1 else np.asarray(n_err, float)
    s = np.maximum(s, 1e-12 * np.max(np.abs(y)))
    ok = y > 0
    design = np.stack([np.ones_like(depth), -depth], axis=1)
    coef_e, cov_e, chi2_e, dof_e = _wls(depth[ok], np.log(y[ok]), s[ok] / y[ok], design[ok])
    coef_l, _, chi2_l, dof_l = _wls(depth, y, s, design)
    noise_free = not np.any(np.asarray(n_err, float) > 0)
    res_e = float(np.max(np.abs(np.exp(design[ok] @ coef_e) - y[ok]) / y[ok])) if ok.any() else float("nan")
    res_l = float(np.max(np.abs(design @ coef_l - y) / np.abs(y)))
    if noise_free:
        fit_e, fit_l = res_e <= PROFILE_FIT_TOL, res_l <= PROFILE_FIT_TOL
        test = f"largest relative residual <= {PROFILE_FIT_TOL:g} (noise-free profile)"
    else:
        fit_e = bool(stats.chi2.sf(chi2_e, dof_e) > PROFILE_FIT_P)
        fit_l = bool(stats.chi2.sf(chi2_l, dof_l) > PROFILE_FIT_P)
        test = f"chi^2 p-value > {PROFILE_FIT_P:g}"
    better = ("exponential" if fit_e and not fit_l else "linear" if fit_l and not fit_e else
              "both fit" if fit_e else "neither fits")
    out = {
        "n0": float(np.exp(coef_e[0])), "delta": float(coef_e[1]), "delta_se": float(np.sqrt(cov_e[1, 1])),
        "exp_chi2_dof": chi2_e / dof_e, "lin_chi2_dof": chi2_l / dof_l,
        "lin_c0": float(coef_l[0]), "lin_c1": float(coef_l[1]), "n_depths": int(len(depth)),
        "better": better, "exp_fits": bool(fit_e), "lin_fits": bool(fit_l), "fit_test": test,
        "exp_max_rel_resid": res_e, "lin_max_rel_resid": res_l,
    }
    if mfp is not None:
        deep = ok & (depth >= EDGE_MFP * mfp)
        if np.count_nonzero(deep) >= 3:
            c, cov, chi2, dof = _wls(depth[deep], np.log(y[deep]), s[deep] / y[deep], design[deep])
            out.update({"deep_delta": float(c[1]), "deep_delta_se": float(np.sqrt(cov[1, 1])),
                        "deep_exp_chi2_dof": chi2 / dof})
    return out


#: Depths at which the asymptotic (diffusion) profile is tested: this many, evenly spaced
#: from EDGE_MFP mean free paths below the top to EDGE_MFP above the ground [1].
ASYMPTOTIC_DEPTHS = 13


def asymptotic_depths(layer_depth: float, mfp: float, n: int = ASYMPTOTIC_DEPTHS) -> np.ndarray:
    """Depths below the top [m] in the asymptotic regime of a layer ``layer_depth`` metres
    thick: at least ``EDGE_MFP`` mean free paths ``mfp`` [m] from the top and from the
    ground, where neither boundary's transient shapes the diffuse field (an empty array
    where the layer is thinner than ``2 EDGE_MFP`` mean free paths)."""
    lo, hi = EDGE_MFP * mfp, layer_depth - EDGE_MFP * mfp
    return np.linspace(lo, hi, n) if hi > lo else np.zeros(0)


def fit_asymptotic(depth: np.ndarray, n_diffuse: np.ndarray) -> dict:
    """:func:`fit_profile` of a noise-free diffuse profile (``n_diffuse`` per depth, channel
    mean taken) at depths of the asymptotic regime (:func:`asymptotic_depths`): the test
    of (5), whose one-dimensional solution there is linear at albedo 1 and exponential
    below it, free of the direct sun and of the boundary layers."""
    f = fit_profile(depth, n_diffuse, np.zeros_like(np.asarray(n_diffuse, float)))
    keep = ("delta", "n0", "lin_c0", "lin_c1", "better", "exp_fits", "lin_fits", "fit_test", "exp_max_rel_resid",
            "lin_max_rel_resid", "n_depths")
    return {k: f[k] for k in keep} | {"depth_min_m": float(np.min(depth)), "depth_max_m": float(np.max(depth))}
