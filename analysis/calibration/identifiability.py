"""What the data can and cannot tell: structural fixes, the Fisher information at the
MAP, prior-bound flags and degenerate parameter pairs."""

from __future__ import annotations

import math

import numpy as np

from .. import constants as C
from . import settings as S
from .likelihood import Posterior
from .parameters import Param, Space


def hessian(post: Posterior, x: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """Hessian of the log-likelihood at x (central differences, one batched call)."""
    k = len(x)
    e = np.eye(k) * step
    pts = [x]
    for i in range(k):
        for j in range(i, k):
            pts += [x + e[i] + e[j], x + e[i] - e[j], x - e[i] + e[j], x - e[i] - e[j]]
    vals = post.loglike(np.array(pts))
    hess = np.zeros((k, k))
    it = iter(range(1, len(pts), 4))
    for i in range(k):
        for j in range(i, k):
            n = next(it)
            hess[i, j] = hess[j, i] = (vals[n] - vals[n + 1] - vals[n + 2] + vals[n + 3]) / (4 * step * step)
    return -hess  # Fisher information (observed)


def laplace(fisher: np.ndarray, prior_sd: np.ndarray) -> np.ndarray:
    """Laplace covariance with the uniform priors' precision added (always invertible)."""
    fisher = 0.5 * (fisher + fisher.T)
    w, v = np.linalg.eigh(fisher)
    fisher = (v * np.maximum(w, 0.0)) @ v.T  # the MAP may sit on a bound: drop negative curvature
    return np.linalg.inv(fisher + np.diag(1.0 / prior_sd**2))


#: Why the fit never varies a: under the one display model (docs/PHYSICS.md 3.6) the
#: display shows the stray radiance the haze colour (9) stands for, so a cancels wherever
#: the factor is not clamped and no image pins it.
A_FIXED_NOTE = ("not fitted: a display preference, not a property of the haze. Under the one display model "
                "(docs/PHYSICS.md 3.6) the haze colour (9) is shown as the stray radiance it stands for, so a "
                "cancels wherever the model's radiance is shown unclamped and no image pins it; held at the "
                f"simulator's a = {C.SIMULATOR_A}")


def structural_fixes(datasets, space: Space) -> dict[str, str]:
    """Parameters no dataset of this fit can inform, with the reason."""
    notes = {}
    images = [d for d in datasets if not d.is_probe]
    informs_mfp = any(d.enters_haze() for d in images)
    if not informs_mfp:
        reason = "no image pixel enters the haze" if images else "a probe does not see lambda"
        for n in space.physical:
            if n.startswith("mfp"):
                notes[n] = f"not constrained: {reason}; fixed at the scene's mean free path"
    notes["a"] = A_FIXED_NOTE
    if not any(d.enters_haze() for d in datasets):
        notes["delta"] = "not constrained: no pixel enters the haze; fixed at the diffusion sigma_tr"
    return notes


#: The note of a parameter the Fisher rule finds not identified (its ratio is filled in).
NOT_IDENTIFIED_NOTE = ("not identified by these data: Fisher posterior sd / prior sd = {ratio:.2f} > {limit} at the "
                       "MAP; sampled with the others (not fixed) and flagged: its interval is what the data and the "
                       "prior give, possibly much narrower than the prior, and is not a measurement")


def fisher_unidentified(post: Posterior, x_map: np.ndarray) -> tuple[dict[str, str], dict]:
    """Physical parameters the Fisher information at the MAP leaves near the prior (Laplace
    posterior sd, prior precision added, over the prior sd above ``CAL_UNCONSTRAINED_RATIO``),
    with their notes, and every free parameter's ratio.

    They stay free and are sampled over their prior: fixing one at a reference value would
    ship a zero-width interval at a value that is neither the truth nor the pseudo-true
    parameter of a misspecified fit (measured on the coverage check: every such fit missed),
    and the other parameters' intervals would be conditional on it."""
    sp = post.space
    free = [sp.names[i] for i in post.free]
    prior_sd = np.array([sp.params[i].prior_sd for i in post.free])
    r = np.sqrt(np.diag(laplace(hessian(post, x_map), prior_sd))) / prior_sd
    ratios = {n: float(x) for n, x in zip(free, r)}
    notes = {n: NOT_IDENTIFIED_NOTE.format(ratio=x, limit=S.CAL_UNCONSTRAINED_RATIO)
             for n, x in ratios.items() if x > S.CAL_UNCONSTRAINED_RATIO and n in sp.physical}
    return notes, ratios


def at_prior_bound(p: Param, value: float) -> bool:
    """Whether ``value`` lies within CAL_PRIOR_BOUND_FRACTION of the prior range of a bound."""
    lo, hi = p.bounds
    t = math.log(value) if p.log else float(value)
    return min(t - lo, hi - t) < S.CAL_PRIOR_BOUND_FRACTION * (hi - lo)


def bound_note(p: Param, space: Space) -> str:
    """Why a posterior median at a prior bound matters, for a physical parameter or a
    discrepancy scale."""
    if p.name in space.physical:
        return (f"posterior median at the prior bound [{p.lo:g}, {p.hi:g}]: the data do not constrain it here "
                "(a degenerate combination with other parameters)")
    side = "floor" if p.name.startswith(("s[", "t[")) else "bound"
    return (f"posterior median at the prior {side} [{p.lo:g}, {p.hi:g}]: no model discrepancy is detected above "
            "the noise (or the stated perceptual scale); the value is the prior's, not a measurement")


def degeneracies(names: list[str], corr: np.ndarray, summ: dict) -> list[dict]:
    """Pairs of fitted parameters with posterior ``|rho| > CAL_DEGENERATE_RHO`` (sampled,
    log or linear, coordinates); marks both entries of ``summ`` with ``degenerate_with``."""
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            rho = float(corr[i, j])
            if abs(rho) > S.CAL_DEGENERATE_RHO:
                out.append({"params": [names[i], names[j]], "rho": rho})
                for a, b in ((names[i], names[j]), (names[j], names[i])):
                    summ[a].setdefault("degenerate_with", []).append(b)
    for name, entry in summ.items():
        if entry.get("degenerate_with"):
            others = ", ".join(entry["degenerate_with"])
            entry["note"] = (entry["note"] + "; " if entry["note"] else "") + (
                f"degenerate with {others} (|posterior correlation| > {S.CAL_DEGENERATE_RHO}): only a "
                "combination is measured, the marginal interval includes that trade-off")
    return out
