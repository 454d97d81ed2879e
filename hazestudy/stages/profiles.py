"""The light profile N(dz) at the probe against the paper's exponential (6)."""

from __future__ import annotations

import numpy as np

from analysis import disort, figures, model
from analysis.corrected.physics import ScenePhysics
from analysis.profile import EDGE_MFP, asymptotic_depths, fit_asymptotic, fit_profile, probe_profile

from hazestudy.infra import paths
from .context import Context


def diffuse_profile(params: dict, depth: np.ndarray) -> np.ndarray:
    """The discrete-ordinates diffuse mean radiance N(dz) (fluence / 4 pi without the
    direct sun, noise free) at depths ``depth`` [m] below the top of the scene ``params``,
    (n, 3)."""
    phys = ScenePhysics.from_scene_params(params)
    z = phys.layer_top - np.asarray(depth, float)
    return np.stack([disort.solve(phys.slab(c)).mean_intensity(phys.tau_of_z(z, c))[0] for c in range(3)], -1)


def light_profiles(ctx: Context) -> None:
    """N(dz) from every probe render: exponential and linear fits, delta against the
    physics (1/lambda and the diffusion sigma_tr), all against the physical lambda of
    the scene (1/sigma_t), never a fitted one; and the test of (5) on the diffuse field
    in the asymptotic regime (``asymptotic``)."""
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
                    "n_err": n_err.tolist(),
                    "delta_definition": ("exponential fit (log-linear) of the probe's N including the direct sun, "
                                         f"all {len(depth)} depths {depth.min():g}-{depth.max():g} m"),
                    "deep_delta_definition": (f"the same fit at depths >= {EDGE_MFP:g} lambda = {EDGE_MFP * mfp:g} m"),
                    "direct_sun_fraction": (np.mean(prof["direct_sun"], -1) / np.mean(n, -1)).tolist()})
        h = float(p["h"])
        deep = asymptotic_depths(h, mfp)
        if deep.size:
            a = fit_asymptotic(deep, diffuse_profile(p, deep))
            a.update({"field": "the discrete-ordinates diffuse N (direct sun excluded)",
                      "regime": f">= {EDGE_MFP:g} lambda below the top and above the ground, ground albedo "
                                f"{np.mean(p['ground_albedo']):g}",
                      "ground_albedo": p["ground_albedo"],
                      "delta_over_inv_mfp": a["delta"] * mfp,
                      "delta_over_sigma_tr": a["delta"] / sigma_tr if sigma_tr > 0 else float("nan"),
                      "definition": (f"exponential fit (log-linear) of the diffuse N at {a['n_depths']} depths "
                                     f"{a['depth_min_m']:g}-{a['depth_max_m']:g} m")})
            fit["asymptotic"] = a
        result[job.label] = fit
        series[job.label] = (n.mean(-1) if n.ndim > 1 else n, n_err.mean(-1) if n_err.ndim > 1 else n_err)
        fits[f"{job.label}: exp fit"] = (lambda z, f=fit: f["n0"] * np.exp(-f["delta"] * z))
        fits[f"{job.label}: linear fit"] = (lambda z, f=fit: f["lin_c0"] - f["lin_c1"] * z)
    if result:
        path = figures.profile(out_fig / "light_profile.png", "light profile inside the layer", depth, series, fits)
        ctx.figures["light_profile"] = (path, "Mean radiance N against depth below the top (probe, direct sun "
                                              "included), with each probe's exponential (6, solid) and linear "
                                              "(dashed) fits in its colour, over all depths",
                                        "analysis.figures.profile")
    ctx.numbers["light_profile"] = result
