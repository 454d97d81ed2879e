"""The stability audit: stiff and extreme cases of the model, the renders and the fits."""

from __future__ import annotations

import time

import numpy as np

from analysis import calibration as cal, constants as C, model
from analysis.model import Geometry
from analysis.corrected.physics import ScenePhysics

from .context import Context


def _fan_geometry(h: float, eye_z: float, n: int = 181, distance: float = np.inf):
    """A synthetic geometry: one ray per view elevation from -90 to +90 degrees, ground
    below (distance to the ground for rays going down), sky above."""
    phi = np.radians(np.linspace(-90.0, 90.0, n))
    s = np.sin(phi)
    with np.errstate(divide="ignore"):
        to_ground = np.where(s < 0, eye_z / -s, np.inf)
    dist = np.minimum(to_ground, distance)
    sky = ~np.isfinite(dist)
    with np.errstate(invalid="ignore"):  # inf * 0 on sky rays, masked by np.where
        z_hit = np.where(sky, np.nan, np.where(dist == to_ground, 0.0, eye_z + dist * s))
    view = np.stack([np.cos(phi), np.zeros(n), s], -1)  # toward the sun's azimuth (the aureole)
    normal = np.where(sky[:, None], 0.0, np.array([0.0, 0.0, 1.0]))
    return Geometry(layer_top=h, eye_z=eye_z, sin_phi=s[None, :], distance=dist[None, :],
                    surface_z=z_hit[None, :],
                    albedo=np.where(sky[..., None], 0.0, C.GROUND_ALBEDO)[None, :, :] * np.ones((1, n, 3)),
                    sky=sky[None, :], sky_radiance=np.full(3, C.SKY_RADIANCE), view_dir=view[None], normal=normal[None])


#: Stiff and extreme cases of the model: (name, layer top h, eye height, params change).
MODEL_CASES = [
    ("layer optical thickness 1000", 1000.0, 10.0, {"mfp": 1.0}),
    ("lambda = 1e-6 h (tiny)", 100.0, 20.0, {"mfp": 1e-4}),
    ("lambda = 1e6 h (huge)", 100.0, 20.0, {"mfp": 1e8}),
    ("eye exactly at the layer top", 100.0, 100.0, {}),
    ("eye 1e-9 m below the top", 100.0, 100.0 - 1e-9, {}),
    ("k = 1/lambda - delta sin(phi) = 0 (delta = 1/lambda, looking up)", 100.0, 20.0, {}),
    ("d -> 0 (object 1e-9 m away)", 100.0, 20.0, {"distance": 1e-9}),
    ("dz of 10^4 mean free paths", 1e5, 1.0, {"mfp": 10.0}),
    ("grazing sun (N0 from 1 deg elevation)", 100.0, 20.0, {"n0_scale": np.sin(np.radians(1.0))}),
]


def stability(ctx: Context) -> None:
    rows = []
    for job in [j for j in ctx.study.jobs if j.group == "stability"]:
        case = next(c for c in ctx.study.stability if c["name"] == job.label)
        row = {"part": "renderer", "case": job.label, "handling": case.get("handling", "")}
        if job.id in ctx.failures:
            row.update({"finite": False, "result": ctx.failures[job.id]})
        else:
            layers, meta = ctx.read(job.id)
            ref, var = layers[""], layers["var"]
            finite = bool(np.isfinite(ref).all() and np.isfinite(var).all())
            rel = np.sqrt(np.nanmean(var)) / max(float(np.nanmean(ref)), 1e-300)
            twin = f"disort:{job.id}"
            agree, checked, consistent = "", False, True
            if twin in ctx.renders:
                det = ctx.read(twin)[0][""]
                m, d = float(np.nanmean(ref)), float(np.nanmean(det))
                agree = f"; discrete ordinates {d:.4g} (image means"
                # target panels darken the field around them (section 1b): no test with panels
                if not ctx.specs[job.id].targets:
                    checked = True
                    se = float(np.sqrt(np.nansum(var)) / var.size)  # s.e. of the image mean (pixels independent)
                    consistent = bool(abs(m - d) <= REF_REL_TOL * abs(d) or (se > 0 and abs(m - d) <= STABILITY_MAX_Z * se))
                    agree += f"; {'consistent' if consistent else 'INCONSISTENT'} within {STABILITY_MAX_Z:g} s.e."
                agree += ")"
            # a render whose noise swamps its mean decides nothing: it does not pass unless its twin confirms it
            ok = finite and consistent and (rel <= STABILITY_MAX_REL_NOISE or checked)
            row.update({"finite": ok, "time_s": meta.get("wall_time_s"),
                        "result": f"mean radiance {float(np.nanmean(ref)):.4g}, relative noise {rel:.2g}"
                                  + ("" if rel <= STABILITY_MAX_REL_NOISE else
                                     f" (above {STABILITY_MAX_REL_NOISE:g}: too noisy to count as a pass)") + agree})
        rows.append(row)
    for name, h, eye_z, change in MODEL_CASES:
        base = model.physical_params({})
        mfp = change.get("mfp", float(base.mfp[0]))
        p = model.HazeParams(mfp=np.full(3, mfp), delta=1.0 / mfp, n0=base.n0 * change.get("n0_scale", 1.0), a=base.a)
        physics = _case_physics(h, mfp, change)
        geom = _fan_geometry(h, eye_z, distance=change.get("distance", np.inf))
        for method in model.ALL_METHODS:
            corrected = method in model.CORRECTED_METHODS
            rows.append({"part": "model", "case": f"{name} [{method}]",
                         **_model_case(geom, physics if corrected else p, method, corrected),
                         "handling": ("closed-form optical depth, a table clamped to its range, T = exp(-tau) "
                                      "(analysis/corrected.py)" if corrected else
                                      "log-space exponents, relexp() for k d -> 0, masks for pixels outside "
                                      "the haze (analysis/model.py)")})
    rows.extend(fit_stability(ctx))
    ctx.numbers["stability"] = rows


