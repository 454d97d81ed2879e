"""The stability audit: stiff and extreme cases of the model, the renders and the fits.

A pass must mean something, so every row carries its criterion (``criterion``, shown in
the report's table): a render passes when it is finite and agrees with its
discrete-ordinates twin, or, where the twin omits the scene's panels (a plane-parallel
reference), when it is finite and quiet, its difference from the twin reported beside;
a model case when it raises no floating-point exception and stays finite and within its
bounds; a fit when its MAP is finite, off the prior bounds, and was reached by the
optimiser (the log-posterior rose above the start's and the optimiser converged).
"""

from __future__ import annotations

import time

import numpy as np

from analysis import calibration as cal, constants as C, model
from analysis.calibration import settings as CS
from analysis.model import Geometry
from analysis.corrected.physics import ScenePhysics

from .context import Context
from .parameters import PHYSICAL_PRIORS, near_prior_bound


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
    """Every case's row states its pass criterion (``criterion``) beside its result."""
    renders = [j for j in ctx.study.jobs if j.group == "stability"]
    ctx.progress.info(f"{len(renders)} stiff renders, {len(MODEL_CASES)} x {len(model.ALL_METHODS)} model cases, "
                      f"then a fit on each stiff render")
    rows = [_render_case(ctx, job) for job in renders]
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
                         "criterion": MODEL_CRITERION[corrected],
                         "handling": ("closed-form optical depth, a table clamped to its range, T = exp(-tau) "
                                      "(analysis/corrected.py)" if corrected else
                                      "log-space exponents, relexp() for k d -> 0, masks for pixels outside "
                                      "the haze (analysis/model.py)")})
    rows.extend(fit_stability(ctx))
    ctx.numbers["stability"] = rows


#: Pass criteria of the renders, by what they can be compared against.
RENDER_CRITERION = {
    "twin": "finite, and its image mean consistent with the discrete-ordinates twin's (within "
            "STABILITY_MAX_Z s.e. or REF_REL_TOL relative)",
    "panels": "finite and relative noise <= STABILITY_MAX_REL_NOISE only: its discrete-ordinates twin is a "
              "plane-parallel reference that omits the panels, so the difference is reported, not tested",
    "none": "finite and relative noise <= STABILITY_MAX_REL_NOISE (no reference to compare with)",
}
#: Pass criteria of the model cases (paper's methods, corrected methods).
MODEL_CRITERION = {
    False: "no floating-point exception, every pixel finite and within [0, max(N0, sky)]",
    True: "no floating-point exception, every pixel finite and >= 0",
}
#: Pass criterion of the fits.
FIT_CRITERION = ("a finite MAP (and posterior median) off the prior bounds that the optimiser reached: the log-posterior rose above "
                 "the physical start's (the first, independent-pixel pass), and the optimisers of both passes converged "
                 "(or the L-BFGS-B polish improved on a converged Powell point)")


def _criterion(text: str) -> str:
    """A criterion with the module's constants filled in."""
    for name in ("STABILITY_MAX_Z", "REF_REL_TOL", "STABILITY_MAX_REL_NOISE"):
        text = text.replace(name, f"{globals()[name]:g}")
    return text


def _base_panel_figure(ctx: Context, kind: str) -> str:
    """The agreement stage's measured panel effect for a scene of ``kind`` (same panels):
    the with-minus-without-panels difference of its panel-free pair where it rendered one,
    else its own scene's difference from discrete ordinates on sky and ground pixels, as
    text ('' if neither was measured)."""
    agreement = ctx.numbers.get("agreement") or {}
    for e in agreement.get("panel_effect") or []:
        if e.get("kind") == kind and np.isfinite(e.get("with_minus_without_rel", np.nan)):
            return (f"; the panels' own effect, measured with and without them in another configuration of this "
                    f"view ({e['with']} vs {e['without']}: the base haze, not this case's), is "
                    f"{e['with_minus_without_rel']:+.2%} ± {e['with_minus_without_rel_se']:.2%}; at this case's "
                    f"settings it was not measured")
    for r in agreement.get("rows", []):
        if r.get("kind") == kind and np.isfinite(r.get("mean_rel_diff", np.nan)):
            return (f"; the study's {r['case']}, same panels, measures {r['mean_rel_diff']:+.2%} "
                    f"± {r['mean_rel_diff_se']:.2%} on its sky and ground pixels")
    return ""


