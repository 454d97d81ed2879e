"""The posterior in words and numbers: quantiles, N0 against the scene white, and the
fitted parameters against their physical counterparts."""

from __future__ import annotations

import numpy as np

from .. import constants as C
from . import settings as S
from .identifiability import at_prior_bound, bound_note
from .likelihood import Posterior
from .parameters import Space, as_channels, scene_mfp, sigma_tr

#: Quantiles reported for every parameter [percent].
QUANTILES = {"p2.5": 2.5, "p16": 16.0, "median": 50.0, "p84": 84.0, "p97.5": 97.5}


def summaries(space: Space, post: Posterior, chain: np.ndarray, x_map: np.ndarray, notes: dict,
              unidentified: dict | None = None) -> dict:
    """Quantiles, MAP and flags of every parameter (fixed, identified, at_prior_bound); ``a``
    is always fixed (a display preference: :data:`~.identifiability.A_FIXED_NOTE`);
    ``unidentified``: name -> note of the free parameters the Fisher rule finds not identified
    (``identified: false``: weak curvature at the MAP; sampled with the others, its interval
    can still be much narrower than the prior's)."""
    unidentified = unidentified or {}
    out = {}
    nat_chain = space.natural(post.full(chain))
    nat_map = space.natural(post.full(x_map))[0]
    for i, p in enumerate(space.params):
        if p.name in post.fixed:
            v = float(nat_map[i])
            entry = {q: v for q in QUANTILES} | {"map": v, "fixed": True}
        else:
            qs = np.percentile(nat_chain[:, i], list(QUANTILES.values()))
            entry = {q: float(v) for q, v in zip(QUANTILES, qs)} | {"map": float(nat_map[i]), "fixed": False}
        entry["identified"] = not entry["fixed"] and p.name not in unidentified
        entry["note"] = notes.get(p.name, unidentified.get(p.name, ""))
        # every fitted parameter, the discrepancy scales s[..] and t[..] included
        if not entry["fixed"] and at_prior_bound(p, entry["median"]):
            entry["at_prior_bound"] = True
            entry["note"] = (entry["note"] + "; " if entry["note"] else "") + bound_note(p, space)
        elif not entry["fixed"] and (at_prior_bound(p, entry["p2.5"]) or at_prior_bound(p, entry["p97.5"])):
            # the mode is measured, the tail is the prior's: the 95 % interval ends at a bound
            entry["interval_at_prior_bound"] = True
            entry["note"] = ((entry["note"] + "; " if entry["note"] else "")
                             + f"95 % interval reaches the prior bound [{p.lo:g}, {p.hi:g}]: its end (and the median) "
                               "are the prior's, not a measurement")
        out[p.name] = entry
    return out


def n0_over_white(space: Space, summ: dict, white: np.ndarray) -> dict:
    """Fitted N0 / W per channel (quantiles); None for a channel whose N0 was fixed (at W)."""
    names = [space.names[i] for i in space.n0_idx]
    return {q: [None if summ[n]["fixed"] else summ[n][q] / float(w) for n, w in zip(names, white)]
            for q in ("median", "p16", "p84", "map")}


