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


def zscore(model: np.ndarray, ref: np.ndarray, var: np.ndarray) -> np.ndarray:
    """``(model - ref) / sqrt(var)``; NaN where the variance is zero."""
    with np.errstate(divide="ignore", invalid="ignore"):
        sd = np.sqrt(np.maximum(np.asarray(var, dtype=np.float64), 0.0))
        return np.where(sd > 0, (np.asarray(model) - np.asarray(ref)) / sd, np.nan)


def attribute(model, ref, var, z_max: float = Z_SIGNIFICANT, noisy: float = NOISY_REL_STD):
    """Classify each pixel: the model's error, consistent with the reference, or undecided.

    A difference is attributed to the model only where it exceeds ``z_max`` standard
    errors of the reference. Where it does not, the pixel is "consistent" if the
    reference is precise (relative standard error below ``noisy``), else the
    reference was too noisy to decide. Returns an array of the three labels.
    """
    z = np.abs(zscore(model, ref, var))
    rel_sd = relative_std(ref, var)
    out = np.full(np.shape(z), UNDECIDED, dtype=object)
    out[z > z_max] = MODEL_ERROR
    out[(z <= z_max) & (rel_sd <= noisy)] = CONSISTENT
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


def power_law_exponent(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = (x > 0) & (y > 0)
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])
