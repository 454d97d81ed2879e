"""One fit (emcee, two-pass under the correlated misfit) and the point fit; every scene and
the joint fit, with their checks, are :mod:`.run`."""

from __future__ import annotations

import time
import warnings

import numpy as np

from .. import perception
from . import settings as S
from .datasets import CHANNELS
from .errors import CalibrationInputError, CalibrationWarning, MixedScenesError
from .identifiability import degeneracies, fisher_unidentified, hessian, laplace, structural_fixes
from .correlation import effective_size
from .likelihood import Posterior, Term, subsample
from .parameters import Space, scene_mfp
from .sampling import find_map, run_chain
from .summary import n0_over_white, physical_ratios, ridge_light, summaries


def fit(datasets, *, method: str = "paper", seed: int, max_pixels: int | None = S.CAL_MAX_PIXELS,
        joint_groups: bool = False, burn: int = S.CAL_BURN_STEPS, max_steps: int = S.CAL_MAX_STEPS,
        n_tau: float = S.CAL_N_TAU, check_every: int = S.CAL_CHECK_EVERY, model=None, progress=None,
        name: str = "", misfit: str = S.CAL_MISFIT, residual_fields: dict | None = None) -> dict:
    """Calibrate one set of datasets with shared lambda, delta, N0, a (one result dict).

    ``joint_groups``: one discrepancy scale ``s`` for all image scenes and one for the
    probes, one ``t`` for all perceptual data (the joint fit); otherwise one per dataset.
    ``model``: module with ``radiance``/``display`` (default :mod:`analysis.model`).
    Returns the per-key dict of ``calibration.json`` plus ``"samples"`` (natural units,
    free parameters) for plots. ``misfit``: ``"neff"`` (the two-pass fit: each term's
    log-likelihood tempered by its effective sample size measured at the first MAP,
    :mod:`.correlation`) or ``"independent"`` (independent pixels, one pass).
    """
    if model is None:
        from .. import model
    _check_misfit(misfit, name)
    t_start = time.perf_counter()
    datasets = list(datasets)
    if not datasets:
        raise CalibrationInputError(f"{name or 'fit'}: no datasets", key=name)
    rng = np.random.default_rng(seed)
    white = _shared_white(datasets, name)
    space, terms, n_pixels = _problem(datasets, joint_groups, max_pixels, method, model, rng)
    search: dict = {}
    post, x_map, notes, unidentified, ratios = _identify(datasets, space, terms, n_pixels, name, progress, search)
    correlated = None
    if misfit == "neff":
        correlated = temper(terms, post.full(x_map)[0], method, model, residual_fields)
        if progress:
            progress(f"  {name}: correlated misfit, tempering "
                     f"{ {k: {t: round(v['weight'], 4) for t, v in e.items()} for k, e in correlated.items()} }; MAP again")
        search = {"first_pass": search}
        post, x_map, notes, unidentified, ratios = _identify(datasets, space, terms, n_pixels, name, None,
                                                             search, start=post.full(x_map)[0])
    cov = laplace(hessian(post, x_map), np.array([space.params[i].prior_sd for i in post.free]))
    if progress:
        progress(f"  {name}: sampling {len(post.free)} free parameters")
    chain, conv = run_chain(post, x_map, cov, rng, burn=burn, max_steps=max_steps, n_tau=n_tau,
                            check_every=check_every, progress=progress)
    if not conv["converged"]:
        warnings.warn(f"calibration {name}: chain not converged (n/tau = {conv['n_tau']:.1f}, need {n_tau}; "
                      f"acceptance {conv['acceptance']:.2f})", CalibrationWarning, stacklevel=2)
    out = _result(datasets, space, post, terms, chain, x_map, notes, unidentified, ratios, conv, white, n_pixels,
                  method, seed, time.perf_counter() - t_start)
    out["map_search"] = search
    out["misfit"] = {"model": misfit, "per_dataset": correlated, "note": MISFIT_NOTE[misfit]}
    return out


