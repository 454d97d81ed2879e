"""What one haze state identifies (issue 20), from its MAP fit and the Fisher information there.

The MAP of the paper's model on the state's noise-free reference (:func:`analysis.calibration.fit.map_fit`: the calibration's
likelihood and display model, its pixel subsample), then the Fisher information at that
MAP (:func:`analysis.calibration.identifiability.hessian`) and its Laplace covariance with
the priors' precision (:func:`~analysis.calibration.identifiability.laplace`). The laws'
targets (:mod:`analysis.laws`) are linear in the sampled coordinates (log lambda, log
delta, log N0), so their covariance is the Laplace covariance mapped. A parameter is
*unidentified* at the state when it is fixed structurally (no pixel informs it) or its
MAP sits at a prior bound (:func:`~analysis.calibration.identifiability.at_prior_bound`,
where the Laplace curvature means nothing): its variance is made :data:`UNIDENTIFIED_VAR`
before mapping, so nothing that depends on it counts. A parameter that is only poorly
known alone (the calibration's Laplace sd / prior sd > ``CAL_UNCONSTRAINED_RATIO``, which
would fix it) keeps its covariance: the combinations it enters may still be pinned (deep in
the haze lambda, delta and N0 trade against each other and only their combinations show),
and the laws use exactly those (:func:`analysis.laws.fit.joint_fit`); its ratio is recorded
in ``fisher_ratio``. A target is
*identified alone* when its sd is below :data:`LAW_ID_SD`; where lambda and delta are
degenerate (|rho| > ``CAL_DEGENERATE_RHO``) the state records the combination it
measures best (``log delta + k log lambda_fit`` with its sd). The laws use every
direction of the target vector a state identifies (:func:`analysis.laws.fit.joint_fit`).

The Laplace covariance is that of the calibration's likelihood, independent pixels with
the fitted discrepancy scales: a pseudo-precision under the misfit, used to say *which*
directions a state pins and to weight states, never as an interval.
"""

from __future__ import annotations

import math

import numpy as np

from .. import perception
from ..calibration import settings as CS
from ..calibration.fit import _problem, _theta_of, map_fit
from ..calibration.identifiability import at_prior_bound, hessian, laplace, structural_fixes
from ..calibration.likelihood import Posterior
from ..calibration.parameters import scene_mfp
from . import features as F