def _render_case(ctx: Context, job) -> dict:
    """One stability render: finite, its noise, and against its discrete-ordinates twin
    where that twin is a valid reference (no panels)."""
    case = next(c for c in ctx.study.stability if c["name"] == job.label)
    twin = f"disort:{job.id}"
    panels = bool(ctx.specs[job.id].targets) if job.id in ctx.specs else False
    which = "none" if twin not in ctx.renders else "panels" if panels else "twin"
    row = {"part": "renderer", "case": job.label, "handling": case.get("handling", ""),
           "criterion": _criterion(RENDER_CRITERION[which])}
    if job.id in ctx.failures:
        return row | {"finite": False, "result": ctx.failures[job.id]}
    layers, meta = ctx.read(job.id)
    ref, var = layers[""], layers["var"]
    finite = bool(np.isfinite(ref).all() and np.isfinite(var).all())
    m = float(np.nanmean(ref))
    rel = np.sqrt(np.nanmean(var)) / max(m, 1e-300)
    quiet = rel <= STABILITY_MAX_REL_NOISE
    result = f"mean radiance {m:.4g}, relative noise {rel:.2g}" + (
        "" if quiet else f" (above {STABILITY_MAX_REL_NOISE:g}: too noisy to count as a pass)")
    ok = finite and quiet
    if which != "none":
        d = float(np.nanmean(ctx.read(twin)[0][""]))
        se = float(np.sqrt(np.nansum(var)) / var.size)  # s.e. of the image mean (pixels independent)
        diff = (m - d) / d if d else float("nan")
        result += f"; discrete ordinates {d:.4g} (image means), path tracer {diff:+.2%} ± {se / abs(d):.2%}"
        if which == "panels":
            result += (" against a plane-parallel reference that omits the panels (they darken the field "
                       "around them)" + _base_panel_figure(ctx, job.kind) + ": not a pass test")
        else:
            consistent = bool(abs(m - d) <= REF_REL_TOL * abs(d) or (se > 0 and abs(m - d) <= STABILITY_MAX_Z * se))
            result += f"; {'consistent' if consistent else 'INCONSISTENT'} within {STABILITY_MAX_Z:g} s.e."
            # the twin decides: a noisy render that agrees with it has been measured
            ok = finite and consistent
    return row | {"finite": ok, "time_s": meta.get("wall_time_s"), "result": result}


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
    """The fit on the stiff stability renders: it passes on :data:`FIT_CRITERION`."""
    rows = []
    jobs = [j for j in ctx.study.jobs if j.group == "stability" and j.id in ctx.renders and j.id in ctx.geometry]
    for i, job in enumerate(jobs, 1):
        ctx.progress.step(i, len(jobs), f"stability fit: {job.label}")
        t0 = time.perf_counter()
        try:
            ds = cal.dataset_from_render(ctx.renders[job.id], key=job.label, geometry=ctx.geometry[job.id])
            fit = cal.fit([ds], method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                          max_pixels=ctx.study.calibration.get("max_pixels"), max_steps=STABILITY_FIT_STEPS,
                          name=f"stability {job.label}")
            finite, result = fit_verdict(fit)
        except Exception as exc:  # noqa: BLE001 - the audit reports whatever happens
            finite, result = False, f"{type(exc).__name__}: {exc}"
        rows.append({"part": "fit", "case": job.label, "finite": finite, "time_s": time.perf_counter() - t0,
                     "result": result, "criterion": FIT_CRITERION, "handling": "bounded log-parameters, priors; the MAP is found by "
                                                   "scipy.optimize from several starts (analysis/calibration/sampling.py)"})
    return rows