#: What each misfit model assumes (the result's ``misfit.note``).
MISFIT_NOTE = {
    "neff": "correlated misfit: each term's log-likelihood tempered by n_eff / n_used, n_eff from the 2-D "
            "integrated autocorrelation of the standardized residual field at the first (independent-pixel) MAP "
            "over every valid pixel (analysis/calibration/correlation.py); MAP and emcee on the tempered posterior",
    "independent": "independent pixels (no correlation of the misfit): intervals too narrow where the residual "
                   "is spatially smooth",
}


def _check_misfit(misfit: str, name: str) -> None:
    if misfit not in MISFIT_NOTE:
        raise CalibrationInputError(f"{name or 'fit'}: misfit model {misfit!r}: choose from "
                                    f"{', '.join(map(repr, MISFIT_NOTE))}", key=name)


def temper(terms, theta: np.ndarray, method: str, model, fields: dict | None = None) -> dict:
    """Set every term's tempering weights from the correlation of its standardized residual
    field at ``theta`` (K,) over all its valid pixels (:func:`.correlation.effective_size`);
    returns ``{dataset key: {kind: effective_size record}}``. ``fields``, if given, receives
    each image dataset's relative residual field ``(m - model) / model`` (H, W) at ``theta``."""
    out = {}
    for term in terms:
        ds = term.ds
        mask = ds.valid_mask()
        full = Term(ds, np.flatnonzero(mask.ravel()), term.space, method, model)
        if fields is not None and ds.linear and not ds.is_probe:
            res = full.residuals(theta[None])["linear"][0][0]  # model - m, (n, channels)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.mean(-res / (res + full.m), axis=1)
            grid = np.full(mask.size, np.nan)
            grid[full.flat] = rel
            fields[ds.key] = grid.reshape(mask.shape)
        rec = {}
        for kind, field in full.standardized_fields(theta).items():
            rec[kind] = effective_size(field, mask, int(term.flat.size))
            term.weights[kind] = rec[kind]["weight"]
        out[ds.key] = rec
    return out


def _shared_white(datasets, name: str) -> np.ndarray:
    """The scene white the datasets of one fit share (N0 is shared: so must the light above
    the layer be); :class:`MixedScenesError` if they differ."""
    white = perception.scene_white(datasets[0].params)
    for d in datasets[1:]:
        w = perception.scene_white(d.params)
        if not np.allclose(w, white, rtol=1e-12, atol=0.0):
            raise MixedScenesError(f"{name or 'fit'}: {d.key} has the scene white {w.tolist()}, "
                                   f"{datasets[0].key} {white.tolist()}: a shared N0 needs the same sun and sky",
                                   key=name, whites={datasets[0].key: white.tolist(), d.key: w.tolist()})
    return white


def _problem(datasets, joint_groups: bool, max_pixels, method: str, model, rng, grey_mfp: bool = False):
    """The parameter space and one likelihood term per dataset on its subsampled pixels
    (``grey_mfp``: one lambda for the three channels even where the scenes' mfp differs)."""
    # a grey fit (every dataset's channels are copies of one): one shared n0 and lambda
    grey = all(d.is_grey for d in datasets)
    per_channel = not grey and not grey_mfp and any(len(set(scene_mfp(d.params).tolist())) > 1 for d in datasets)
    group = (lambda d: "probe" if d.is_probe else "images") if joint_groups else (lambda d: d.key)
    space = Space(datasets, per_channel,
                  lin_groups={d.key: group(d) for d in datasets if d.linear},
                  perc_groups={d.key: group(d) for d in datasets if d.perceptual}, grey=grey)
    terms, n_pixels = [], {}
    for d in datasets:
        flat = subsample(d.valid_mask(), max_pixels, rng)
        if flat.size == 0:
            raise CalibrationInputError(f"{d.key}: no valid pixels", key=d.key)
        n_pixels[d.key] = {"used": int(flat.size), "valid": int(d.valid_mask().sum())}
        terms.append(Term(d, flat, space, method, model))
    return space, terms, n_pixels


