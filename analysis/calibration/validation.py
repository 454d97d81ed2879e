"""Held-out validation of the calibration's fits and the fits per viewing regime.

Point fits (MAP, no emcee) on part of the data, scored on the rest:

* per-scene fits: k-fold over spatial blocks. The image is cut into
  ``k x k`` blocks (``k``: the ``holdout_blocks`` setting, default ``CAL_HOLDOUT_BLOCKS``) (rows x columns; fewer where the
  image is smaller, a probe's rows are its depths), block ``(i, j)`` goes to fold
  ``(i + j) mod k`` (a Latin square: every fold holds one
  block in every block row and column, the folds are disjoint and cover every valid
  pixel). Each fold is fitted on the other folds' pixels (same subsample rule, the
  term weights of the scene's full fit, started at its MAP) and scored on its own;
* the joint fit: leave one scene out (fitted on the others, started at the joint MAP,
  their weights), scored on the scene left out;
* regimes: the eye-inside scenes (eye below the layer top, the probes) and the
  eye-above scenes, each fitted jointly on its own (two-pass, like the main fit), and
  each regime's scenes left out one at a time within their regime.

Scores, per pixel: the log-likelihood of the independent-pixel Gaussian terms (untempered,
the fit's own discrepancy scales; per-scene folds only: a scene left out of a joint fit
has no fitted scale of its own), the relative RMS error of the linear radiance, and for
images the mean CIEDE2000 between the reference and the model's display (the report's
display model, :func:`analysis.perception.delta_e_map`). The in-sample score is the
same on the pixels each fit used.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from .. import perception
from . import settings as S
from .fit import _problem, _theta_of, temper
from .identifiability import at_prior_bound, hessian, laplace, structural_fixes
from .likelihood import Posterior, Term
from .parameters import Space
from .sampling import find_map

#: Blocks per image side of the per-scene k-fold, and the number of folds [1].
CAL_HOLDOUT_BLOCKS = 4


def fold_masks(mask: np.ndarray, blocks: int = CAL_HOLDOUT_BLOCKS) -> list[np.ndarray]:
    """The held-out pixels of each fold (module docstring): disjoint, their union ``mask``."""
    h, w = mask.shape
    bi = (np.arange(h) * min(blocks, h)) // h
    bj = (np.arange(w) * min(blocks, w)) // w
    fold = (bi[:, None] + bj[None, :]) % blocks
    return [mask & (fold == k) for k in range(blocks) if np.any(mask & (fold == k))]


def point_fit(datasets, *, method: str, seed: int, max_pixels, model, joint_groups: bool = False,
              start: dict | None = None, weights: dict | None = None, misfit: str = S.CAL_MISFIT) -> dict:
    """MAP of ``datasets`` (structural fixes only) with the Laplace sd of the sampled
    coordinates. ``weights`` ``{key: {kind: w}}``: the terms' tempering (else measured at
    a first MAP when ``misfit == "neff"``); ``start``: natural ``mfp, delta, n0, a``."""
    rng = np.random.default_rng(seed)
    space, terms, _ = _problem(datasets, joint_groups, max_pixels, method, model, rng)
    notes = structural_fixes(datasets, space)
    post = Posterior(terms, space, {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref)
                                    for n in notes})
    theta0 = post.base if start is None else _theta_of(space, post.base, start)
    record = None
    if weights is not None:
        for t in terms:
            t.weights.update(weights.get(t.ds.key, {}))
    x = find_map(post, theta0[post.free])
    if weights is None and misfit == "neff":
        record = {k: {kind: r["weight"] for kind, r in e.items()}
                  for k, e in temper(terms, post.full(x)[0], method, model).items()}
        x = find_map(post, x)
    nat = space.natural(post.full(x))[0]
    cov = laplace(hessian(post, x), np.array([space.params[i].prior_sd for i in post.free]))
    return {"params": {"mfp": nat[space.mfp_idx].tolist(), "delta": float(nat[space.index["delta"]]),
                       "n0": nat[space.n0_idx].tolist(), "a": float(nat[space.index["a"]])},
            "scales": {n: float(nat[space.index[n]]) for n in space.names if n.startswith(("s[", "t["))},
            "sd_log": {space.names[i]: float(np.sqrt(cov[j, j])) for j, i in enumerate(post.free)},
            "fixed": sorted(notes), "weights": record, "used": {t.ds.key: t.flat for t in terms},
            "at_prior_bound": [space.names[i] for i in post.free if space.names[i] in space.physical
                               and at_prior_bound(space.params[i], float(nat[i]))]}


def scores(ds, params: dict, scales: dict | None, pixels: np.ndarray, method: str, model) -> dict:
    """Per-pixel scores of ``params`` on the flat pixels ``pixels`` of ``ds`` (module docstring):
    ``{"n", "log_like", "rel_rms", "de2000"}`` (means; None where not defined)."""
    space = Space([ds], False, lin_groups={ds.key: ds.key} if ds.linear else {},
                  perc_groups={ds.key: ds.key} if ds.perceptual else {}, grey=ds.is_grey)
    theta = _theta_of(space, space.reference_theta(), params)
    have_scales = scales is not None
    for kind, letter in (("linear", "s"), ("perceptual", "t")):
        name = f"{letter}[{ds.key}]"
        if name in space.index and have_scales:
            if name not in scales:
                have_scales = False
            else:
                theta[space.index[name]] = space.params[space.index[name]].to_theta(scales[name])
    term = Term(ds, pixels, space, method, model)
    with np.errstate(all="ignore"):
        res = term.residuals(theta[None])
        out = {"n": int(pixels.size), "log_like": None, "rel_rms": None, "de2000": None}
        if have_scales:
            ll = sum(-0.5 * np.sum(r[0] ** 2 / np.broadcast_to(v[0], r[0].shape)
                                   + np.log(2 * np.pi * np.broadcast_to(v[0], r[0].shape)), axis=1)
                     for r, v in res.values())
            out["log_like"] = float(np.mean(ll))
        if "linear" in res:
            r = res["linear"][0][0]
            out["rel_rms"] = float(np.sqrt(np.mean((r / term.m) ** 2)))
        if "perceptual" in res:
            lab_ref = perception.reference_lab(ds.radiance.reshape(-1, 3)[pixels], term.white)
            lab_m = lab_ref.copy()
            lab_m[:, :term.channels] += res["perceptual"][0][0]
            out["de2000"] = float(np.mean(perception.delta_e_2000(lab_m, lab_ref)))
    return out


def _scene_kfold(ds, fit_result: dict, *, method, seed, max_pixels, model, blocks: int) -> dict:
    weights = {ds.key: {k: r["weight"] for k, r in ((fit_result.get("misfit") or {}).get("per_dataset") or {})
                        .get(ds.key, {}).items()}}
    mask = ds.valid_mask()
    folds = []
    for k, held in enumerate(fold_masks(mask, blocks)):
        train = replace(ds, valid=mask & ~held)
        pf = point_fit([train], method=method, seed=seed + k, max_pixels=max_pixels, model=model,
                       start=fit_result["map"], weights=weights)
        scales = {n: v for n, v in pf["scales"].items()}
        folds.append({"held_out": scores(ds, pf["params"], scales, np.flatnonzero(held.ravel()), method, model),
                      "in_sample": scores(ds, pf["params"], scales, pf["used"][ds.key], method, model),
                      "mfp": float(np.mean(pf["params"]["mfp"])), "delta": pf["params"]["delta"]})
    return {"folds": len(folds), "blocks": blocks, **_pool(folds),
            "mfp_range": [min(f["mfp"] for f in folds), max(f["mfp"] for f in folds)],
            "delta_range": [min(f["delta"] for f in folds), max(f["delta"] for f in folds)]}


def _pool(folds: list) -> dict:
    """Pixel-weighted means of the folds' held-out and in-sample scores."""
    out = {}
    for part in ("held_out", "in_sample"):
        out[part] = {}
        for m in ("log_like", "rel_rms", "de2000"):
            vals = [(f[part][m], f[part]["n"]) for f in folds if f[part][m] is not None]
            if m == "rel_rms":  # pooled RMS
                out[part][m] = (float(np.sqrt(sum(v * v * n for v, n in vals) / sum(n for _, n in vals)))
                                if vals else None)
            else:
                out[part][m] = float(sum(v * n for v, n in vals) / sum(n for _, n in vals)) if vals else None
    return out