def fit_verdict(fit: dict) -> tuple[bool, str]:
    """``(passes, result text)`` of one fit result (:func:`analysis.calibration.fit`) on
    :data:`FIT_CRITERION`: a finite MAP, no physical parameter on a prior bound, and a MAP
    the optimiser reached (``map_search``: the log-posterior rose above the start's, and
    the optimiser that found it converged)."""
    ok = all(np.isfinite(np.asarray(v, float)).all() for v in fit["map"].values())
    # the calibration's own flag, on the physical parameters (not the discrepancy scales)
    bound = [k for k, v in fit["params"].items() if v.get("at_prior_bound") and not k.startswith(("s[", "t["))]
    result = "MAP " + ", ".join(f"{k}={np.round(np.asarray(v, float), 4).tolist()}" for k, v in fit["map"].items())
    if bound:  # a fit that ends on a prior bound has not found an answer: not a pass
        ok = False
        result += f"; posterior median on a prior bound: {', '.join(bound)}"
    map_bound = [k for k in _map_at_prior_bound(fit) if k not in bound]
    if map_bound:  # the flag above reads the posterior median; the MAP can sit on a bound alone
        ok = False
        result += f"; MAP on a prior bound: {', '.join(map_bound)}"
    if (any(k.startswith("n0") for k in bound + map_bound)
            and np.all(np.asarray(fit["map"]["n0"], float) < 10 * CS.CAL_N0_PRIOR[0])):  # at the lower bound
        result += ("; N0 on its lower bound is what a scene without stray light gives (at albedo 0 nothing is "
                   "scattered, so the physical N0 is 0): the criterion cannot tell that answer from a fit that "
                   "found none, and fails it")
    search = fit.get("map_search") or {}
    # the two-pass fit (correlated misfit): the first pass searches from the physical start on
    # the independent-pixel posterior; the second starts at its MAP on the tempered posterior
    # (another posterior: its log-posterior is not comparable with the first pass's)
    first = search.get("first_pass") or search
    moved = bool(first) and first["map_logp"] > first["start_logp"]
    converged = bool(first.get("converged")) and bool(search.get("converged"))
    result += (f"; log-posterior {first.get('start_logp', float('nan')):.6g} at the physical start, "
               f"{first.get('map_logp', float('nan')):.6g} at the MAP ({first.get('chosen', '?')}, "
               f"{'converged' if first.get('converged') else 'NOT converged'})")
    if first is not search:
        result += (f"; tempered second pass from that MAP: log-posterior {search.get('map_logp', float('nan')):.6g} "
                   f"at its MAP ({search.get('chosen', '?')}, "
                   f"{'converged' if search.get('converged') else 'NOT converged'}; on the tempered posterior, so not "
                   f"comparable with the first pass's)")
    fixed = [k for k in fit.get("fixed") or [] if k != "a"]
    if fixed:
        result += f"; fixed as not informed by these pixels at all: {', '.join(fixed)}"
    if not moved:  # a MAP equal to its start has not been searched for
        ok = False
        result += "; the MAP is its start: not a pass"
    elif not converged:
        ok = False
        result += "; the optimiser did not converge: not a pass"
    return ok, result


def _map_at_prior_bound(fit: dict) -> list[str]:
    """The free physical parameters whose MAP lies within the calibration's
    ``CAL_PRIOR_BOUND_FRACTION`` of a prior bound (log-space for the log parameters)."""
    out = []
    for key in PHYSICAL_PRIORS:
        entries = [v for k, v in fit["params"].items() if k == key or k.startswith(key + "_")]
        if key not in fit["map"] or not entries or all(v.get("fixed") for v in entries):
            continue
        if near_prior_bound(key, fit["map"][key]):
            out.append(key)
    return out
