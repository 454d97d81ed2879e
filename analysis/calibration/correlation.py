"""The correlated misfit: an effective sample size per dataset and likelihood term.

The stated choice (docs: :mod:`analysis.calibration` "Correlated misfit"). The
likelihood's Gaussian terms treat the subsampled pixels as independent, but the model
misses the references by a spatially smooth field, so neighbouring residuals share
their sign and n pixels carry far less than n pixels' worth of information about
lambda, delta and N0. We do not model the field itself (a Gaussian-process
discrepancy would need a kernel and its hyper-parameters per scene, and its cost grows
with the cube of the pixel count); we measure how correlated it is and count the
pixels accordingly:

1. at the MAP of the independent-pixel posterior, the standardized residual field
   ``r / sqrt(var)`` of every valid pixel (all of them, not only the subsample),
   per channel / CIELAB component, on the image grid;
2. its centred autocorrelation ``rho(l)`` over all 2-D lags ``l``, computed with
   masked FFTs (zero-padded, normalised by the number of valid pixel pairs at each
   lag), averaged over the channels;
3. the correlation area ``A = sum_{|l| < R} rho(l)`` [pixels], the 2-D integrated
   autocorrelation, summed over the disc inside the radius where the radially averaged
   ``rho`` first falls to ``2 / sqrt(n_valid)``, the noise of one lag's estimate (a
   window in Sokal's sense: beyond it the sum adds noise, and white noise would count
   its chance positive rings as correlation);
4. for ``n_used`` pixels subsampled at density ``f = n_used / n_valid`` from that field
   each pixel is correlated with ``1 + f (A - 1)`` of the others' worth, so
   ``n_eff = n_used / (1 + f (A - 1))`` (``n_valid / A`` when every pixel is used) and
   the term's log-likelihood is tempered by ``w = n_eff / n_used`` (its variance
   inflated by ``1 / w``): the composite-likelihood magnitude adjustment.

The MAP of a single term is unchanged by the tempering (the priors are flat in the
sampled coordinates); the curvature, hence the Laplace and emcee intervals, widen by
``1 / sqrt(w)``. Where several terms carry different weights, the MAP moves: the fit
is two-pass (MAP -> residual field -> ``w`` -> MAP and emcee on the tempered posterior).

The correlation length reported is ``sqrt(A / (2 pi))`` [pixels], the standard
deviation of a Gaussian kernel with the same correlation area (``tests`` check it on
fields of known correlation). Assumption stated: the misfit is stationary over the
image (one ``A`` per image and term); the centred estimate ignores the residual's
mean over the image, which the parameters absorb at the MAP. A field of a few values (a
probe's six depths) cannot show a correlation above the noise of its estimate: its
weight stays 1 (the independent-value count), an upper bound on its information.
"""

from __future__ import annotations

import numpy as np

#: The correlation window ends where the radial correlation first falls to this many
#: standard errors of one lag's estimate, ``1 / sqrt(n_valid)`` [1].
NEFF_WINDOW_NOISE = 2.0
#: The tempering factor is at most 1 and at least this (a field correlated over the whole
#: image still counts as a few independent values) [1].
NEFF_MIN_WEIGHT = 1.0e-4


