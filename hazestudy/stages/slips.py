"""The paper's known slips, each measured: the printed form against the corrected one,
each fitted to the scene on its own (fits of equal freedom)."""

from __future__ import annotations

import numpy as np

from analysis import metrics, model, report as R
from analysis.calibration import settings as CS
from analysis.calibration.datasets import load_dataset
from analysis.calibration.fit import map_fit
from analysis.model import HazeParams
from analysis.slips import MODEL_WITH_VARIANTS, sign_test

from .context import Context

#: Rays within this sine of the horizon (about 3 deg) count as neither looking up nor
#: down when the sign slip is measured [1].
LEVEL_SIN_PHI = 0.05

#: Two refits of equal freedom are indistinguishable on a scene when their maximum
#: log-likelihoods differ by less than this (a likelihood ratio below e; with equal
#: parameter counts, an AIC difference below 2) [1].
EQUAL_FIT_DLNL = 1.0

#: Pixels per scene of each point fit (at most; the calibration's stratified subsample):
#: the references are converged, so a point fit needs no more, and each scene takes
#: about twelve of them [1].
SLIP_MAX_PIXELS = CS.CAL_MAX_PIXELS

#: Significance level of the sign test across scenes [1].
SIGN_TEST_ALPHA = 0.05
#: A refit parameter within this log-distance of a prior bound sits on it [1].
PRIOR_BOUND_RTOL = 1e-3

#: The paper's slips: (name, the corrected form, the printed form), forms named as in
#: :data:`analysis.slips.MODEL_WITH_VARIANTS` ``.METHODS``.
SLIPS = (("sign of dz along the ray (section 4)", "paper", "paper, printed sign"),
         ("1/lambda weight of (7)", "exact", "exact, no 1/lambda weight"))

#: How the table names each form.
FORM_LABELS = {"paper": "paper (physical sign)", "exact": "exact (with 1/lambda)",
               "paper, printed sign": "paper, printed sign", "exact, no 1/lambda weight": "exact, no 1/lambda weight"}


def slips(ctx: Context) -> None:
    """Evidence on the paper's printed sign and normalisation, and on the profile shape.

    Every form (corrected and printed) is fitted to each scene's linear radiance on its
    own (the calibration's MAP, :func:`analysis.calibration.fit.map_fit`: same pixels,
    same free parameters) and scored with its own fit; the score at the joint set fitted
    for the corrected form is kept beside it (``*_shared``)."""
    rows = []
    max_pixels = min(int(ctx.study.calibration.get("max_pixels") or SLIP_MAX_PIXELS), SLIP_MAX_PIXELS)
    for job in ctx.study.scene_jobs():
        if job.id not in ctx.geometry:
            continue
        layers, _ = ctx.read(job.id)
        ref = layers[""]
        e = ctx.numbers["evaluation"][job.id]
        shared = HazeParams.from_dict(e[e["shown"]])
        rows += scene_rows(job.label, ctx.renders[job.id], ref, ctx.geometry[job.id], shared, ctx.study.seed,
                           max_pixels)
    weights = misfit_weights(rows, (ctx.numbers.get("calibration") or {}).get("scenes") or {})
    ctx.numbers["slips"] = {
        "variants": rows, "verdicts": slip_verdicts(rows, ctx.numbers.get("light_profile") or {}, weights),
        "misfit_weights": weights,
        "method": ("each form fitted to each scene's linear radiance on its own (MAP of the calibration's "
                   f"likelihood, no emcee; at most {max_pixels} pixels, the same for every form; only the "
                   "structurally fixed parameters fixed, so every form has the same free parameters); "
                   "a form is worse on a scene when its maximum log-likelihood is lower by at least "
                   f"{EQUAL_FIT_DLNL:g}, indistinguishable within it, after each scene's difference is tempered "
                   "by the effective sample size of its pixels (the calibration's correlated-misfit weight n_eff / "
                   "n_used of its linear term, for the refits' pixel count: section 2c); across scenes an exact "
                   f"one-sided sign test at {SIGN_TEST_ALPHA:g}")}


def misfit_weights(rows: list[dict], fits: dict) -> dict:
    """Per scene, the tempering weight ``n_eff / n_used`` of its linear term for the refits'
    pixel count: ``1 / (1 + f (A - 1))`` with the correlation area ``A`` the scene's own
    calibration measured (:func:`analysis.calibration.correlation.effective_size`) and
    ``f = n_used / n_valid``; 1 (independent pixels) where the calibration has no such record."""
    out = {}
    for r in rows:
        scene = r["scene"]
        if scene in out:
            continue
        rec = ((((fits.get(scene) or {}).get("misfit") or {}).get("per_dataset") or {}).get(scene) or {}).get("linear")
        used = (r["refit"].get("pixels") or {}).get(scene)
        if not rec or not used:
            out[scene] = 1.0
            continue
        frac = used / max(rec["n_valid"], 1)
        out[scene] = float(min(1.0, 1.0 / (1.0 + frac * (rec["area_px"] - 1.0))))
    return out


