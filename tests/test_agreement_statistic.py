"""The study's one agreement test (:mod:`analysis.agreement`): the mean and variance of a
mean over passes (:mod:`analysis.passes`), the moments and the simulated band of the chi^2
statistic, its power on synthetic images, and its empirical null: independent renders of one scene (different
seeds, heavy-tailed path weights at albedo 0.999 included) must be accepted."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis import agreement as A

from tolerances import BINOMIAL_SIGMAS, EXACT

#: Synthetic images: pixels, passes, draws of the band's calibration check, its alpha.
PIXELS, PASSES, DRAWS, CHECK_ALPHA = 256, 8, 2000, 0.2
#: Empirical null: film [px], samples per pass, passes per image, independent image pairs.
NULL_FILM, NULL_SPP, NULL_PASSES, NULL_PAIRS = 16, 16, 8, 3
NULL_CASES = {"inside_albedo_0.999": ("inside", {"albedo": 0.999}),
              "above_down_albedo_0.999": ("above_down", {"albedo": 0.999})}


def test_mean_and_variance_of_the_mean():
    rng = np.random.default_rng(7)
    passes = rng.normal(3.0, 2.0, size=(5, 2, 2, 3))
    mean, var = A.mean_and_variance(passes)
    np.testing.assert_allclose(mean, passes.sum(0) / 5, rtol=EXACT)
    np.testing.assert_allclose(var, ((passes - mean) ** 2).sum(0) / 4 / 5, rtol=EXACT)
    with pytest.raises(ValueError, match="2 passes"):
        A.mean_and_variance(passes[:1])


@pytest.mark.parametrize("nu", [5.0, 7.0, 15.0])
def test_z2_moments_are_those_of_f_1_nu(nu):
    mean, var = A.z2_moments(nu)
    assert float(mean) == pytest.approx(stats.f(1, nu).mean(), rel=EXACT)
    assert float(var) == pytest.approx(stats.f(1, nu).var(), rel=EXACT)
    assert not np.isfinite(A.z2_moments(4.0)[1])


def test_band_rejects_student_t_images_at_its_stated_rate():
    """Images of Student-t z (nu = K - 1): the band at CHECK_ALPHA rejects that fraction of
    them, within BINOMIAL_SIGMAS binomial standard errors."""
    nu = np.full(PIXELS, PASSES - 1.0)
    lo, hi = A.chi2_band(nu, CHECK_ALPHA)
    rng = np.random.default_rng(3)
    r = (rng.standard_t(nu, size=(DRAWS, PIXELS)) ** 2).sum(1) / A.z2_moments(nu)[0].sum()
    rate = np.mean((r < lo) | (r > hi))
    assert abs(rate - CHECK_ALPHA) < BINOMIAL_SIGMAS * np.sqrt(CHECK_ALPHA * (1 - CHECK_ALPHA) / DRAWS), rate


def _synthetic(rng, bias=0.0, k=PASSES):
    truth = rng.uniform(1.0, 2.0, size=(16, 16))
    passes = truth * (1.0 + bias) + rng.normal(0.0, 0.1, size=(k, 16, 16)) * truth
    return truth, *A.mean_and_variance(passes)


def test_agreeing_biased_and_overconfident_images():
    rng = np.random.default_rng(11)
    truth, m, v = _synthetic(rng)
    assert A.compare(truth, 0.0, None, m, v, PASSES).verdict == A.AGREE
    truth, m, v = _synthetic(rng, bias=0.05)
    got = A.compare(truth, 0.0, None, m, v, PASSES)
    assert got.verdict == A.DISAGREE and not got.no_bias, got
    truth, m, v = _synthetic(rng)
    got = A.compare(truth, 0.0, None, m, v / 2, PASSES)  # the variance understated two-fold
    assert got.verdict == A.DISAGREE and got.chi2_dof > got.chi2_band[1], got
    assert A.compare(truth, 0.0, None, m, v, A.MIN_PASSES - 1).verdict == A.FEW_PASSES
    assert A.compare(truth[:2, :2], 0.0, None, m[:2, :2], v[:2, :2], PASSES).verdict == A.FEW_PIXELS


@pytest.mark.parametrize("case", [pytest.param(c, marks=[pytest.mark.slow] if i else []) for i, c in enumerate(NULL_CASES)])
def test_independent_renders_of_one_scene_agree(case):
    """The empirical null: NULL_PAIRS pairs of independent renders of one scene (disjoint
    seeds) are each accepted (all of them, at ALPHA = 1e-3, with probability > 99 %), and
    the same pairs with their variances understated two-fold are each rejected."""
    from hazestudy.checks import integrator_check as ic
    from hazestudy.scenes import resolve

    kind, over = NULL_CASES[case]
    spec = resolve(kind, {"width": NULL_FILM, "height": NULL_FILM, **over})
    p = ic.render_spec(spec, "haze", 2 * NULL_PAIRS * NULL_PASSES, NULL_SPP, 100).passes
    images = [A.mean_and_variance(p[i:i + NULL_PASSES]) for i in range(0, len(p), NULL_PASSES)]
    for (ma, va), (mb, vb) in zip(images[::2], images[1::2]):
        got = A.compare(ma, va, NULL_PASSES, mb, vb, NULL_PASSES)
        assert got.ok, f"{case}: {got}"
        assert A.compare(ma, va / 2, NULL_PASSES, mb, vb / 2, NULL_PASSES).verdict == A.DISAGREE
