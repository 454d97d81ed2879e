"""The study's realistic patchy field: a periodic lognormal field whose log has a power-law
(Kolmogorov) spectrum between an outer scale and the grid (:func:`power_law_lognormal`),
and the line spectra that measure the law on an array (:func:`line_spectrum`,
:func:`spectral_slope`). Built on :mod:`analysis.fields`' periodic Gaussian synthesis; a
module of its own so that the scene layer, which imports :mod:`analysis.fields`, and every
product keyed on its code do not depend on it."""

from __future__ import annotations

import math

import numpy as np

from analysis.fields import _check_grid, _gaussian_field, _wavenumbers


#: The realistic field's default spectral law: the Gaussian's 1-D (line-cut) spectrum
#: falls as ``k^-KOLMOGOROV_SLOPE`` (Kolmogorov's 5/3) in its inertial range [1].
KOLMOGOROV_SLOPE = 5.0 / 3.0


def power_law_lognormal(shape, spacing, cv, outer_scale, seed, slope: float = KOLMOGOROV_SLOPE) -> np.ndarray:
    """Periodic lognormal field of unit mean and coefficient of variation ``cv`` whose log
    has a power-law spectrum: ``d = exp(s G) / mean(exp(s G))``, ``s^2 = ln(1 + cv^2)``,
    ``G`` a periodic Gaussian field (sample mean 0, variance 1) of isotropic 3-D spectral
    density ``P3(k) = (k^2 + k0^2)^(-(slope + 2) / 2)`` (von Karman), ``k0 = 2 pi /
    outer_scale`` [1/m]: every line cut of ``G`` (and of ``ln d``, which is ``s G`` plus a
    constant) has the 1-D spectrum ``E(k) ~ k^-slope`` between the outer scale and the
    grid scale (Nyquist), flat below ``k0``: with ``slope`` 5/3, Kolmogorov's law
    (:data:`KOLMOGOROV_SLOPE`), the usual model of cloud and aerosol fields. ``d`` itself
    is measured, not assumed: its spectrum follows ``G``'s slope to within the
    lognormal's mixing of scales (tests/test_fields.py states how closely). The
    variance sits at the outer scale, so the field has large clear gaps and dense
    blobs: at ``cv = 1`` the fraction of cells with ``d < 0.2`` is
    ``Phi((ln 0.2 + s^2/2) / s)`` = 6.5 % (as :func:`lognormal`'s) and its correlation
    length (:func:`correlation_length`) is a fraction of the outer scale, measured on the
    array."""
    shape, spacing = _check_grid(shape, spacing)
    if not (math.isfinite(cv) and cv > 0):
        raise ValueError(f"fields.power_law_lognormal: cv={cv!r} must be > 0")
    if not (outer_scale > 0 and math.isfinite(outer_scale)):
        raise ValueError(f"fields.power_law_lognormal: outer_scale={outer_scale!r} must be > 0 [m]")
    if not 1.0 <= slope <= 4.0:
        raise ValueError(f"fields.power_law_lognormal: slope={slope!r} must lie in [1, 4] (a 1-D spectral index)")
    k2 = sum(c * c for c in _wavenumbers(shape, spacing))
    k0 = 2.0 * np.pi / float(outer_scale)
    g = _gaussian_field(shape, spacing, (k2 + k0 * k0) ** (-(slope + 2.0) / 2.0), np.random.default_rng(seed))
    d = np.exp(math.sqrt(math.log1p(cv * cv)) * g)
    return (d / d.mean()).astype(np.float32)


def line_spectrum(d, spacing, axis: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``(k, E)``: the 1-D power spectrum of ``d - mean(d)`` along ``axis`` (``|FFT|^2``
    averaged over the other axes) at the positive angular wavenumbers ``k`` [1/m] up to
    Nyquist."""
    d = np.asarray(d, dtype=np.float64)
    n, h = d.shape[axis], float(np.broadcast_to(spacing, 3)[axis])
    f = np.fft.rfft(d - d.mean(), axis=axis)
    e = (np.abs(f) ** 2).mean(axis=tuple(a for a in range(d.ndim) if a != axis % d.ndim))
    k = 2.0 * np.pi * np.fft.rfftfreq(n, h)
    return k[1:], e[1:]


def spectral_slope(d, spacing, k_lo: float, k_hi: float, axes=(1, 2)) -> float:
    """The log-log least-squares slope of :func:`line_spectrum` over ``k_lo <= k <= k_hi``
    [1/m], the spectra of ``axes`` averaged (default the horizontal ones) [1]."""
    k, e = line_spectrum(d, spacing, axes[0])
    e = np.mean([line_spectrum(d, spacing, a)[1] for a in axes], axis=0) if len(axes) > 1 else e
    sel = (k >= k_lo) & (k <= k_hi)
    if sel.sum() < 3:
        raise ValueError(f"fields.spectral_slope: fewer than 3 wavenumbers in [{k_lo:g}, {k_hi:g}] /m")
    return float(np.polyfit(np.log(k[sel]), np.log(e[sel]), 1)[0])