def physical_ratios(space: Space, summ: dict, params: dict, white: np.ndarray) -> dict:
    """The fitted physical parameters against the scene's physics (the shipped set, ``CAL_SHIPPED_SET``).

    A ratio whose fitted parameter was fixed by the fit (``fixed: true``) would only
    restate the reference it was fixed at, and one whose parameter is not identified
    (``identified: false``) would restate a point of a prior-wide posterior: it is None and
    ``not_measured`` says why.
    """
    mfp_scene = scene_mfp(params)
    st = sigma_tr(mfp_scene, as_channels(params.get("albedo", C.ALBEDO)), float(params.get("g", C.HG_G)))
    mfp_names = [space.names[i] for i in space.mfp_idx]
    mfp_fixed = any(summ[n]["fixed"] for n in mfp_names)
    delta_fixed = bool(summ["delta"]["fixed"])
    n0_fixed = any(summ[space.names[i]]["fixed"] for i in space.n0_idx)
    mfp_fit = np.array([summ[n][S.CAL_SHIPPED_SET] for n in mfp_names])
    delta = summ["delta"][S.CAL_SHIPPED_SET]
    st_mean = float(np.mean(st))
    not_measured = {}
    if mfp_fixed:
        not_measured["ratio_mfp"] = "lambda fixed by the fit (at the scene's mean free path): not measured"
    if delta_fixed:
        not_measured["ratio_delta_to_sigma_tr"] = ("delta fixed by the fit (at its reference, the scene's sigma_tr): "
                                                   "not measured")
        not_measured["ratio_delta_to_inv_mfp"] = "delta fixed by the fit: not measured"
        not_measured["ratio_delta_to_sigma_t"] = "delta fixed by the fit: not measured"
    elif mfp_fixed:
        not_measured["ratio_delta_to_inv_mfp"] = ("lambda fixed by the fit: delta * lambda would use the scene's "
                                                  "lambda, not a fitted one")
    # a parameter the Fisher rule finds not identified is sampled over its prior: its value is not a measurement
    unid = "not identified by these data (sampled over its prior): not measured"
    if any(summ[n].get("identified") is False for n in mfp_names):
        for key in ("ratio_mfp", "ratio_delta_to_inv_mfp"):
            not_measured.setdefault(key, f"lambda {unid}")
    if summ["delta"].get("identified") is False:
        for key in ("ratio_delta_to_sigma_tr", "ratio_delta_to_inv_mfp", "ratio_delta_to_sigma_t"):
            not_measured.setdefault(key, f"delta {unid}")
    if st_mean <= 0:
        not_measured.setdefault("ratio_delta_to_sigma_tr", "sigma_tr = 0 (albedo 1): no ratio")
    ratios = {
        "ratio_mfp": (mfp_fit / mfp_scene).tolist(),
        "ratio_delta_to_sigma_tr": delta / st_mean if st_mean > 0 else None,
        "ratio_delta_to_inv_mfp": float(delta * np.mean(mfp_fit)),
        "ratio_delta_to_sigma_t": float(delta * np.mean(mfp_scene)),
    }
    ratios = {k: (None if k in not_measured else v) for k, v in ratios.items()}
    return {
        "inv_sigma_t": mfp_scene.tolist(),
        "sigma_tr": st_mean,
        "sigma_tr_per_channel": st.tolist(),
        **ratios,
        "fixed": {"mfp": mfp_fixed, "delta": delta_fixed, "n0": n0_fixed},
        "not_measured": not_measured,
        "white_per_channel": [float(w) for w in white],
        "note": "sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s (1 - g))) of the scene, channel mean; "
                f"ratios use the shipped set ({S.CAL_SHIPPED_SET}); ratio_delta_to_inv_mfp = delta * mean fitted lambda (the paper's delta = 1/lambda "
                "in its own, fitted lambda), ratio_delta_to_sigma_t = delta * the physical lambda 1/sigma_t (the "
                "one the light-profile probes and the report's glance quote); a ratio "
                "of a parameter the fit fixed is None (not_measured); white = (E_sun sin(elev) + pi L_sky)/pi",
    }


def ridge_light(space: Space, post: Posterior, chain: np.ndarray, x_map: np.ndarray, depths) -> dict:
    """The combination the data identify where N0 and delta are degenerate: the light at the
    ridge's depth ``D``, ``N0 exp(-delta D)`` (eq. (6) at ``dz = D``), per free N0 with a
    positive ``D`` (``depths``: metres, in the order of the free N0 parameters, as
    :class:`~.sampling.RidgeShear` reads them from the Laplace covariance):
    ``{n0 name: {"depth_m": D, quantile: value, "map": value at the MAP}}``; empty without a
    free delta."""
    names = [space.names[i] for i in post.free]
    if "delta" not in names:
        return {}
    nat = space.natural(post.full(chain))
    delta = nat[:, space.index["delta"]]
    nat_map = space.natural(post.full(x_map))[0]
    free_n0 = [n for n in names if n == "n0" or n.startswith("n0_")]
    out = {}
    for n, d in zip(free_n0, depths):
        if d > 0:
            light = nat[:, space.index[n]] * np.exp(-delta * d)
            qs = np.percentile(light, list(QUANTILES.values()))
            out[n] = ({"depth_m": float(d)} | {q: float(v) for q, v in zip(QUANTILES, qs)}
                      | {"map": float(nat_map[space.index[n]] * np.exp(-nat_map[space.index["delta"]] * d))})
    return out