def autocorrelation(field: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Centred autocorrelation ``rho`` of ``field`` (H, W) or (H, W, C) over valid pixels.

    Returns (2H-1, 2W-1) with lag (0, 0) at the centre; channels are averaged (weighted
    by their variance). Lags with fewer than a quarter of the valid pixels' pairs are NaN.
    """
    f = np.asarray(field, dtype=np.float64)
    if f.ndim == 2:
        f = f[..., None]
    h, w, c = f.shape
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, bool)
    m = m & np.all(np.isfinite(f), axis=2)
    n = int(m.sum())
    if n < 2:
        return np.full((2 * h - 1, 2 * w - 1), np.nan)
    shape = (2 * h - 1, 2 * w - 1)
    mf = np.fft.rfft2(m.astype(np.float64), shape)
    pairs = np.fft.irfft2(mf * np.conj(mf), shape)
    num = np.zeros(shape)
    var_sum = 0.0
    for k in range(c):
        x = np.where(m, f[..., k], 0.0)
        x = np.where(m, x - x[m].mean(), 0.0)
        fx = np.fft.rfft2(x, shape)
        num += np.fft.irfft2(fx * np.conj(fx), shape)
        var_sum += float(np.sum(x * x))
    if var_sum <= 0:
        return np.full(shape, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (num / np.maximum(pairs, 1e-9)) / (var_sum / n)
    rho[pairs < 0.25 * n - 0.5] = np.nan
    return np.fft.fftshift(rho)


def correlation_area(rho: np.ndarray, n: int) -> tuple[float, float]:
    """``(A, R)``: the integrated autocorrelation [pixels] inside the window radius ``R``
    [pixels], where the radially averaged ``rho`` first falls to the noise of one lag's
    estimate from ``n`` pixels, ``2 / sqrt(n)`` (see the module docstring)."""
    noise = NEFF_WINDOW_NOISE / np.sqrt(max(n, 1))
    h2, w2 = rho.shape
    cy, cx = h2 // 2, w2 // 2
    yy, xx = np.mgrid[:h2, :w2]
    r = np.hypot(yy - cy, xx - cx)
    rb = np.rint(r).astype(int)
    ok = np.isfinite(rho)
    sums = np.bincount(rb[ok], weights=rho[ok], minlength=rb.max() + 1)
    counts = np.bincount(rb[ok], minlength=rb.max() + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        radial = sums / counts
    radius = len(radial)
    for k in range(1, len(radial)):
        if counts[k] == 0 or not radial[k] > noise:
            radius = k
            break
    inside = ok & (r < radius)
    return float(max(np.sum(rho[inside]), 1.0)), float(radius)


def effective_size(field: np.ndarray, mask: np.ndarray, n_used: int) -> dict:
    """The effective sample size of ``n_used`` pixels subsampled from the valid pixels
    ``mask`` of the standardized residual ``field``: ``{"n_used", "n_valid", "area_px",
    "window_px", "correlation_length_px", "n_eff", "weight"}`` (module docstring)."""
    mask = np.asarray(mask, bool)
    n_valid = int(mask.sum())
    area, radius = correlation_area(autocorrelation(field, mask), n_valid)
    frac = n_used / max(n_valid, 1)
    n_eff = n_used / (1.0 + frac * (area - 1.0))
    weight = float(np.clip(n_eff / max(n_used, 1), NEFF_MIN_WEIGHT, 1.0))
    return {"n_used": int(n_used), "n_valid": n_valid, "area_px": area, "window_px": radius,
            "correlation_length_px": float(np.sqrt(area / (2 * np.pi))), "n_eff": float(weight * n_used),
            "weight": weight}


def gaussian_field(shape, length_px: float, rng: np.random.Generator, kernel: str = "gaussian") -> np.ndarray:
    """A stationary zero-mean unit-variance random field (H, W) with correlation length
    ``length_px``: white noise filtered in Fourier space (periodic). ``kernel``:
    ``"gaussian"`` (correlation ``exp(-r^2 / (2 l^2))``) or ``"exponential"`` (a Matern-1/2
    field, correlation ``exp(-r / l)``: rough, with long tails)."""
    h, w = shape
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.fftfreq(w)[None, :]
    k2 = (2 * np.pi) ** 2 * (kx**2 + ky**2)
    if kernel == "gaussian":  # power spectrum of a Gaussian correlation of sd l: exp(-k^2 l^2 / 2) ...
        amp = np.exp(-k2 * length_px**2 / 4.0)  # ... its square root filters the noise
    elif kernel == "exponential":  # 2-D spectrum of exp(-r / l): (1 + k^2 l^2)^(-3/2)
        amp = (1.0 + k2 * length_px**2) ** -0.75
    else:
        raise ValueError(f"unknown kernel {kernel!r}: choose 'gaussian' or 'exponential'")
    noise = np.fft.fft2(rng.standard_normal((h, w)))
    f = np.real(np.fft.ifft2(noise * amp))
    return (f - f.mean()) / f.std()
