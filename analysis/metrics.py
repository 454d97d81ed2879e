"""Error metrics that separate the model's error from the reference's own noise.

Pure functions of arrays. A reference pixel is a Monte Carlo mean with an estimated
variance ``var`` of that mean; the model is deterministic.
"""

from __future__ import annotations

import numpy as np

from .passes import mean_and_variance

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
        return mean_and_variance(np.asarray(passes, dtype=np.float64).mean(-1))[1]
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


#: Verdicts of :func:`image_verdict` and :func:`bin_decision`.
HOLDS, FAILS, BIN_UNDECIDED = "holds", "fails", "undecided"
#: The quantile [%] of a bin's or an image's CIEDE2000 a verdict is decided on: a bin
#: holds where 90 % of each of its images' pixels stay within the threshold, not merely
#: half of them (the median) [1].
DECIDE_PERCENTILE = 90.0
#: Quantiles [%] every atlas table reports.
REPORT_PERCENTILES = (50.0, 90.0, 95.0)
#: Reference standard errors each pixel's error is moved down and up to bound an image's
#: quantile (quantiles are monotone, so the bounds hold for the quantile itself) [1].
BIN_NOISE_Z = 2.0
#: Fewest distinct images (renders, duplicates dropped) a bin needs for a verdict: the
#: atlas's pixels come from a handful of designed images, not from a sample of scenes,
#: and a verdict must hold across them [1].
MIN_IMAGES = 3
#: Fewest pixels an image needs in a bin to count as one of the bin's images [1].
MIN_IMAGE_PIXELS = 5


def weighted_percentile(values: np.ndarray, weights: np.ndarray, q) -> np.ndarray:
    """Percentiles ``q`` [%] of ``values`` with non-negative ``weights`` (the weighted
    empirical distribution, interpolated between the mid-points of each value's weight;
    equal weights give numpy's "hazen" percentile). NaN if the weights sum to 0."""
    v = np.asarray(values, dtype=np.float64).ravel()
    w = np.broadcast_to(np.asarray(weights, dtype=np.float64), v.shape).ravel()
    ok = np.isfinite(v) & np.isfinite(w) & (w > 0)
    v, w = v[ok], w[ok]
    qs = np.atleast_1d(np.asarray(q, dtype=np.float64)) / 100.0
    if v.size == 0:
        return np.full(qs.shape, np.nan)
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order]
    cdf = (np.cumsum(w) - 0.5 * w) / w.sum()
    return np.interp(qs, cdf, v)


def stratified_weights(source: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Per-pixel weights that give every source (a study scene, or one sweep) the same
    total weight, every image within a source the same share of it and every pixel within
    an image the same share of that: no source dominates a pooled statistic because it
    has more images or more pixels. Sums to 1 over the given pixels."""
    source, image = np.asarray(source).ravel(), np.asarray(image).ravel()
    w = np.zeros(source.size)
    sources = list(dict.fromkeys(source.tolist()))
    for s in sources:
        in_s = source == s
        imgs = list(dict.fromkeys(image[in_s].tolist()))
        for im in imgs:
            sel = in_s & (image == im)
            w[sel] = 1.0 / (len(sources) * len(imgs) * np.count_nonzero(sel))
    return w


def image_verdict(err: np.ndarray, noise: np.ndarray, threshold: float, q: float = DECIDE_PERCENTILE,
                  z: float = BIN_NOISE_Z) -> dict:
    """One image's verdict over its pixels in a bin (or over its haze pixels, in a map):
    the ``q`` percentile of its CIEDE2000, bounded by the same percentile of the errors
    moved down and up by ``z`` reference standard errors (``noise``: the CIEDE2000 of one
    standard error; 0 for a noise-free reference). ``holds`` if the upper bound is at or
    below ``threshold``, ``fails`` if the lower bound is above it, else ``undecided`` (the
    reference's noise straddles it)."""
    err = np.asarray(err, dtype=np.float64).ravel()
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), err.shape).ravel()
    ok = np.isfinite(err) & np.isfinite(noise)
    err, noise = err[ok], noise[ok]
    if err.size == 0:
        return {"verdict": BIN_UNDECIDED, "q": float("nan"), "lo": float("nan"), "hi": float("nan"), "n": 0}
    qv = float(np.percentile(err, q))
    lo = float(np.percentile(np.maximum(err - z * noise, 0.0), q))
    hi = float(np.percentile(err + z * noise, q))
    verdict = HOLDS if hi <= threshold else FAILS if lo > threshold else BIN_UNDECIDED
    return {"verdict": verdict, "q": qv, "lo": lo, "hi": hi, "n": int(err.size)}


