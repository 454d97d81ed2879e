"""The realistic field (:func:`analysis.power_law_field.power_law_lognormal`): reproducible by seed, its
coefficient of variation, its clear gaps and its spectral law measured on generated arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from analysis import fields, power_law_field

#: One array of 64^2 x 32 cells, 6.25 m horizontally, outer scale 200 m (a quarter of the
#: 400 m array): the fit runs from twice the outer wavenumber to half Nyquist.
SHAPE, SPACING, OUTER = (32, 64, 64), (100.0 / 32, 6.25, 6.25), 200.0
K_LO, K_HI = 2 * 2 * math.pi / OUTER, 0.5 * math.pi / SPACING[2]
SEEDS = range(4)
#: The seed-to-seed scatter of one array's measured slope is 0.056 (12 seeds); of the mean of
#: four, 0.028: the tolerance is 3.5 of those.
SLOPE_TOL = 0.1


def _grid_slope(slope: float) -> float:
    """The slope the fit expects on this grid: the line spectrum along x is the synthesis's
    spectral weights summed over the other two axes (not the continuum's
    ``(k^2 + k0^2)^(-slope/2)``: the transverse sum stops at Nyquist)."""
    kz, ky, kx = fields._wavenumbers(SHAPE, SPACING)
    p3 = (kx**2 + ky**2 + kz**2 + (2 * math.pi / OUTER) ** 2) ** (-(slope + 2) / 2)
    e = p3.sum(axis=(0, 1))[: SHAPE[2] // 2 + 1]
    k = 2 * math.pi * np.fft.rfftfreq(SHAPE[2], SPACING[2])
    sel = (k >= K_LO) & (k <= K_HI)
    return float(np.polyfit(np.log(k[sel]), np.log(e[sel]), 1)[0])


def test_reproducible_by_seed():
    a, b = (power_law_field.power_law_lognormal(SHAPE, SPACING, 1.0, OUTER, 7) for _ in range(2))
    assert a.dtype == np.float32 and np.array_equal(a, b)
    assert not np.array_equal(a, power_law_field.power_law_lognormal(SHAPE, SPACING, 1.0, OUTER, 8))


def test_kolmogorov_cv_and_gaps():
    d = [power_law_field.power_law_lognormal(SHAPE, SPACING, 1.0, OUTER, s) for s in SEEDS]
    assert all(abs(float(x.mean()) - 1.0) < 1e-5 for x in d)
    assert np.mean([fields.measured_cv(x) for x in d]) == pytest.approx(1.0, abs=0.05)
    s = math.sqrt(math.log(2.0))
    gaps = norm.cdf((math.log(0.2) + s * s / 2) / s)  # 6.5 %: clear gaps at CV 1
    assert np.mean([(x < 0.2).mean() for x in d]) == pytest.approx(gaps, abs=0.01)


def test_spectral_law():
    slope = power_law_field.KOLMOGOROV_SLOPE
    d = [power_law_field.power_law_lognormal(SHAPE, SPACING, 1.0, OUTER, s) for s in SEEDS]
    # the law is the log's (a Gaussian field), measured on the arrays
    log_slope = np.mean([power_law_field.spectral_slope(np.log(x), SPACING, K_LO, K_HI) for x in d])
    assert log_slope == pytest.approx(_grid_slope(slope), abs=SLOPE_TOL)
    # d's own spectrum: the exponential moves power to small scales, never steeper than the log's
    d_slope = np.mean([power_law_field.spectral_slope(x, SPACING, K_LO, K_HI) for x in d])
    assert log_slope < d_slope < log_slope + 0.5


def test_bad_input():
    with pytest.raises(ValueError, match="cv"):
        power_law_field.power_law_lognormal(SHAPE, SPACING, 0.0, OUTER, 1)
    with pytest.raises(ValueError, match="slope"):
        power_law_field.power_law_lognormal(SHAPE, SPACING, 1.0, OUTER, 1, slope=0.5)