def _identify(datasets, space: Space, terms, n_pixels: dict, name: str, progress, search=None, start=None):
    """The posterior with what the data cannot constrain structurally fixed, its MAP, and
    the physical parameters the Fisher information at the MAP leaves near the prior (not
    identified: they stay free and are sampled over their prior,
    :func:`~.identifiability.fisher_unidentified`): ``(post, x_map, fixed notes, not-identified
    notes, fisher ratios)``; ``search`` (a dict) receives :func:`~.sampling.find_map`'s record;
    ``start`` (full theta): where the MAP search starts (default the reference)."""
    notes = structural_fixes(datasets, space)
    post = Posterior(terms, space, {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref)
                                    for n in notes})
    if progress:
        progress(f"  {name}: {len(space.names)} parameters, fixed {sorted(notes)}, pixels "
                 f"{ {k: v['used'] for k, v in n_pixels.items()} }; finding the MAP")
    x_map = find_map(post, (post.base if start is None else start)[post.free], search)
    unidentified, ratios = fisher_unidentified(post, x_map)
    if unidentified and progress:
        progress(f"  {name}: not identified by the Fisher information (sampled over the prior): {sorted(unidentified)}")
    for n, note in (notes | unidentified).items():
        if n != "a":  # a is held by design (a display preference), not for want of data
            warnings.warn(f"calibration {name}: {n} {note}", CalibrationWarning, stacklevel=3)
    return post, x_map, notes, unidentified, ratios


def _result(datasets, space, post, terms, chain, x_map, notes, unidentified, ratios, conv, white, n_pixels, method,
            seed, wall) -> dict:
    """The JSON-ready result of one fit (see :func:`fit`)."""
    summ = summaries(space, post, chain, x_map, notes, unidentified)
    nat_map = space.natural(post.full(x_map))[0]
    free_names = [space.names[i] for i in post.free]
    corr = np.corrcoef(chain.T) if len(free_names) > 1 else np.ones((1, 1))
    degenerate = degeneracies(free_names, corr, summ)
    n0_w = n0_over_white(space, summ, white)
    return {
        "kind": "+".join(sorted({d.kind for d in datasets})),
        "inputs": [p for d in datasets for p in d.inputs],
        "method": method,
        "seed": seed,
        "params": summ,
        "map": {"mfp": nat_map[space.mfp_idx].tolist(), "delta": float(nat_map[space.index["delta"]]),
                "n0": nat_map[space.n0_idx].tolist(), "a": float(nat_map[space.index["a"]])},
        # the posterior medians as one parameter set (the report and recommended.json ship CAL_SHIPPED_SET)
        "median": {"mfp": [summ[space.names[i]]["median"] for i in space.mfp_idx],
                   "delta": float(summ["delta"]["median"]), "n0": [summ[space.names[i]]["median"] for i in space.n0_idx],
                   "a": float(summ["a"]["median"])},
        "fixed": sorted(notes),
        "not_identified": sorted(unidentified),
        "fisher_ratio": ratios,
        "correlation": {"names": free_names, "matrix": corr.tolist()},
        "degenerate": degenerate,
        "convergence": conv,
        # where N0 and delta trade along a ridge, the light at its depth is what the pixels fix
        "ridge_light": ridge_light(space, post, chain, x_map, conv.get("ridge_depth_m", [])),
        "white": white.tolist(),
        "n0_over_white": n0_w[S.CAL_SHIPPED_SET],
        "n0_over_white_interval": {q: n0_w[q] for q in ("p16", "p84", "map")},
        "physical": physical_ratios(space, summ, datasets[0].params, white),
        "pixels": n_pixels,
        "subsample": "stratified: one pixel per run of n_valid/max_pixels valid pixels (raster order), "
                     "jittered by the seeded generator",
        "likelihood": {"linear": "Gaussian, var = MC var + (s * model)^2 + floor; one channel for a grey "
                                 "dataset, else three with a diagonal covariance",
                       "perceptual": f"Gaussian per CIELAB component (L* only for a grey dataset), var = "
                                     f"{S.CAL_PERCEPTUAL_SIGMA_DE}^2 + t^2 (CIELAB units); one display model "
                                     "(docs/PHYSICS.md 3.6): CIELAB relative to the scene white W of the "
                                     "reference m / W and of the radiance the model's display shows, "
                                     "display / W (the haze colour (9) shown as the stray radiance it stands "
                                     "for; a fixed, a display preference)",
                       "grey": {d.key: d.is_grey for d in datasets},
                       "n_values": int(sum(t.n_values for t in terms))},
        "log_prob_evals_per_s": post.n_evals / post.eval_time if post.eval_time > 0 else None,
        "wall_time_s": wall,
        "samples": {"names": free_names, "values": space.natural(post.full(chain))[:, post.free]},
    }