def _case_physics(h: float, mfp: float, change: dict) -> ScenePhysics:
    """The scene physics of a stiff model case (defaults elsewhere; a grazing sun for the
    case that scales N0 by the sine of 1 degree)."""
    sun = np.degrees(np.arcsin(change["n0_scale"])) if "n0_scale" in change else C.SUN_ELEVATION_DEG
    return ScenePhysics.from_scene_params({
        "mfp": [mfp] * 3, "albedo": [C.ALBEDO] * 3, "g": C.HG_G, "h": h, "profile": C.PROFILE,
        "scale_height": C.SCALE_HEIGHT_M, "edge_width": C.EDGE_WIDTH_M, "sun_elevation": sun,
        "sun_azimuth": C.SUN_AZIMUTH_DEG, "sun_irradiance": C.SUN_IRRADIANCE, "sky_radiance": [C.SKY_RADIANCE] * 3,
        "ground_albedo": [C.GROUND_ALBEDO] * 3})


def _model_case(geom, params, method: str, corrected: bool) -> dict:
    """One method on one stiff geometry with floating-point exceptions raised: it passes
    when every pixel is finite and within its bounds ([0, max(N0, sky)] for the paper's
    methods, whose light never exceeds N0; >= 0 for a corrected method, whose aureole
    toward the sun may)."""
    t0 = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
            img = model.radiance(geom, params, method)
            disp = img if corrected else model.display(geom, params, method)
    except FloatingPointError as exc:
        return {"finite": False, "time_s": time.perf_counter() - t0, "result": f"floating-point exception: {exc}"}
    dt = time.perf_counter() - t0
    finite = bool(np.isfinite(img).all() and np.isfinite(disp).all())
    if corrected:
        ok, bounds = finite and bool((img >= 0).all()), "[0, inf)"
    else:
        bound = max(float(np.max(params.n0)), float(np.max(geom.sky_radiance)))
        ok, bounds = finite and bool((img >= 0).all()) and bool((img <= bound * (1 + 1e-12)).all()), "[0, max(N0, sky)]"
    return {"finite": ok, "time_s": dt,
            "result": f"range [{np.min(img):.3g}, {np.max(img):.3g}], {'within' if ok else 'OUTSIDE'} {bounds}"}


#: A stability render whose mean relative noise exceeds this has not been measured: it
#: does not count as a pass, unless its discrete-ordinates twin confirms its mean [1].
STABILITY_MAX_REL_NOISE = 0.5


#: A stability render agrees with its discrete-ordinates twin when their image means
#: differ by at most this many standard errors of the render's mean [1] ...
STABILITY_MAX_Z = 4.0


#: ... or by at most this fraction of the twin's mean (the solver's accuracy) [1].
REF_REL_TOL = 1e-4


#: Chain length of the fits in the stability audit (they test finiteness, not precision).
STABILITY_FIT_STEPS = 300


def fit_stability(ctx: Context) -> list[dict]:
    """The fit on the stiff stability renders: a MAP fit must end finite."""
    rows = []
    for job in [j for j in ctx.study.jobs if j.group == "stability" and j.id in ctx.renders and j.id in ctx.geometry]:
        t0 = time.perf_counter()
        try:
            ds = cal.dataset_from_render(ctx.renders[job.id], key=job.label, geometry=ctx.geometry[job.id])
            fit = cal.fit([ds], method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                          max_pixels=ctx.study.calibration.get("max_pixels"), max_steps=STABILITY_FIT_STEPS)
            finite = all(np.isfinite(np.asarray(v, float)).all() for v in fit["map"].values())
            # the calibration's own flag, on the physical parameters (not the discrepancy scales)
            bound = [k for k, v in fit["params"].items() if v.get("at_prior_bound") and not k.startswith(("s[", "t["))]
            result = "MAP " + ", ".join(f"{k}={np.round(np.asarray(v, float), 4).tolist()}" for k, v in fit["map"].items())
            if bound:  # a fit that ends on a prior bound has not found an answer: not a pass
                finite = False
                result += f"; on a prior bound: {', '.join(bound)}"
        except Exception as exc:  # noqa: BLE001 - the audit reports whatever happens
            finite, result = False, f"{type(exc).__name__}: {exc}"
        rows.append({"part": "fit", "case": job.label, "finite": finite, "time_s": time.perf_counter() - t0,
                     "result": result, "handling": "bounded log-parameters, priors; the MAP is found by "
                                                   "scipy.optimize from several starts (analysis/calibration/sampling.py)"})
    return rows