def scene_rows(label: str, path, ref: np.ndarray, geom, shared: HazeParams, seed: int, max_pixels) -> list[dict]:
    """One row per form of the model on one scene (its render ``path``, reference image
    ``ref``, geometry ``geom``): the form's MAP refit and the median |relative error| of
    the refitted image looking up, down and over every pixel that enters the haze, and
    the same at the ``shared`` set (``*_shared``). Empty where no ray enters the haze."""
    seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    if not seg.entered.any():
        return []
    masks = {"up": seg.entered & (geom.sin_phi > LEVEL_SIN_PHI),
             "down": seg.entered & (geom.sin_phi < -LEVEL_SIN_PHI), "haze": seg.entered}
    ds = load_dataset(label, [path], geometry=geom, perceptual=False)
    fit = lambda form, starts, physical=True: map_fit(  # noqa: E731
        [ds], method=form, seed=seed, max_pixels=max_pixels, model=MODEL_WITH_VARIANTS, starts=starts,
        physical_start=physical)
    # first from the physical start and the shared set, then each form of a slip again from
    # its partner's MAP (N0 as it is, the same light on the surfaces, and rescaled to the
    # same stray light: the unweighted form's N0 is the weighted one's / lambda), so that
    # no form loses for want of a start
    first = {form: fit(form, [shared.as_dict()]) for form in FORM_LABELS}
    fits = dict(first)
    for _, fixed, printed in SLIPS:
        for form, partner in ((fixed, printed), (printed, fixed)):
            st = dict(first[partner]["params"])
            scale = _n0_scale(form, partner, np.asarray(st["mfp"], float))
            starts = [st | {"n0": (np.asarray(st["n0"], float) * scale).tolist()}] + ([st] if np.any(scale != 1) else [])
            again = fit(form, starts, physical=False)
            if again["log_like"] > fits[form]["log_like"]:
                fits[form] = again | {"start": f"from the MAP of {partner!r}"}
    rows = []
    for form, name in FORM_LABELS.items():
        m = MODEL_WITH_VARIANTS.METHODS[form]
        row = {"scene": label, "variant": name, "form": form, "refit": fits[form]}
        for tag, p in (("", HazeParams.from_dict(fits[form]["params"])), ("_shared", shared)):
            rel = np.nanmean(metrics.relative_error(model.method_radiance(m, geom, p), ref), -1)
            row |= {f"rel_median_{k}{tag}": metrics.robust_summary(rel, mask)["median"] for k, mask in masks.items()}
        rows.append(row)
    return rows


def _n0_scale(form: str, partner: str, mfp: np.ndarray) -> np.ndarray:
    """The factor on the partner's N0 that gives ``form`` the same stray light (only the
    1/lambda weight changes it: the unweighted integral is lambda times the weighted)."""
    unweighted = "exact, no 1/lambda weight"
    if form == unweighted and partner != unweighted:
        return 1.0 / mfp
    if partner == unweighted and form != unweighted:
        return mfp
    return np.ones_like(mfp)


def _on_prior_bound(refit: dict) -> str:
    """Which of a refit's mean free path and delta sit on their prior bounds ('' if none)."""
    out = []
    for name, (lo, hi) in (("mfp", CS.CAL_MFP_PRIOR_M), ("delta", CS.CAL_DELTA_PRIOR_PER_M)):
        if name not in (refit.get("params") or {}):
            continue
        v = np.asarray(refit["params"][name], float)
        if np.any(np.abs(np.log(v / lo)) < PRIOR_BOUND_RTOL) or np.any(np.abs(np.log(v / hi)) < PRIOR_BOUND_RTOL):
            out.append(f"{name} = {R.fmt(float(np.mean(v)))}")
    return ", ".join(out)