def map_fit(datasets, *, method: str, seed: int, max_pixels: int | None = S.CAL_MAX_PIXELS, model=None,
            starts=(), physical_start: bool = True, grey_mfp: bool = False) -> dict:
    """The MAP of one set of datasets (no emcee): the point fit that compares forms of the
    model with equal freedom.

    Only the structural fixes apply (they depend on the data, never on the form), so two
    methods fitted to the same datasets with the same ``seed`` (same pixels) have the same
    free parameters and their maximum log-likelihoods compare directly. ``model``: a
    module (or object) with the attributes :class:`BatchModel` uses, whose ``METHODS``
    holds ``method`` (default :mod:`analysis.model`). ``starts``: further start points
    (dicts of natural ``mfp``, ``delta``, ``n0``, ``a``, scalars or per channel; missing
    ones and the discrepancy scales at their reference) beside the physical start; the
    best MAP of all is kept (the posterior can have several maxima); ``physical_start``
    False leaves the physical start out (a caller that has tried it already). ``grey_mfp``
    True fits one lambda for all channels where the scenes' mfp differs per channel (which
    otherwise gives ``mfp_r, mfp_g, mfp_b``): the grey shader's fit of a chromatic haze,
    whose physical start is the channel-mean mfp. Returns ``{"params": HazeParams dict,
    "log_like": float, "free": [names], "fixed": [names], "n_values": int, "pixels": {key: used}}``.
    """
    if model is None:
        from .. import model
    datasets = list(datasets)
    rng = np.random.default_rng(seed)
    space, terms, n_pixels = _problem(datasets, False, max_pixels, method, model, rng, grey_mfp=grey_mfp)
    notes = structural_fixes(datasets, space)
    ref = {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref) for n in notes}
    post = Posterior(terms, space, ref)
    cands = [post.base.copy()] * bool(physical_start) + [_theta_of(space, post.base, st) for st in starts]
    if not cands:
        raise CalibrationInputError("map_fit: no start point", key="")
    maps = [find_map(post, th[post.free]) for th in cands]
    lnp = [float(post(x[None])[0]) for x in maps]
    best = int(np.argmax(lnp))
    x_map = maps[best]
    nat = space.natural(post.full(x_map))[0]
    given = best + 1 - int(physical_start)  # 1-based index into starts; 0 is the physical start
    return {"start": "the physical start" if given == 0 else f"given start {given}",
            "params": {"mfp": nat[space.mfp_idx].tolist(), "delta": float(nat[space.index["delta"]]),
                       "n0": nat[space.n0_idx].tolist(), "a": float(nat[space.index["a"]])},
            "log_like": float(post.loglike(x_map[None])[0]), "free": [space.names[i] for i in post.free],
            "fixed": sorted(notes), "n_values": int(sum(t.n_values for t in terms)),
            "pixels": {k: v["used"] for k, v in n_pixels.items()}}


def _theta_of(space: Space, base: np.ndarray, values: dict) -> np.ndarray:
    """``base`` (sampling coordinates) with the natural ``values`` put in, clipped into the
    prior box; per-channel names (``mfp_r``) take the channel's value."""
    theta = base.copy()
    for name, i in space.index.items():
        key, _, ch = name.partition("_")
        if key not in values or name.startswith(("s[", "t[")):
            continue
        v = np.atleast_1d(np.asarray(values[key], dtype=np.float64))
        v = float(v[CHANNELS.index(ch)] if ch and v.size == 3 else v.mean())
        lo, hi = space.lo[i], space.hi[i]
        theta[i] = np.clip(space.params[i].to_theta(v), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    return theta
