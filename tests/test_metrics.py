"""The pieces that produce the report's verdicts: noise model, attribution, bin decisions
over images, crossover. Each has a case that fails on the defect a referee found."""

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


def _images(*parts):
    """err, noise, image labels of a bin made of (label, errors) parts."""
    err = np.concatenate([np.asarray(e, float) for _, e in parts])
    image = np.concatenate([np.full(len(e), lab, dtype=object) for lab, e in parts])
    return err, np.zeros(err.size), image


def test_bin_decision_counts_images_not_pixels():
    """70,000 pixels of one image do not make a verdict: the old pixel bootstrap gave an
    interval [0.49, 0.51] ('holds') to a bin whose pixels all come from one image; and a
    large image that holds does not outvote two small ones that fail."""
    rng = np.random.default_rng(3)
    err, noise, image = _images(("a", np.abs(rng.normal(0.5, 0.05, 70_000))))
    one = metrics.bin_decision(err, noise, image, 2.0)
    assert one["verdict"] == "undecided" and one["images"] == 1 and one["n"] == 70_000
    err, noise, image = _images(("a", np.full(70_000, 0.5)), ("b", np.full(50, 5.0)), ("c", np.full(50, 6.0)))
    mixed = metrics.bin_decision(err, noise, image, 2.0)
    assert mixed["verdict"] == "undecided" and (mixed["holds_in"], mixed["fails_in"]) == (1, 2)
    assert mixed["median"] > 2.0  # images weighted equally: two of three images are at 5-6
    assert np.median(err) == 0.5  # what the pixel-weighted median said
    err, noise, image = _images(*((k, np.full(40, 0.5 + i)) for i, k in enumerate("abc")))
    assert metrics.bin_decision(err, noise, image, 3.0)["verdict"] == "holds"
    assert metrics.bin_decision(err + 3.0, noise, image, 3.0)["verdict"] == "fails"


def test_bin_decision_is_on_the_stated_quantile_not_the_median():
    """Up to half a bin's pixels may exceed the threshold under a median rule: 30 % of
    each image's pixels at 5 CIEDE2000 is not 'holds' at the 90th percentile."""
    part = np.r_[np.full(70, 0.5), np.full(30, 5.0)]
    err, noise, image = _images(*((k, part) for k in "abcd"))
    out = metrics.bin_decision(err, noise, image, 2.0)
    assert out["median"] < 2.0 and out["p90"] == 5.0 and out["quantile"] == 90.0
    assert out["verdict"] == "fails"


def test_bin_decision_with_noisy_references_is_undecided():
    """A bin whose errors are within the references' noise of the threshold is not
    decided (the old debiased median called a bin of pure noise 'holds')."""
    err, _, image = _images(*((k, np.full(100, 3.05)) for k in "abc"))
    assert metrics.bin_decision(err, np.full(err.size, 3.0), image, 2.0)["verdict"] == "undecided"
    assert metrics.bin_decision(err, np.full(err.size, 0.01), image, 2.0)["verdict"] == "fails"


def test_stratified_weights_let_no_source_dominate():
    """Nine sweep images of one scene and one other scene: each source gets half."""
    source = np.array(["sweep"] * 900 + ["scene"] * 10, dtype=object)
    image = np.array([f"s{i // 100}" for i in range(900)] + ["x"] * 10, dtype=object)
    w = metrics.stratified_weights(source, image)
    assert np.isclose(w.sum(), 1.0) and np.isclose(w[source == "scene"].sum(), 0.5)
    assert np.allclose([w[image == f"s{i}"].sum() for i in range(9)], 0.5 / 9)
    vals = np.r_[np.zeros(900), np.ones(10)]
    assert metrics.weighted_percentile(vals, w, 75)[0] == 1.0  # unweighted it would be 0
    v = np.random.default_rng(0).normal(size=101)
    assert np.allclose(metrics.weighted_percentile(v, np.ones(101), [10, 50, 90]),
                       np.percentile(v, [10, 50, 90], method="hazen"))


def test_validity_ranges_come_from_decided_bins_only():
    """An undecided bin ends a range instead of letting a threshold straddle decide it."""
    edges = [[0, 15], [15, 45], [45, 75], [75, 105], [105, 135]]
    v = ["holds", "holds", "undecided", "holds", "fails"]
    assert metrics.decided_ranges(edges, v) == [[0.0, 45.0], [75.0, 105.0]]
    assert metrics.decided_ranges(edges, ["undecided"] * 5) == []


def test_image_verdict_bounds_hold_the_quantile():
    rng = np.random.default_rng(1)
    err, noise = np.abs(rng.normal(1.0, 0.5, 500)), np.full(500, 0.1)
    v = metrics.image_verdict(err, noise, 2.0)
    assert v["lo"] <= v["q"] <= v["hi"] and v["q"] == np.percentile(err, 90)


def test_crossover_only_inside_the_measured_range():
    t = np.array([1.0, 2.0, 4.0, 8.0])
    e = np.array([0.4, 0.28, 0.2, 0.14])
    c = metrics.crossover_measured(t, e, 0.24)
    assert c["status"] == "crossed" and 2.0 < c["time_s"] < 4.0
    assert metrics.crossover_measured(t, e, 0.5)["status"] == "before the first measured point"
    beyond = metrics.crossover_measured(t, e, 0.01)
    assert beyond["status"] == "beyond the measured range" and beyond["time_s"] is None
