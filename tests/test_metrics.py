"""The pieces that produce the report's verdicts: noise model, attribution, bin verdicts,
crossover. Each has a case that fails on the defect a referee found."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import metrics


def test_channel_mean_variance_of_grey_render_is_not_divided_by_three():
    rng = np.random.default_rng(1)
    k = 16
    grey = rng.normal(1.0, 0.1, size=(k, 50, 50, 1)).repeat(3, axis=-1)  # R = G = B, shared paths
    var = grey.var(axis=0, ddof=1) / k
    measured = metrics.channel_mean_variance(var, grey)
    bound = metrics.channel_mean_variance(var)
    assert np.allclose(measured, var[..., 0])
    assert np.allclose(bound, var[..., 0])
    assert not np.allclose(measured, var.mean(-1) / 3)  # the old, sqrt(3)-short noise


def test_z_fraction_beyond_three_sigma_matches_gaussian():
    """On a synthetic reference with known noise, |z| > 3 occurs 0.27 % of the time."""
    rng = np.random.default_rng(7)
    n, k = 200_000, 32
    truth = np.full(n, 2.0)
    passes = truth[None, :, None] + rng.normal(0, 0.3, size=(k, n, 1)).repeat(3, -1)
    mean = passes.mean(0)
    lum_var = metrics.channel_mean_variance(passes.var(0, ddof=1) / k, passes)
    z = metrics.zscore(truth, mean.mean(-1), lum_var, rel_floor=0.0)
    frac = np.mean(np.abs(z) > 3)
    # Student t with k-1 dof: P(|t_31| > 3) = 0.0053; the Gaussian 0.0027 holds for known variance
    from scipy import stats

    p = 2 * stats.t.sf(3, k - 1)
    assert abs(frac - p) < 4 * np.sqrt(p * (1 - p) / n)
    z_known = (truth - mean.mean(-1)) / np.sqrt(0.09 / k)
    p0 = 2 * stats.norm.sf(3)
    assert abs(np.mean(np.abs(z_known) > 3) - p0) < 4 * np.sqrt(p0 * (1 - p0) / n)


def test_zero_variance_pixels_are_decided():
    ref = np.array([1.0, 1.0, 0.0, 0.0])
    model = np.array([1.0, 1.5, 0.0, 0.1])
    z = metrics.zscore(model, ref, np.zeros(4))
    assert np.all(~np.isnan(z))
    assert z[0] == 0 and z[1] > 1e3 and z[2] == 0 and np.isinf(z[3])
    labels = metrics.attribute(model, ref, np.zeros(4))
    assert list(labels) == [metrics.CONSISTENT, metrics.MODEL_ERROR, metrics.CONSISTENT, metrics.MODEL_ERROR]


@pytest.mark.parametrize("true_median, verdict", [(0.5, "holds"), (6.0, "fails"), (2.0, "undecided")])
def test_bin_verdict_uses_the_statistic_of_the_bin(true_median, verdict):
    """A bin of 1000 pixels whose per-pixel noise (1.5) is close to the threshold (2) is
    still decided when its median is clearly on one side: the old test (median against
    3 x per-pixel noise) called the 6.0 bin undecided."""
    rng = np.random.default_rng(3)
    err = np.abs(rng.normal(true_median, 0.3, 1000))
    out = metrics.bin_verdict(err, np.zeros(1000), 2.0, rng)
    assert out["verdict"] == verdict
    assert out["lo"] <= out["stat"] <= out["hi"]


def test_bin_verdict_removes_reference_noise():
    rng = np.random.default_rng(4)
    noise = np.full(2000, 3.0)
    err = np.full(2000, 3.05)  # all of it is the reference's noise
    assert metrics.bin_verdict(err, noise, 2.0, rng)["verdict"] == "holds"


def test_crossover_only_inside_the_measured_range():
    t = np.array([1.0, 2.0, 4.0, 8.0])
    e = np.array([0.4, 0.28, 0.2, 0.14])
    c = metrics.crossover_measured(t, e, 0.24)
    assert c["status"] == "crossed" and 2.0 < c["time_s"] < 4.0
    assert metrics.crossover_measured(t, e, 0.5)["status"] == "before the first measured point"
    beyond = metrics.crossover_measured(t, e, 0.01)
    assert beyond["status"] == "beyond the measured range" and beyond["time_s"] is None
