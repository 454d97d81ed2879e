"""The light profile N(dz) at the probe against the paper's exponential (6)."""

from __future__ import annotations

import numpy as np

from analysis import figures, model
from analysis.profile import fit_profile, probe_profile

from hazestudy.infra import paths
from .context import Context


def light_profiles(ctx: Context) -> None:
    """N(dz) from every probe render: exponential and linear fits, delta against the
    physics (1/lambda and the diffusion sigma_tr)."""
    out_fig = paths.report_dir(ctx.out)
    result, series, fits = {}, {}, {}
    for job in [j for j in ctx.study.jobs if j.kind == "probe" and j.id in ctx.renders and j.group in ("scene", "sweep")]:
        layers, meta = ctx.read(job.id)
        prof = probe_profile(layers, meta)
        depth, n, n_err = prof["depth"], prof["N_total"], np.sqrt(prof["N_var"])
        p = meta["params"]
        mfp = float(np.mean(np.atleast_1d(p["mfp"])))
        fit = fit_profile(depth, n, n_err, mfp=mfp)
        sigma_tr = float(np.mean(model.diffusion_sigma_tr(1.0 / np.atleast_1d(np.asarray(p["mfp"], float)),
                                                          np.atleast_1d(np.asarray(p["albedo"], float)), float(p["g"]))))
        fit.update({"inv_mfp": 1.0 / mfp, "sigma_tr": sigma_tr, "albedo": p["albedo"], "g": p["g"],
                    "delta_over_inv_mfp": fit["delta"] * mfp, "delta_over_sigma_tr": fit["delta"] / sigma_tr
                    if sigma_tr > 0 else float("nan"), "depth_m": depth.tolist(), "n": n.tolist(),
                    "n_err": n_err.tolist()})
        result[job.label] = fit
        series[job.label] = (n.mean(-1) if n.ndim > 1 else n, n_err.mean(-1) if n_err.ndim > 1 else n_err)
        fits[f"{job.label}: exp fit"] = (lambda z, f=fit: f["n0"] * np.exp(-f["delta"] * z))
        fits[f"{job.label}: linear fit"] = (lambda z, f=fit: f["lin_c0"] - f["lin_c1"] * z)
    if result:
        path = figures.profile(out_fig / "light_profile.png", "light profile inside the layer", depth, series, fits)
        ctx.figures["light_profile"] = (path, "Mean radiance N against depth below the top (probe, direct sun "
                                              "included), with each probe's exponential (6, solid) and linear "
                                              "(dashed) fits in its colour",
                                        "analysis.figures.profile")
    ctx.numbers["light_profile"] = result
