"""Finding the MAP and running the emcee chain to convergence."""

from __future__ import annotations

import math

import emcee
import numpy as np
from scipy import optimize

from . import settings as S
from .likelihood import Posterior


def find_map(post: Posterior, x0: np.ndarray, info: dict | None = None) -> np.ndarray:
    """MAP: Powell with the prior box as a barrier, then an L-BFGS-B polish; the best
    point seen, the start included. ``info``, if given, receives the search's record:
    ``start_logp`` (of the first start it was given), ``map_logp``, ``chosen`` ("start",
    "powell" or "polish") and ``converged``: the chosen optimiser reports success, or the
    polish, which starts from Powell's point and ends no worse, improved on a Powell that
    did (L-BFGS-B's line search often stops "abnormally" at a sharp optimum); False where
    the start itself was best.

    Powell runs without scipy's ``bounds``: its unbounded line searches bracket from the
    current point and never end worse than they began. With ``bounds`` every line is
    searched over the whole prior interval and a narrow peak can be missed: measured on
    the known-answer problem, bounded Powell started AT the truth ended far below it
    (log-posterior 1575 against 2165 at the start; the optimum is 2216).
    """
    lo, hi = post.space.lo[post.free], post.space.hi[post.free]
    bounds = list(zip(lo + 1e-9, hi - 1e-9))

    def f(x):
        v = post(x)[0]
        return -v if np.isfinite(v) else 1e300

    x0 = np.asarray(x0, dtype=np.float64)
    best = optimize.minimize(f, x0, method="Powell", options={"xtol": 1e-6, "ftol": 1e-10, "maxfev": 20000})
    start = np.clip(best.x, lo + 1e-9, hi - 1e-9)
    polish = optimize.minimize(f, start, method="L-BFGS-B", bounds=bounds)
    cands = [(f(x0), 0, x0), (best.fun, 1, best.x), (polish.fun, 2, polish.x)]
    fun, which, x = min(cands, key=lambda c: (c[0], -c[1]))
    if info is not None:
        info.setdefault("start_logp", -float(cands[0][0]))
        info.update({"map_logp": -float(fun), "chosen": ("start", "powell", "polish")[which],
                     "converged": bool(which == 1 and best.success or which == 2 and (polish.success or best.success)),
                     "powell_converged": bool(best.success), "polish_converged": bool(polish.success)})
    return x


def run_chain(post: Posterior, x_map: np.ndarray, cov: np.ndarray, rng: np.random.Generator, *,
               burn: int, max_steps: int, n_tau: float, check_every: int, progress):
    k = len(x_map)
    nwalkers = max(S.CAL_MIN_WALKERS, 2 * k + 2)
    nwalkers += nwalkers % 2
    lo, hi = post.space.lo[post.free], post.space.hi[post.free]
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(k))
    p0 = x_map + 0.5 * rng.standard_normal((nwalkers, k)) @ chol.T
    span = hi - lo
    p0 = np.clip(p0, lo + 1e-6 * span, hi - 1e-6 * span)
    # differential-evolution moves mix faster than the stretch move on these near-Gaussian,
    # strongly correlated posteriors (measured: tau about half)
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(nwalkers, k, post, vectorize=True, moves=moves)
    emcee_seed = int(rng.integers(2**32 - 1))
    state = np.random.RandomState(emcee_seed).get_state()
    sampler.random_state = state
    if not np.array_equal(sampler.random_state[1], state[1]):  # emcee's setter swallows errors
        raise RuntimeError("could not seed emcee's random state")
    st = sampler.run_mcmc(p0, burn, progress=False)
    sampler.reset()
    steps, tau = 0, np.full(k, np.nan)
    converged = False
    while steps < max_steps:
        n = min(check_every, max_steps - steps)
        st = sampler.run_mcmc(st, n, progress=False)
        steps += n
        # a walker that has not moved yet has a zero autocovariance: emcee returns NaN for
        # tau (and warns) without raising; that is not convergence
        with np.errstate(invalid="ignore", divide="ignore"):
            try:
                tau = sampler.get_autocorr_time(tol=n_tau)
                converged = bool(np.all(np.isfinite(tau)))
            except emcee.autocorr.AutocorrError as err:
                tau = err.tau
        tau_max = float(np.max(tau[np.isfinite(tau)])) if np.any(np.isfinite(tau)) else math.inf
        if progress:
            progress(f"    {steps} steps, tau_max {tau_max:.1f}, n/tau {steps / tau_max:.0f} (need {n_tau})")
        if converged:
            break
    acc = float(np.mean(sampler.acceptance_fraction))
    thin = max(1, int(np.min(tau) / 2)) if np.all(np.isfinite(tau)) else 1
    chain = sampler.get_chain(flat=True, thin=thin)
    conv = {"tau": [float(t) for t in tau], "n_steps": steps, "n_burn": burn, "n_walkers": nwalkers,
            "n_tau": float(steps / tau_max), "n_tau_required": n_tau, "acceptance": acc,
            "converged": bool(converged and S.CAL_ACCEPTANCE_RANGE[0] <= acc <= S.CAL_ACCEPTANCE_RANGE[1]),
            "emcee_seed": emcee_seed, "thin": thin}
    return chain, conv