def bin_decision(err: np.ndarray, noise: np.ndarray, image: np.ndarray, threshold: float,
                 weights: np.ndarray | None = None, q: float = DECIDE_PERCENTILE,
                 min_images: int = MIN_IMAGES, min_pixels: int = MIN_IMAGE_PIXELS) -> dict:
    """Decide one atlas bin from the images its pixels come from, not from its pixels as if
    they were independent draws.

    ``image`` labels each pixel's render (duplicates already dropped). An image counts
    where it has at least ``min_pixels`` pixels in the bin; each counted image gets its
    own :func:`image_verdict` (its ``q`` percentile with the reference's noise). The bin
    ``holds`` where every counted image holds, ``fails`` where every one fails, and is
    ``undecided`` where they disagree (the verdict depends on the scene), where noise
    straddles the threshold, or where fewer than ``min_images`` images count. Returned
    beside the verdict: the image count, how many images hold and fail, the spread of the
    images' ``q`` percentiles and their noise bounds (``lo``, ``hi``), and the pooled
    median, p90 and p95 of the counted pixels under ``weights`` (default: every image
    weighted equally), ``stat`` being the pooled ``q`` percentile; ``n`` counts the
    counted images' pixels, ``n_all`` every finite pixel of the bin."""
    err = np.asarray(err, dtype=np.float64).ravel()
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), err.shape).ravel()
    image = np.asarray(image).ravel()
    w = (np.ones(err.size) if weights is None else np.asarray(weights, dtype=np.float64).ravel()).copy()
    ok = np.isfinite(err) & np.isfinite(noise)
    per = {}
    for im in dict.fromkeys(image[ok].tolist()):
        sel = ok & (image == im)
        if np.count_nonzero(sel) >= min_pixels:
            per[im] = (sel, image_verdict(err[sel], noise[sel], threshold, q))
    counted = np.zeros(err.size, bool)
    for im, (sel, _) in per.items():
        counted |= sel
        if weights is None:
            w[sel] = 1.0 / np.count_nonzero(sel)
    verdicts = [v["verdict"] for _, v in per.values()]
    k = len(per)
    holds, fails = verdicts.count(HOLDS), verdicts.count(FAILS)
    if k < min_images:
        verdict, reason = BIN_UNDECIDED, f"{k} image{'s' if k != 1 else ''} (fewer than {min_images})"
    elif holds == k:
        verdict, reason = HOLDS, f"holds in all {k} images"
    elif fails == k:
        verdict, reason = FAILS, f"fails in all {k} images"
    else:
        verdict, reason = BIN_UNDECIDED, (f"holds in {holds}, fails in {fails}, within noise in {k - holds - fails} "
                                          f"of {k} images")
    pooled = weighted_percentile(err[counted], w[counted], REPORT_PERCENTILES + (q,))
    qs = [v["q"] for _, v in per.values()]
    nan = float("nan")
    return {"verdict": verdict, "reason": reason, "images": k, "holds_in": holds, "fails_in": fails,
            "image_q_min": float(min(qs)) if qs else nan, "image_q_max": float(max(qs)) if qs else nan,
            "lo": float(min(v["lo"] for _, v in per.values())) if per else nan,
            "hi": float(max(v["hi"] for _, v in per.values())) if per else nan,
            "median": float(pooled[0]), "p90": float(pooled[1]), "p95": float(pooled[2]), "stat": float(pooled[3]),
            "quantile": q, "n": int(np.count_nonzero(counted)), "n_all": int(np.count_nonzero(ok))}


def decided_ranges(edges: list, verdicts: list) -> list:
    """Contiguous runs of adjacent bins whose verdict is ``holds``, as ``[low edge, high
    edge]``; an undecided or failing bin (or a gap between bins) ends a run: a range is
    built from decided bins only."""
    out = []
    for (a, b), v in zip(edges, verdicts):
        if v != HOLDS:
            out.append(None)
        elif out and out[-1] is not None and out[-1][1] == a:
            out[-1] = [out[-1][0], b]
        else:
            out.append([a, b])
    return [[float(a), float(b)] for a, b in (r for r in out if r is not None)]


def power_law_exponent(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = (x > 0) & (y > 0)
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])
