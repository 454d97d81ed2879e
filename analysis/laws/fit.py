"""Fitting the laws across haze states (issue 20).

Each state (:func:`analysis.laws.state.state_fit`) gives its target vector ``y`` (per
distinct channel: log lambda_fit/lambda, log delta lambda, log N0/W) and its covariance
from the Fisher information at its MAP. The laws are fitted to what each state
identifies (:func:`joint_fit`): every eigen-direction ``u`` of a state's covariance with
variance below ``LAW_ID_SD^2`` is one observation ``u . y = u . X beta`` (a degenerate
lambda-delta pair contributes its combination only, an unidentified target nothing), by
generalised least squares with weights ``1 / (var_u + tau^2)``, ``tau^2`` the laws' scatter
between states by maximum likelihood (noise-free states: it dominates, so the weights are
near equal except where a state measures a direction poorly). All three targets' laws
are fitted at once because a combination couples them.

Features (:data:`analysis.laws.features.FEATURES`) are chosen by held-out error
(:func:`select_joint`): forward selection of (target, feature) pairs from the regime's
candidate pool (:data:`CANDIDATES`), each set scored by the rms of the k-fold held-out
residuals over the held-out states' identified directions (folds over states,
:func:`folds`), up to :data:`LAW_MAX_FEATURES` features a target, stopping when no pair
improves it, and keeping the fewest pairs within :data:`LAW_PARSIMONY` of the best. Each
law's residuals are reported per target over the states that identify it alone (in
sample and held out). Where a target's held-out rms exceeds :data:`LAW_HOLDS_RMS` no simple
law holds: a table over its first one or two features (:func:`fit_table`, multilinear,
node values by least squares with a small curvature penalty, on the states that identify
it alone) is tried and kept when its held-out rms is lower.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from .. import perception
from ..calibration import settings as CS
from . import features as F
from .state import LAW_ID_SD, TARGETS, distinct_channels, state_fit  # noqa: F401 (re-exported)

#: A log-linear law holds when its held-out rms is at most this [log units] (a factor 1.16).
LAW_HOLDS_RMS = 0.15
#: Feature selection keeps the fewest features whose held-out rms is within this fraction of the best [1].
LAW_PARSIMONY = 0.05
#: Most features (besides the intercept) of a log-linear law [1].
LAW_MAX_FEATURES = 4
#: Curvature penalty of a table's node values, relative to the data term [1].
TABLE_SMOOTHING = 1.0e-2
#: Nodes per axis of a fallback table (1 axis, 2 axes) [1].
TABLE_NODES = {1: 5, 2: 3}

#: Candidate features of each regime's laws (the intercept ``one`` is always in).
CANDIDATES = {
    "inside": ("log_tau_h", "log_one_minus_albedo", "g", "log_mu_sun", "log_eye_depth", "log_sigma_tr_lambda"),
    "above": ("log_tau_h", "log_one_minus_albedo", "g", "log_mu_sun", "log_eye_height", "log_sigma_tr_lambda"),
}


# ------------------------------------------------------------------ laws

def folds(n_states: int, k: int, seed: int) -> np.ndarray:
    """Fold index (0..k-1) of each state: a seeded permutation dealt round-robin."""
    perm = np.random.default_rng(seed).permutation(n_states)
    out = np.empty(n_states, dtype=int)
    out[perm] = np.arange(n_states) % max(1, min(k, n_states))
    return out


def _scatter(y, X, v):
    """Maximum-likelihood scatter tau^2 between states of the WLS ``y ~ X``, with its coef."""
    def nll(log_tau):
        w = 1.0 / (v + math.exp(2 * log_tau))
        coef = np.linalg.lstsq(X * np.sqrt(w)[:, None], y * np.sqrt(w), rcond=None)[0]
        r = y - X @ coef
        return float(np.sum(w * r * r) - np.sum(np.log(w)))
    if len(y) <= X.shape[1]:
        return 0.0
    r = optimize.minimize_scalar(nll, bounds=(math.log(1e-5), math.log(10.0)), method="bounded")
    return math.exp(2 * r.x)


def wls(y, X, v):
    """``(coef, tau2)``: weights ``1 / (v + tau^2)``, tau^2 by maximum likelihood."""
    tau2 = _scatter(y, X, v)
    w = 1.0 / (v + tau2)
    coef = np.linalg.lstsq(X * np.sqrt(w)[:, None], y * np.sqrt(w), rcond=None)[0]
    return coef, tau2


def _rms(r):
    r = np.asarray(r, float)
    r = r[np.isfinite(r)]
    return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")


def _table_weights(axes, x):
    """Multilinear interpolation weights (n, prod(nodes)) of points ``x`` (n, d), clamped."""
    n = x.shape[0]
    per_axis = []
    for a, vals in enumerate(axes):
        vals = np.asarray(vals)
        xc = np.clip(x[:, a], vals[0], vals[-1])
        i = np.clip(np.searchsorted(vals, xc) - 1, 0, len(vals) - 2)
        t = (xc - vals[i]) / (vals[i + 1] - vals[i])
        w = np.zeros((n, len(vals)))
        w[np.arange(n), i] = 1 - t
        w[np.arange(n), i + 1] += t
        per_axis.append(w)
    out = per_axis[0]
    for w in per_axis[1:]:
        out = (out[:, :, None] * w[:, None, :]).reshape(n, -1)
    return out


def _table_fit(axes, x, y, var):
    W = _table_weights(axes, x)
    shape = [len(a) for a in axes]
    pen = []
    size = int(np.prod(shape))
    idx = np.arange(size).reshape(shape)
    for a in range(len(shape)):
        if shape[a] < 3:
            continue
        sl = np.moveaxis(idx, a, 0)
        for j in range(1, shape[a] - 1):
            for tri in zip(sl[j - 1].ravel(), sl[j].ravel(), sl[j + 1].ravel()):
                row = np.zeros(size)
                row[list(tri)] = [1.0, -2.0, 1.0]
                pen.append(row)
    tau2 = max(float(np.var(y)) * 0.01, 1e-6)
    w = 1.0 / (var + tau2)
    A = W * np.sqrt(w)[:, None]
    b = y * np.sqrt(w)
    if pen:
        lam = math.sqrt(TABLE_SMOOTHING * float(np.sum(w)) / len(pen))
        A = np.vstack([A, lam * np.array(pen)])
        b = np.concatenate([b, np.zeros(len(pen))])
    vals = np.linalg.lstsq(A, b, rcond=None)[0]
    return vals.reshape(shape)


def fit_table(rows: dict, feats, fold) -> dict:
    """A table over ``feats`` (one or two features; nodes at quantiles of the states'
    values), its in-sample and k-fold held-out rms."""
    x = F.design(list(feats), rows["v"])
    nodes = TABLE_NODES[len(feats)]
    axes = []
    for a in range(x.shape[1]):
        q = np.unique(np.quantile(x[:, a], np.linspace(0, 1, nodes)))
        axes.append(q if q.size >= 2 else np.array([q[0] - 0.5, q[0] + 0.5]))
    values = _table_fit(axes, x, rows["y"], rows["var"])
    held = np.full(len(rows["y"]), np.nan)
    for f in np.unique(fold[rows["state"]]):
        test = fold[rows["state"]] == f
        if np.count_nonzero(~test) < 2:
            continue
        vt = _table_fit(axes, x[~test], rows["y"][~test], rows["var"][~test])
        held[test] = _table_weights(axes, x[test]) @ vt.ravel()
    fitted = _table_weights(axes, x) @ values.ravel()
    return {"form": "table", "axes": [{"feature": f, "values": ax.tolist()} for f, ax in zip(feats, axes)],
            "values": values.tolist(), "residual_rms": _rms(rows["y"] - fitted),
            "heldout_rms": _rms(rows["y"] - held), "_heldout": held}


def law_value(law: dict, v: dict) -> np.ndarray:
    """The target a law gives for the variables ``v`` (arrays per channel)."""
    if law["form"] == "loglinear":
        return F.design(law["features"], v) @ np.asarray(law["coef"])
    x = F.design([a["feature"] for a in law["axes"]], v)
    x = np.atleast_2d(x)
    return (_table_weights([np.asarray(a["values"]) for a in law["axes"]], x)
            @ np.asarray(law["values"], float).ravel()).reshape(np.shape(v["tau_h"]))


def _directions(states: list[dict]) -> list[list[tuple]]:
    """Per state, the directions of its target vector it identifies: ``(u, var)`` for each
    eigenvector ``u`` of its target covariance whose variance is below ``LAW_ID_SD^2``
    (a degenerate pair contributes its combination only; an unidentified target nothing)."""
    out = []
    for s in states:
        c = np.asarray(s["fit"]["covariance"], float)
        w, v = np.linalg.eigh(0.5 * (c + c.T))
        out.append([(v[:, k], max(float(w[k]), 0.0)) for k in range(len(w)) if w[k] < LAW_ID_SD ** 2])
    return out


_ALL = tuple(F.FEATURES)


def _feature_values(states) -> list[np.ndarray]:
    """Per state, every feature of :data:`analysis.laws.features.FEATURES` at each of its
    distinct channels: (n_channels, n_features), computed once per fit."""
    out = []
    for s in states:
        v = F.variables(s["state"])
        out.append(F.design(_ALL, v)[s["fit"]["channels"]])
    return out


def _blocks(fv, feats: dict) -> list[np.ndarray]:
    """Per state, its design ``X`` (rows: channel x target as in the target vector; columns:
    every target's features, target by target) for the feature sets ``feats``."""
    cols = [(t, [_ALL.index(f) for f in feats[t]]) for t in TARGETS]
    width = sum(len(c) for _, c in cols)
    out = []
    for vals in fv:
        X = np.zeros((len(vals) * len(TARGETS), width))
        for j in range(len(vals)):
            o = 0
            for k, (t, c) in enumerate(cols):
                X[j * len(TARGETS) + k, o:o + len(c)] = vals[j, c]
                o += len(c)
        out.append(X)
    return out


def _prepared(states, prep=None):
    if prep is None:
        prep = {"dirs": _directions(states), "fv": _feature_values(states),
                "y": [_yvec(s) for s in states]}
    return prep


def _yvec(s) -> np.ndarray:
    return np.array([s["fit"]["targets"][t][j] for j in range(len(s["fit"]["channels"])) for t in TARGETS])


def _joint_rows(ys, dirs, blocks, idx):
    A, b, var, who = [], [], [], []
    for i in idx:
        y = ys[i]
        for u, w in dirs[i]:
            A.append(u @ blocks[i])
            b.append(float(u @ y))
            var.append(w)
            who.append(i)
    return np.array(A), np.array(b), np.array(var), np.array(who, dtype=int)


def joint_fit(states, feats: dict, idx=None, prep=None) -> dict | None:
    """Generalised least squares of every target's log-linear law at once on what each
    state identifies (:func:`_directions`): each identified direction ``u`` of a state is
    one observation ``u . y = u . X beta`` with variance ``var_u + tau^2`` (tau^2, the
    laws' scatter between states, by maximum likelihood). Returns ``{"coef": {target:
    [...]}, "tau2", "informed": {target: bool}, "residual_rms"}`` or None without data."""
    idx = list(range(len(states))) if idx is None else list(idx)
    prep = _prepared(states, prep)
    A, b, var, _ = _joint_rows(prep["y"], prep["dirs"], _blocks(prep["fv"], feats), idx)
    if len(b) == 0:
        return None
    coef, tau2 = wls(b, A, var)
    info = A.T @ (A / (var + tau2)[:, None])
    out, o = {}, 0
    informed = {}
    for t in TARGETS:
        k = len(feats[t])
        sub = info[o:o + k, o:o + k]
        # a target is informed when its coefficients are pinned: the intercept's information not ~0
        informed[t] = bool(np.linalg.matrix_rank(sub, tol=1e-8 * max(1.0, float(np.abs(info).max()))) == k)
        out[t] = coef[o:o + k].tolist()
        o += k
    return {"coef": out, "tau2": tau2, "informed": informed, "residual_rms": _rms(b - A @ coef)}


def _heldout(states, feats, fold, prep=None):
    """k-fold: the joint fit without each fold, scored on the fold's identified directions
    (all components) and per target on its states where it is identified alone; returns
    ``(direction residuals, {target: per-state per-channel predicted values})``."""
    prep = _prepared(states, prep)
    dirs, blocks = prep["dirs"], _blocks(prep["fv"], feats)
    res, pred = [], [None] * len(states)
    for f in np.unique(fold):
        train = [i for i in range(len(states)) if fold[i] != f]
        jf = joint_fit(states, feats, train, prep)
        if jf is None:
            continue
        beta = np.concatenate([jf["coef"][t] for t in TARGETS])
        for i in np.flatnonzero(fold == f):
            y, yh = prep["y"][i], blocks[i] @ beta
            res += [float(u @ (y - yh)) for u, _ in dirs[i]]
            pred[i] = yh
    return np.array(res), pred


def _per_target_rms(states, pred_of, t) -> float:
    """rms of ``y - prediction`` of target ``t`` over the states where ``t`` is identified."""
    k = TARGETS.index(t)
    r = []
    for i, s in enumerate(states):
        p = pred_of(i)
        if p is None or not s["fit"]["identified"][t]:
            continue
        y = _yvec(s)
        r += [float(y[j * len(TARGETS) + k] - p[j * len(TARGETS) + k]) for j in range(len(s["fit"]["channels"]))]
    return _rms(r)


def select_joint(states, regime: str, fold, prep=None) -> dict:
    """Forward selection of (target, feature) pairs by the k-fold held-out rms over the
    states' identified directions; the fewest pairs within LAW_PARSIMONY of the best."""
    prep = _prepared(states, prep)
    feats = {t: ["one"] for t in TARGETS}
    path = [{"features": {t: list(v) for t, v in feats.items()},
             "heldout_rms": _rms(_heldout(states, feats, fold, prep)[0])}]
    while True:
        cands = [(t, c) for t in TARGETS for c in CANDIDATES[regime]
                 if c not in feats[t] and len(feats[t]) - 1 < LAW_MAX_FEATURES]
        if not cands:
            break
        scores = {}
        for t, c in cands:
            trial = {**feats, t: feats[t] + [c]}
            scores[(t, c)] = _rms(_heldout(states, trial, fold, prep)[0])
        best = min(scores, key=lambda k: scores[k] if np.isfinite(scores[k]) else np.inf)
        if not np.isfinite(scores[best]) or scores[best] >= path[-1]["heldout_rms"]:
            break  # no pair improves the held-out rms any more
        feats = {**feats, best[0]: feats[best[0]] + [best[1]]}
        path.append({"features": {t: list(v) for t, v in feats.items()}, "heldout_rms": scores[best]})
    top = min(p["heldout_rms"] for p in path)
    pick = next(p for p in path if p["heldout_rms"] <= top * (1 + LAW_PARSIMONY))
    return {"features": pick["features"], "selection": path}


def target_rows(states: list[dict], target: str) -> dict:
    """The (state, channel) rows where ``target`` is identified: variables, value, variance."""
    sel = [(i, j, c) for i, s in enumerate(states) if s["fit"]["identified"][target]
           for j, c in enumerate(s["fit"]["channels"])]
    k = TARGETS.index(target)
    v = {n: np.array([F.variables(states[i]["state"])[n][c] for i, _, c in sel]) for n in F.VARIABLES}
    y = np.array([states[i]["fit"]["targets"][target][j] for i, j, _ in sel])
    var = np.array([np.asarray(states[i]["fit"]["covariance"])[j * len(TARGETS) + k, j * len(TARGETS) + k]
                    for i, j, _ in sel])
    return {"state": np.array([i for i, _, _ in sel], dtype=int), "channel": np.array([c for _, _, c in sel]),
            "v": v, "y": y, "var": var}


def fit_regime(states: list[dict], regime: str, n_folds: int, seed: int) -> dict:
    """Every target's law of one regime (see the module docstring): the joint log-linear
    laws with their selected features, the per-target table where no simple law holds and
    a table does better held out, the k-fold held-out values per state."""
    fold = folds(len(states), n_folds, seed)
    eye = regime == "inside" and EYE_BASIS
    if eye:
        states = [_eye_basis(s) for s in states]
    prep = _prepared(states)
    sel = select_joint(states, regime, fold, prep)
    feats = sel["features"]
    jf = joint_fit(states, feats, None, prep)
    dres, dpred = _heldout(states, feats, fold, prep)
    blocks = _blocks(prep["fv"], feats)
    beta = np.concatenate([jf["coef"][t] for t in TARGETS]) if jf else None
    laws, held = {}, [dict() for _ in states]
    for t in TARGETS:
        k = TARGETS.index(t)
        n_id = sum(bool(s["fit"]["identified"][t]) for s in states)
        left_out = [i for i, s in enumerate(states) if not s["fit"]["identified"][t]]
        if jf is None or not jf["informed"][t]:
            laws[t] = {"form": "none", "note": "no state identifies it, alone or in a combination", "n_states": n_id,
                       "left_out": left_out}
            continue
        law = {"form": "loglinear", "features": feats[t], "coef": jf["coef"][t],
               "residual_rms": _per_target_rms(states, lambda i: blocks[i] @ beta, t),
               "heldout_rms": _per_target_rms(states, lambda i: dpred[i], t),
               "fit": "joint GLS over the identified directions of every state (a degenerate state "
                      "contributes its combination)",
               "n_states": n_id, "left_out": left_out}
        law["holds"] = bool(np.isfinite(law["heldout_rms"]) and law["heldout_rms"] <= LAW_HOLDS_RMS)
        heldvals = {i: [float(dpred[i][j * len(TARGETS) + k]) for j in range(len(s["fit"]["channels"]))]
                    for i, s in enumerate(states) if dpred[i] is not None}
        rows = target_rows(states, t)
        if not law["holds"] and n_id >= 3:
            firsts = [f for f in feats[t] if f != "one"][:2] or [CANDIDATES[regime][0]]
            tables = [fit_table(rows, firsts[:d], fold) for d in (1, 2) if d <= len(firsts)]
            tab = min(tables, key=lambda x: x["heldout_rms"] if np.isfinite(x["heldout_rms"]) else np.inf)
            if np.isfinite(tab["heldout_rms"]) and (not np.isfinite(law["heldout_rms"])
                                                    or tab["heldout_rms"] < law["heldout_rms"]):
                alt = {kk: vv for kk, vv in law.items() if kk not in ("left_out",)}
                law = {**tab, "fit": "table on the states where the target is identified alone",
                       "n_states": n_id, "left_out": left_out, "alternative": alt}
                law["holds"] = bool(law["heldout_rms"] <= LAW_HOLDS_RMS)
                hv = {}
                for r, (i, c) in enumerate(zip(rows["state"], rows["channel"])):
                    if np.isfinite(tab["_heldout"][r]):
                        hv.setdefault(int(i), {})[int(c)] = float(tab["_heldout"][r])
                # states not in the table's rows: the table's own held-out fold fit is not defined; the in-sample value
                heldvals = {i: [hv.get(i, {}).get(c, float(law_value(tab, F.variables(s["state"]))[c]))
                                for c in s["fit"]["channels"]] for i, s in enumerate(states)}
            else:
                law["alternative"] = {kk: vv for kk, vv in tab.items() if not kk.startswith("_")}
        law["_rows"] = {"state": rows["state"].tolist(), "channel": rows["channel"].tolist(), "y": rows["y"].tolist()}
        laws[t] = law
        for i, vals in heldvals.items():
            held[i][t] = _per_channel(states[i], vals)
    if eye:
        laws[EYE_TARGET] = laws.pop("log_n0_over_white")
        laws["log_n0_over_white"] = dict(EYE_DERIVED)
        for i, h in enumerate(held):
            if "log_n0_over_white" in h:
                h[EYE_TARGET] = h.pop("log_n0_over_white")
            if EYE_TARGET in h and "log_delta_lambda" in h:
                d = F.variables(states[i]["state"])["eye_depth_mfp"]
                h["log_n0_over_white"] = (np.asarray(h[EYE_TARGET]) + d * np.exp(h["log_delta_lambda"])).tolist()
        for p_ in sel["selection"]:
            p_["features"][EYE_TARGET] = p_["features"].pop("log_n0_over_white")
    return {"laws": laws, "folds": fold.tolist(), "heldout": held, "selection": sel["selection"],
            "scatter_sd": math.sqrt(jf["tau2"]) if jf else None,
            "direction_rms": jf["residual_rms"] if jf else None, "heldout_direction_rms": _rms(dres),
            "n_directions": int(sum(len(d) for d in prep["dirs"]))}


#: Inside the haze the image pins the light profile at the eye, N(z_eye) = N0 exp(-delta (h -
#: z_eye)), far better than N0 at the layer top (deep in the layer N0 and delta trade along a
#: curve that is not straight in log N0, log delta): the inside laws are fitted for
#: :data:`EYE_TARGET` = log(N(z_eye) / W) = log(N0 / W) - (delta lambda) * eye_depth_mfp in
#: place of log(N0 / W), which is then :data:`EYE_DERIVED` (analysis/laws/__init__.py).
EYE_BASIS = True
EYE_TARGET = "log_n_eye_over_white"
EYE_DERIVED = {"form": "derived", "expression": "log_n_eye_over_white + exp(log_delta_lambda) * eye_depth_mfp",
               "note": "N0 / W from the law of the light at the eye and the delta law: N(z_eye) = N0 exp(-delta "
                       "(h - z_eye)) inverted"}


def _eye_basis(s: dict) -> dict:
    """State ``s`` with its third target log(N0/W) replaced by log(N(z_eye)/W) (slot kept,
    so the fitting code is unchanged), its covariance mapped by the Jacobian, and the
    target's identification recomputed."""
    fit = dict(s["fit"])
    d = F.variables(s["state"])["eye_depth_mfp"]
    nt = len(TARGETS)
    y = {t: list(v) for t, v in fit["targets"].items()}
    c = np.asarray(fit["covariance"], float)
    J = np.eye(c.shape[0])
    for j, ch in enumerate(fit["channels"]):
        e = float(d[ch]) * math.exp(y["log_delta_lambda"][j])
        y["log_n0_over_white"][j] = y["log_n0_over_white"][j] - e
        J[j * nt + 2, j * nt + 1] = -e
    c = J @ c @ J.T
    sd = np.sqrt(np.diag(c)).reshape(len(fit["channels"]), nt)
    fit.update({"targets": y, "covariance": c.tolist(),
                "identified": {**fit["identified"], "log_n0_over_white": bool(np.all(sd[:, 2] < LAW_ID_SD))}})
    return {**s, "fit": fit}


def targets_at(laws: dict, v: dict) -> dict:
    """The three schema targets (:data:`TARGETS`) per channel that ``laws`` (one regime's
    ``targets``) give for the variables ``v``; a derived target from its expression; None
    for a target without a law."""
    out = {}
    for t in (*TARGETS, EYE_TARGET):
        law = laws.get(t) or {}
        out[t] = law_value(law, v) if law.get("form") in ("loglinear", "table") else None
    if (laws.get("log_n0_over_white") or {}).get("form") == "derived":
        e, d = out.get(EYE_TARGET), out.get("log_delta_lambda")
        out["log_n0_over_white"] = None if e is None or d is None else e + v["eye_depth_mfp"] * np.exp(d)
    return {t: out[t] for t in TARGETS}


def _per_channel(state: dict, vals) -> list:
    """Values of a state's distinct channels spread to the three channels (grey: one value)."""
    chans = state["fit"]["channels"]
    v = F.variables(state["state"])
    keys = [tuple(float(v[n][c]) for n in F.VARIABLES) for c in range(3)]
    return [float(vals[chans.index(next(d for d in chans if keys[d] == keys[c]))]) for c in range(3)]


def law_params(laws: dict, state: dict, fallback: dict | None = None, values: dict | None = None) -> dict:
    """The paper's parameters (natural units, per channel) a state gets from its laws
    (or from ``values``: ``{TARGET: per channel}``); a target without a law takes
    ``fallback``'s value. delta is the channel mean of the per-channel ``exp(law) / lambda_c``
    (the model has one delta; a grey state's channels agree); a is the simulator's. A value
    that overflows (a law extrapolated, held out; inside, N0 = N(z_eye) exp(delta (h - z_eye))
    is huge deep in the haze, and finite: the product is what the image shows) takes the
    calibration's upper prior bound and is named in ``clipped_to_prior``."""
    from .. import constants as C

    v = F.variables(state)
    lam = np.broadcast_to(np.asarray(state["mfp"], float), (3,))
    white = perception.scene_white(state)

    at = targets_at(laws, v)

    def get(t):
        if values is not None and t in values:
            x = np.asarray(values[t], float)
            return np.broadcast_to(x, (3,)) if x.size in (1, 3) else None
        return at[t]

    out = dict(fallback or {})
    clipped = []

    def box(name, x, bounds):
        x = np.asarray(x, float)
        bad = ~np.isfinite(x) | (x <= 0)
        if np.any(bad):
            clipped.append(name)
        return np.where(bad, bounds[1], x) if name != "delta" else (float(bounds[1]) if np.any(bad) else x)

    m, d, n = get("log_mfp_ratio"), get("log_delta_lambda"), get("log_n0_over_white")
    with np.errstate(over="ignore"):
        if m is not None:
            out["mfp"] = box("mfp", lam * np.exp(m), CS.CAL_MFP_PRIOR_M).tolist()
        if d is not None:
            out["delta"] = float(box("delta", np.mean(np.exp(d) / lam), CS.CAL_DELTA_PRIOR_PER_M))
        if n is not None:
            out["n0"] = box("n0", white * np.exp(n), CS.CAL_N0_PRIOR).tolist()
    out["a"] = C.SIMULATOR_A
    if clipped:
        out["clipped_to_prior"] = clipped  # a law extrapolated past the calibration's prior box
    return out


def public(law: dict) -> dict:
    """The law without its private working fields (``_heldout``, ``_rows``)."""
    return {k: v for k, v in law.items() if not k.startswith("_")}


__all__ = ["TARGETS", "state_fit", "fit_regime", "joint_fit", "select_joint", "fit_table", "law_value", "law_params",
           "folds", "wls", "public", "distinct_channels"]