#: The laws' targets, in the order of the state's target vector.
TARGETS = ("log_mfp_ratio", "log_delta_lambda", "log_n0_over_white")
#: A target counts as identified at a state when its Laplace sd is below this [log units].
LAW_ID_SD = 0.3
#: Variance given to an unidentified parameter before mapping (an sd of 1000 log units) [log^2].
UNIDENTIFIED_VAR = 1.0e6
def state_fit(dataset, *, seed: int, max_pixels: int | None, method: str = "paper") -> dict:
    """The MAP of one state's dataset and what it identifies (see the module docstring).

    Returns ``{"params", "log_like", "free", "fixed", "channels": [c...], "targets":
    {TARGET: [per distinct channel]}, "target_sd": {...}, "identified": {TARGET: bool},
    "covariance": (n_ch*3)^2 list, "unidentified": {param: why}, "degenerate": None or
    {"rho", "k", "sd", "value"}, "fisher_ratio": {param: sd/prior sd}}``."""
    from .. import model as M

    res = map_fit([dataset], method=method, seed=seed, max_pixels=max_pixels)
    space, terms, _ = _problem([dataset], False, max_pixels, method, M, np.random.default_rng(seed))
    notes = structural_fixes([dataset], space)
    ref = {n: space.params[space.index[n]].to_theta(space.params[space.index[n]].ref) for n in notes}
    post = Posterior(terms, space, ref)
    theta = _theta_of(space, post.base, res["params"])
    x = theta[post.free]
    free = [space.names[i] for i in post.free]
    prior_sd = np.array([space.params[i].prior_sd for i in post.free])
    cov = laplace(hessian(post, x), prior_sd)
    sd = np.sqrt(np.diag(cov))
    ratio = {n: float(s / p) for n, s, p in zip(free, sd, prior_sd)}
    unident = {}
    for n in space.physical:
        if n == "a":
            continue
        p = space.params[space.index[n]]
        if n not in free:
            unident[n] = notes.get(n, "fixed")
        elif at_prior_bound(p, float(p.to_value(theta[space.index[n]]))):
            unident[n] = f"MAP at the prior bound [{p.lo:g}, {p.hi:g}]"
    # the physical parameters' covariance (in the sampled log coordinates), unidentified ones made infinite
    phys = [n for n in space.physical if n != "a"]
    k = len(phys)
    cphys = np.zeros((k, k))
    for a, na in enumerate(phys):
        for b, nb in enumerate(phys):
            if na in free and nb in free:
                cphys[a, b] = cov[free.index(na), free.index(nb)]
        if na in unident:
            cphys[a, :] = cphys[:, a] = 0.0
            cphys[a, a] = UNIDENTIFIED_VAR
    lam = scene_mfp(dataset.params)
    white = perception.scene_white(dataset.params)
    channels = distinct_channels(dataset.params)
    mfp_names = [space.names[i] for i in space.mfp_idx]
    n0_names = [space.names[i] for i in space.n0_idx]
    rows, values = [], []
    for c in channels:
        for t in TARGETS:
            row = np.zeros(k)
            if t == "log_mfp_ratio":
                row[phys.index(mfp_names[c])] = 1.0
                values.append(math.log(res["params"]["mfp"][c] / lam[c]))
            elif t == "log_delta_lambda":
                row[phys.index("delta")] = 1.0
                values.append(math.log(res["params"]["delta"] * lam[c]))
            else:
                row[phys.index(n0_names[c])] = 1.0
                values.append(math.log(res["params"]["n0"][c] / white[c]))
            rows.append(row)
    A = np.array(rows)
    ctar = A @ cphys @ A.T
    tsd = np.sqrt(np.diag(ctar)).reshape(len(channels), len(TARGETS))
    vals = np.array(values).reshape(len(channels), len(TARGETS))
    out = {**res, "channels": channels,
           "targets": {t: vals[:, j].tolist() for j, t in enumerate(TARGETS)},
           "target_sd": {t: tsd[:, j].tolist() for j, t in enumerate(TARGETS)},
           "identified": {t: bool(np.all(tsd[:, j] < LAW_ID_SD)) for j, t in enumerate(TARGETS)},
           "covariance": ctar.tolist(), "unidentified": unident, "fisher_ratio": ratio, "degenerate": None}
    i_m, i_d = phys.index(mfp_names[channels[0]]), phys.index("delta")
    c2 = cphys[np.ix_([i_m, i_d], [i_m, i_d])]
    if max(c2[0, 0], c2[1, 1]) < UNIDENTIFIED_VAR / 10:
        rho = float(c2[0, 1] / math.sqrt(c2[0, 0] * c2[1, 1]))
        if abs(rho) > CS.CAL_DEGENERATE_RHO:
            w, v = np.linalg.eigh(c2)
            u = v[:, 0] / v[1, 0]  # the best-measured direction, scaled to 1 on log delta
            value = float(u[0] * math.log(res["params"]["mfp"][channels[0]]) + math.log(res["params"]["delta"]))
            out["degenerate"] = {"rho": rho, "k": float(u[0]), "sd": float(math.sqrt(w[0]) * abs(1.0 / v[1, 0])),
                                 "value": value,
                                 "note": "log delta + k log lambda_fit is what the state measures best"}
    return out


def distinct_channels(params: dict) -> list[int]:
    """Channels whose variables differ (a grey state: [0]; the law is per channel)."""
    v = F.variables(params)
    keys = [tuple(float(v[n][c]) for n in F.VARIABLES) for c in range(3)]
    return [c for c in range(3) if keys[c] not in keys[:c]]


