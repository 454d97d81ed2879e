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


class RidgeShear:
    """The sampled coordinate of the chain: each free log N0 replaced by the log of the light
    at the ridge's depth, ``c = log N0 - D delta`` (delta in its natural unit), the rest as they are.

    Eq. (6) gives the light at depth ``dz`` as ``N0 exp(-delta dz)``: pixels seen through
    depths near ``D`` measure ``log N0 - delta D`` well and each of N0, delta poorly, so the
    posterior is a ridge ``log N0 = c + D exp(log delta)`` that is curved in the (log delta,
    log N0) coordinates the priors are uniform in; the ensemble's affine moves follow a
    straight ridge but not a curved one (measured: tau grew with the chain, over 200 steps at
    4000, acceptance 0.07). In (log delta, c) the ridge is straight. The shear has a unit
    Jacobian, so the density is the same function and the priors stay what they are (the box
    test is done on the natural coordinates). ``D`` per N0 is read from the Laplace covariance
    at the MAP: the slope ``d log N0 / d log delta`` there over delta; D = 0 (no shear) where
    there is no free delta or the slope is not positive.
    """

    def __init__(self, post: Posterior, x_map: np.ndarray, cov: np.ndarray):
        names = [post.space.names[i] for i in post.free]
        self.u = names.index("delta") if "delta" in names else None
        self.v = [j for j, n in enumerate(names) if n == "n0" or n.startswith("n0_")]
        self.depth = np.zeros(len(self.v))
        if self.u is not None and cov[self.u, self.u] > 0:
            slope = np.array([cov[j, self.u] / cov[self.u, self.u] for j in self.v])
            self.depth = np.maximum(slope, 0.0) / math.exp(x_map[self.u])

    def forward(self, x: np.ndarray) -> np.ndarray:
        y = np.array(x, dtype=np.float64, copy=True)
        if self.u is not None:
            y[..., self.v] -= self.depth * np.exp(x[..., self.u])[..., None]
        return y

    def inverse(self, y: np.ndarray) -> np.ndarray:
        x = np.array(y, dtype=np.float64, copy=True)
        if self.u is not None:
            x[..., self.v] += self.depth * np.exp(y[..., self.u])[..., None]
        return x


def run_chain(post: Posterior, x_map: np.ndarray, cov: np.ndarray, rng: np.random.Generator, *,
              burn: int, max_steps: int, n_tau: float, check_every: int, progress):
    """emcee around the MAP (walkers from the Laplace covariance, inside the prior box), in the
    coordinates of :class:`RidgeShear`, until the chain is ``n_tau`` integrated
    autocorrelation times long (checked every ``check_every`` steps) or ``max_steps``; the
    chain comes back in the sampling coordinates of ``post``."""
    k = len(x_map)
    nwalkers = max(S.CAL_MIN_WALKERS, 2 * k + 2)
    nwalkers += nwalkers % 2
    lo, hi = post.space.lo[post.free], post.space.hi[post.free]
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(k))
    p0 = x_map + 0.5 * rng.standard_normal((nwalkers, k)) @ chol.T
    span = hi - lo
    p0 = np.clip(p0, lo + 1e-6 * span, hi - 1e-6 * span)
    shear = RidgeShear(post, x_map, cov)
    # differential-evolution moves mix faster than the stretch move on these near-Gaussian,
    # strongly correlated posteriors (measured: tau about half)
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(nwalkers, k, lambda y: post(shear.inverse(y)), vectorize=True, moves=moves)
    emcee_seed = int(rng.integers(2**32 - 1))
    state = np.random.RandomState(emcee_seed).get_state()
    sampler.random_state = state
    if not np.array_equal(sampler.random_state[1], state[1]):  # emcee's setter swallows errors
        raise RuntimeError("could not seed emcee's random state")
    st = sampler.run_mcmc(shear.forward(p0), burn, progress=False)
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
    chain = shear.inverse(sampler.get_chain(flat=True, thin=thin))
    conv = {"tau": [float(t) for t in tau], "n_steps": steps, "n_burn": burn, "n_walkers": nwalkers,
            "n_tau": float(steps / tau_max), "n_tau_required": n_tau, "acceptance": acc,
            "converged": bool(converged and S.CAL_ACCEPTANCE_RANGE[0] <= acc <= S.CAL_ACCEPTANCE_RANGE[1]),
            "emcee_seed": emcee_seed, "thin": thin, "ridge_depth_m": shear.depth.tolist()}
    return chain, conv