def _all_pixels(ds) -> np.ndarray:
    return np.flatnonzero(ds.valid_mask().ravel())


def _loso(datasets, parent: dict, weights: dict, *, method, seed, max_pixels, model) -> dict:
    """Leave each scene out of a joint fit: its score under the others' fit (held out) and
    under the parent fit (in sample, the parent's parameters)."""
    out = {}
    for i, ds in enumerate(datasets):
        rest = [d for d in datasets if d is not ds]
        ins = scores(ds, parent, None, _all_pixels(ds), method, model)
        if not rest:
            out[ds.key] = {"in_sample": ins, "held_out": None}
            continue
        pf = point_fit(rest, method=method, seed=seed + i, max_pixels=max_pixels, model=model,
                       joint_groups=True, start=parent, weights=weights)
        out[ds.key] = {"in_sample": ins, "held_out": scores(ds, pf["params"], None, _all_pixels(ds), method, model),
                       "mfp": float(np.mean(pf["params"]["mfp"])), "delta": pf["params"]["delta"]}
    return out


def regime_of(ds) -> str:
    """``"eye_inside"`` (the eye below the layer top; a probe) or ``"eye_above"``."""
    if ds.is_probe:
        return "eye_inside"
    return "eye_inside" if ds.geometry.eye_z < ds.geometry.layer_top else "eye_above"