def slip_verdicts(rows: list[dict], profiles: dict, weights: dict | None = None) -> list[dict]:
    """A verdict per slip from the refits: per scene the printed form is worse, better or
    indistinguishable (maximum log-likelihoods, :data:`EQUAL_FIT_DLNL`); across the scenes
    that tell them apart, 'confirmed' where the one-sided sign test gives p <=
    :data:`SIGN_TEST_ALPHA` for "worse", 'refuted' for "better", 'absorbed by the refit'
    where no scene tells them apart, else 'not significant' (with n scenes the smallest
    attainable p is 2^-n). The profile shape of (5)/(6) from the probes' diffuse field in
    the asymptotic regime (albedo 1 should give a linear profile). ``weights``: per scene the
    factor on its log-likelihood difference (the correlated misfit's tempering,
    :func:`misfit_weights`; absent: 1, independent pixels)."""
    weights = weights or {}
    out = []
    for name, fixed, printed in SLIPS:
        by_scene = {}
        for r in rows:
            if r.get("form") in (fixed, printed):
                by_scene.setdefault(r["scene"], {})[r["form"]] = r
        d_lnl, rel, bounded = {}, {}, {}
        for scene, forms in by_scene.items():
            if fixed in forms and printed in forms:
                on_bound = {FORM_LABELS[f]: b for f in (fixed, printed) if (b := _on_prior_bound(forms[f]["refit"]))}
                if on_bound:  # a fit stuck on a prior bound is no maximum of the likelihood to compare
                    bounded[scene] = on_bound
                    continue
                d_lnl[scene] = weights.get(scene, 1.0) * (forms[printed]["refit"]["log_like"]
                                                          - forms[fixed]["refit"]["log_like"])
                rel[scene] = (forms[fixed]["rel_median_haze"], forms[printed]["rel_median_haze"])
        worse = sum(d <= -EQUAL_FIT_DLNL for d in d_lnl.values())
        better = sum(d >= EQUAL_FIT_DLNL for d in d_lnl.values())
        test = sign_test(worse, worse + better)
        if not d_lnl:
            verdict = "no evidence"
        elif worse + better == 0:
            verdict = ("indistinguishable: no scene tells the forms apart at its effective sample size"
                       if any(w < 1.0 for w in weights.values()) else "absorbed by the refit")
        elif test["p_worse"] <= SIGN_TEST_ALPHA:
            verdict = "confirmed"
        elif test["p_better"] <= SIGN_TEST_ALPHA:
            verdict = "refuted"
        elif test["p_min"] > SIGN_TEST_ALPHA:
            verdict = "undecided: too few scenes tell the forms apart for the sign test"
        else:
            verdict = "not significant"
        span = ", ".join(f"{k} {v:+.3g}" for k, v in d_lnl.items()) or "—"
        evidence = (f"refitted, the printed form is worse in {worse}, better in {better} and indistinguishable "
                    f"(|Δ ln L| < {EQUAL_FIT_DLNL:g}) in {len(d_lnl) - worse - better} of {len(d_lnl)} scenes "
                    f"(Δ ln L, printed − corrected, tempered by each scene's effective sample size: {span}); ")
        tied = [k for k, v in d_lnl.items() if abs(v) < EQUAL_FIT_DLNL]
        if tied and "1/lambda" in name:
            evidence += (f"where the forms are indistinguishable ({', '.join(tied)}) the refit's N0 absorbs the "
                         "factor lambda the weight makes (N0' = N0 / lambda gives the same image where N0 lights "
                         "nothing else in view); ")
        if bounded:
            evidence += ("left out, a refit on a prior bound (no maximum of the likelihood): "
                         + "; ".join(f"{k} ({', '.join(f'{f}: {b}' for f, b in v.items())})" for k, v in bounded.items())
                         + "; ")
        scenes_n = f"{test['n']} scene{'s' if test['n'] != 1 else ''}"
        evidence += (f"{test['test']} for 'worse': p = {test['p_worse']:.4g} over the {scenes_n} that tell "
                     f"the forms apart (the smallest p {scenes_n} can give is {test['p_min']:.4g})"
                     if test["n"] else "no scene tells the forms apart: no sign test")
        out.append({"slip": name, "verdict": verdict, "evidence": evidence, "sign_test": test,
                    "delta_log_like": d_lnl, "rel_median_haze": rel, "on_prior_bound": bounded})
    for key, f in profiles.items():
        alb = np.atleast_1d(np.asarray(f["albedo"], float))
        a = f.get("asymptotic")
        if np.all(alb >= 1.0) and a:
            verdict = {"linear": "confirmed", "exponential": "refuted"}.get(a["better"], "undecided")
            out.append({"slip": f"(5) gives a linear, not exponential, profile at albedo 1 ({key})", "verdict": verdict,
                        "evidence": (f"{a['better']} on {a['field']} at depths {a['depth_min_m']:g}-"
                                     f"{a['depth_max_m']:g} m ({a['n_depths']} depths, {a['regime']}): largest "
                                     f"relative residual {a['lin_max_rel_resid']:.3g} linear, "
                                     f"{a['exp_max_rel_resid']:.3g} exponential; a shape fits where "
                                     f"{a['fit_test']}")})
    return out
