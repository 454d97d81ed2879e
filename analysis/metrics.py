"""Error metrics that separate the model's error from the reference's own noise.

Pure functions of arrays. A reference pixel is a Monte Carlo mean with an estimated
variance ``var`` of that mean; the model is deterministic.
"""

from __future__ import annotations

import numpy as np

#: Significance (in reference standard errors) above which a difference is the model's.
Z_SIGNIFICANT = 3.0
#: A reference whose relative standard error exceeds this cannot certify a model error
#: of the size the study cares about (5 % relative radiance) [1].
NOISY_REL_STD = 0.05 / Z_SIGNIFICANT

#: Relative standard error given to a reference pixel whose variance is zero (sky seen
#: through no medium, or a deterministic discrete-ordinates solution, stated accurate to
#: about 1e-4): such a pixel is decided, never "too noisy", and a model within this
#: fraction of it is consistent [1].
REFERENCE_REL_FLOOR = 1e-4

#: Labels of :func:`attribute`.
MODEL_ERROR, CONSISTENT, UNDECIDED = "model error", "consistent", "reference too noisy"


def relative_error(model: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Signed relative error ``(model - ref) / ref``; NaN where ``ref <= 0``."""
    model = np.asarray(model, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ref > 0, (model - ref) / ref, np.nan)


def relative_std(ref: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Relative standard error of a reference pixel, ``sqrt(var) / ref`` (NaN at ref <= 0)."""
    ref = np.asarray(ref, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ref > 0, np.sqrt(np.maximum(var, 0.0)) / ref, np.nan)


def reference_sd(ref: np.ndarray, var: np.ndarray, rel_floor: float = REFERENCE_REL_FLOOR) -> np.ndarray:
    """Standard error of a reference pixel, ``sqrt(var + (rel_floor * ref)^2)``.

    The floor makes a zero-variance pixel (exact sky, a deterministic solution) an
    exact-but-finite reference instead of an undefined one."""
    ref = np.asarray(ref, dtype=np.float64)
    return np.sqrt(np.maximum(np.asarray(var, dtype=np.float64), 0.0) + (rel_floor * ref) ** 2)


def zscore(model: np.ndarray, ref: np.ndarray, var: np.ndarray, rel_floor: float = REFERENCE_REL_FLOOR) -> np.ndarray:
    """``(model - ref) / sd`` with ``sd`` from :func:`reference_sd`; where ``sd`` is 0
    (a zero reference with zero variance) 0 if the model equals it, else +-inf."""
    diff = np.asarray(model, dtype=np.float64) - np.asarray(ref, dtype=np.float64)
    sd = reference_sd(ref, var, rel_floor)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(sd > 0, diff / np.where(sd > 0, sd, 1.0), np.where(diff == 0, 0.0, np.sign(diff) * np.inf))


def channel_mean_variance(var: np.ndarray, passes: np.ndarray | None = None) -> np.ndarray:
    """Variance of the channel mean ``(R + G + B) / 3`` of a reference pixel (..., 3) -> (...).

    The channels of one path-traced pass share their paths, so their errors are
    correlated (in a grey scene R = G = B exactly, and ``mean(var) / 3`` would understate
    the variance three-fold). With the individual passes (K, ..., 3) the variance is
    measured, ``var_k(mean_c) / K``; without them the bound of perfectly correlated
    channels, ``mean_c(sd)^2``, which is exact for grey scenes."""
    if passes is not None and len(passes) >= 2:
        lum = np.asarray(passes, dtype=np.float64).mean(-1)
        return lum.var(axis=0, ddof=1) / len(passes)
    return np.mean(np.sqrt(np.maximum(np.asarray(var, dtype=np.float64), 0.0)), axis=-1) ** 2


def attribute(model, ref, var, z_max: float = Z_SIGNIFICANT, noisy: float = NOISY_REL_STD):
    """Classify each pixel: the model's error, consistent with the reference, or undecided.

    A difference is attributed to the model only where it exceeds ``z_max`` standard
    errors of the reference. Where it does not, the pixel is "consistent" if the
    reference is precise (relative standard error below ``noisy``), else the
    reference was too noisy to decide. Returns an array of the three labels.
    """
    z = np.abs(zscore(model, ref, var))
    sd = reference_sd(ref, var)
    precise = (relative_std(ref, sd**2) <= noisy) | (sd == 0)  # sd = 0: an exact zero reference
    out = np.full(np.shape(z), UNDECIDED, dtype=object)
    out[z > z_max] = MODEL_ERROR
    out[(z <= z_max) & precise] = CONSISTENT
    return out


def fractions(labels: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float]:
    """Share of each :func:`attribute` label among the pixels in ``mask``."""
    labels = np.asarray(labels)
    if mask is not None:
        labels = labels[np.asarray(mask, dtype=bool)]
    n = max(labels.size, 1)
    return {k: float(np.count_nonzero(labels == k)) / n for k in (MODEL_ERROR, CONSISTENT, UNDECIDED)}


def robust_summary(values: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float]:
    """Median, 90th percentile and RMS of ``|values|`` over finite, masked entries."""
    v = np.abs(np.asarray(values, dtype=np.float64))
    if mask is not None:
        v = v[np.asarray(mask, dtype=bool)]
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": float("nan"), "p90": float("nan"), "rms": float("nan"), "n": 0}
    return {
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "rms": float(np.sqrt(np.mean(v**2))),
        "n": int(v.size),
    }


def crossover_time(time_s: np.ndarray, ref_error: np.ndarray, model_error: float) -> float:
    """Render time at which the reference's error falls to ``model_error``.

    Fits ``err = c t^p`` to the measured (time, error) pairs in log-log (p is about
    -1/2 for Monte Carlo) and solves for ``err = model_error``. Returns the time in
    seconds (NaN if the fit is impossible).
    """
    t = np.asarray(time_s, dtype=np.float64)
    e = np.asarray(ref_error, dtype=np.float64)
    ok = (t > 0) & (e > 0) & np.isfinite(t) & np.isfinite(e)
    if np.count_nonzero(ok) < 2 or not model_error > 0:
        return float("nan")
    p, logc = np.polyfit(np.log(t[ok]), np.log(e[ok]), 1)
    if p >= 0:
        return float("nan")
    return float(np.exp((np.log(model_error) - logc) / p))


def crossover_measured(time_s: np.ndarray, ref_error: np.ndarray, model_error: float) -> dict:
    """Where the path tracer's measured error curve crosses ``model_error``, inside the
    measured range only (log-log interpolation between the two bracketing points).

    Returns ``{"status": ..., "time_s": t}``: ``"crossed"`` with the interpolated time;
    ``"before the first measured point"`` (the path tracer is already better at its first
    point, ``time_s`` = that time, an upper bound); ``"beyond the measured range"``
    (never reached, ``time_s`` None); ``"no data"``."""
    t = np.asarray(time_s, dtype=np.float64)
    e = np.asarray(ref_error, dtype=np.float64)
    ok = (t > 0) & (e > 0) & np.isfinite(t) & np.isfinite(e)
    t, e = t[ok], e[ok]
    if t.size == 0 or not np.isfinite(model_error):
        return {"status": "no data", "time_s": None}
    if e[0] <= model_error:
        return {"status": "before the first measured point", "time_s": float(t[0])}
    below = np.nonzero(e <= model_error)[0]
    if below.size == 0:
        return {"status": "beyond the measured range", "time_s": None}
    k = int(below[0])
    if model_error <= 0:
        return {"status": "crossed", "time_s": float(t[k])}
    f = (np.log(model_error) - np.log(e[k - 1])) / (np.log(e[k]) - np.log(e[k - 1]))
    return {"status": "crossed", "time_s": float(np.exp(np.log(t[k - 1]) + f * (np.log(t[k]) - np.log(t[k - 1]))))}


#: Bin verdicts of :func:`bin_verdict`.
HOLDS, FAILS, BIN_UNDECIDED = "holds", "fails", "undecided"
#: Two-sided level of the bootstrap interval a bin verdict is decided by [1].
BIN_ALPHA = 0.05
#: Bootstrap resamples of a bin verdict [1].
BIN_BOOTSTRAP = 400


def debiased_median(err: np.ndarray, noise: np.ndarray) -> float:
    """``sqrt(max(median(err)^2 - median(noise)^2, 0))``: a bin's median error with the
    references' own noise (one standard error, same units) removed in quadrature."""
    m, n = float(np.median(err)), float(np.median(noise)) if np.size(noise) else 0.0
    return float(np.sqrt(max(m * m - n * n, 0.0)))


def bin_verdict(err: np.ndarray, noise: np.ndarray, threshold: float, rng: np.random.Generator,
                alpha: float = BIN_ALPHA, n_boot: int = BIN_BOOTSTRAP) -> dict:
    """Decide one atlas bin: does the model's error stay within ``threshold``?

    The statistic is :func:`debiased_median` of the bin's pixels; its two-sided
    ``1 - alpha`` bootstrap percentile interval (pixels resampled with their noise)
    decides: ``holds`` if the whole interval is ``<= threshold``, ``fails`` if it is all
    above, else ``undecided`` (the data cannot tell at this level). Returns the verdict,
    the statistic and the interval."""
    err = np.asarray(err, dtype=np.float64).ravel()
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), err.shape).ravel()
    ok = np.isfinite(err) & np.isfinite(noise)
    err, noise = err[ok], noise[ok]
    if err.size < 3:
        return {"verdict": BIN_UNDECIDED, "stat": float("nan"), "lo": float("nan"), "hi": float("nan"), "n": int(err.size)}
    idx = rng.integers(0, err.size, size=(n_boot, err.size))
    e, nz = np.median(err[idx], axis=1), np.median(noise[idx], axis=1)
    boot = np.sqrt(np.maximum(e * e - nz * nz, 0.0))
    lo, hi = np.quantile(boot, [alpha / 2, 1 - alpha / 2])
    verdict = HOLDS if hi <= threshold else FAILS if lo > threshold else BIN_UNDECIDED
    return {"verdict": verdict, "stat": debiased_median(err, noise), "lo": float(lo), "hi": float(hi),
            "n": int(err.size)}


def power_law_exponent(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = (x > 0) & (y > 0)
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])