def validate(datasets, result: dict, *, method: str, seed: int, max_pixels, model=None, progress=None,
             blocks: int = CAL_HOLDOUT_BLOCKS) -> dict:
    """The held-out validation and the regime fits of a :func:`~.fit.calibrate` result
    (module docstring; ``blocks`` per image side and folds); JSON-ready."""
    if model is None:
        from .. import model
    datasets = list(datasets)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = {"per_scene": {}, "joint": None, "regimes": None}
        for i, ds in enumerate(datasets):
            res = result["scenes"].get(ds.key)
            if res and "map" in res:
                if progress:
                    progress(f"  held out: {ds.key}, {blocks}-fold over spatial blocks")
                out["per_scene"][ds.key] = _scene_kfold(ds, res, method=method, seed=seed + 100 * (i + 1),
                                                        max_pixels=max_pixels, model=model, blocks=blocks)
        joint = result.get("joint")
        if not (joint and "map" in joint and len(datasets) > 1):
            return out
        jw = {k: {kind: r["weight"] for kind, r in e.items()}
              for k, e in ((joint.get("misfit") or {}).get("per_dataset") or {}).items()}
        if progress:
            progress("  held out: the joint fit, leaving one scene out")
        out["joint"] = _loso(datasets, joint["map"], jw, method=method, seed=seed + 50, max_pixels=max_pixels,
                             model=model)
        groups = {}
        for ds in datasets:
            groups.setdefault(regime_of(ds), []).append(ds)
        if len(groups) < 2:
            return out
        out["regimes"] = {}
        for j, (name, members) in enumerate(sorted(groups.items())):
            if progress:
                progress(f"  regime {name}: {[d.key for d in members]}")
            pf = point_fit(members, method=method, seed=seed + 60 + j, max_pixels=max_pixels, model=model,
                           joint_groups=True, start=joint["map"])
            loso = _loso(members, pf["params"], pf["weights"], method=method, seed=seed + 70 + 10 * j,
                         max_pixels=max_pixels, model=model)
            out["regimes"][name] = {
                "scenes": [d.key for d in members], "map": pf["params"], "sd_log": pf["sd_log"],
                "fixed": pf["fixed"], "weights": pf["weights"], "own": loso,
                "all_scene": {d.key: out["joint"][d.key] for d in members},
                "at_prior_bound": pf["at_prior_bound"],
                "summary": {which: _regime_mean({d.key: src[d.key] for d in members}, part)
                            for which, src, part in (
                                ("own_in_sample", loso, "in_sample"), ("own_held_out", loso, "held_out"),
                                ("all_in_sample", out["joint"], "in_sample"),
                                ("all_held_out", out["joint"], "held_out"))}}
    return out


def _regime_mean(per_scene: dict, part: str) -> dict:
    """Mean over a regime's scenes of a score (None where no scene has it)."""
    out = {}
    for m in ("rel_rms", "de2000"):
        vals = [e[part][m] for e in per_scene.values() if e.get(part) and e[part][m] is not None]
        out[m] = float(np.mean(vals)) if vals else None
    return out
