"""Agreement of two images of one scene pixel by pixel: one per-pixel chi^2 test and a
bias test, their acceptance derived from the number of pixels and passes.

A path-traced image is the mean of ``K`` independent passes; the variance of that mean is
``s^2 / K`` with ``s^2`` the sample variance of the passes
(:func:`analysis.passes.mean_and_variance`, re-exported here).
Two images ``a`` (the reference; noise-free when its variance is 0) and ``b`` agree when,
per pixel, ``z = (b - a) / sqrt(var_a + var_b)`` behaves as it must if both estimate the
same value. With variances estimated from the passes, ``z`` is Student-t distributed
with ``nu`` degrees of freedom (``K - 1`` against a noise-free reference, the
Welch-Satterthwaite ``nu`` between two noisy images), so ``z^2 ~ F(1, nu)`` with
``E[z^2] = nu / (nu - 2)``. :func:`compare` makes two tests at a stated significance
:data:`ALPHA` (the rate at which it rejects two images that do agree):

1. the chi^2 test: ``R = sum z^2 / sum E[z^2]`` over the ``N`` pixels must lie within
   the central ``1 - ALPHA / 2`` of its sampling distribution. That distribution is
   skewed (``z^2`` is heavy-tailed: its variance, ``2 nu^2 (nu - 1) / ((nu - 2)^2
   (nu - 4))``, is finite only for ``nu > 4``, hence at least :data:`MIN_PASSES` passes),
   so its quantiles are simulated (:func:`chi2_band`) rather than taken from a normal
   law; its standard error ``sqrt(sum Var z^2) / sum E z^2`` is reported beside it.
2. the bias test: the mean relative difference ``b / a - 1`` over the pixels (less its
   second-order ratio bias ``b var_a / a^3``) must lie within the two-sided
   ``ALPHA / 2`` normal quantile of its standard error (from the spread over pixels).

Between two noisy images the per-pixel Welch ``nu`` is computed from the same noisy
variances and comes out low, so ``E[z^2]`` is overstated and ``R`` sits a few per cent
below 1 (measured: 0.81-0.98, mean 0.91, over nine pairs of independent 8-pass renders at
16 x 16 px): against an excess the test is then slightly conservative, never the reverse.

The test is made only where it can see a failure: if the chi^2 band reaches above
``1 + RESOLVABLE_EXCESS`` the verdict is "too few pixels". tests/test_agreement.py
checks the rule against an empirical null: independent renders of one scene, heavy-tailed
path weights (albedo 0.999) included.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from .passes import mean_and_variance

__all__ = ["ALPHA", "Agreement", "MIN_PASSES", "RESOLVABLE_EXCESS", "chi2_band", "compare", "mean_and_variance",
           "z2_moments"]

#: Significance of the agreement test: the probability that it rejects two images that
#: estimate the same values, split equally between the chi^2 and the bias test [1].
ALPHA = 1e-3
#: Fewest passes for which the test is made: the variance of z^2 is finite only for
#: nu = K - 1 > 4 [passes].
MIN_PASSES = 6
#: The test must be able to see a chi^2 this much above its expectation: a wider band
#: (too few pixels) gives the verdict "too few pixels" [1].
RESOLVABLE_EXCESS = 1.0
#: Simulated images of the null distribution of R, and the most pixels one simulated
#: image holds (beyond, the band's half-widths are scaled by sqrt(pixels_sim / N), the
#: central-limit scaling; the skew left there is smaller still) [1].
NULL_DRAWS, NULL_MAX_PIXELS = 20000, 512
#: Seed of the simulated null distribution (the band is a deterministic function of N, nu).
NULL_SEED = 20111004
#: Verdicts of :func:`compare`.
AGREE, DISAGREE, FEW_PASSES, FEW_PIXELS = "agree", "DISAGREE", "too few passes", "too few pixels"


def z2_moments(nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of ``z^2`` for Student-t ``z`` with ``nu`` degrees of freedom
    (``nu / (nu - 2)``; ``2 nu^2 (nu - 1) / ((nu - 2)^2 (nu - 4))``, infinite for ``nu <= 4``)."""
    nu = np.asarray(nu, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(nu > 2, nu / (nu - 2.0), np.inf)
        var = np.where(nu > 4, 2.0 * nu**2 * (nu - 1.0) / ((nu - 2.0) ** 2 * (nu - 4.0)), np.inf)
    return mean, var


@functools.lru_cache(maxsize=256)
def _null_band(nu_key: tuple[float, ...], pixels: int, alpha: float) -> tuple[float, float]:
    nu = np.asarray(nu_key)
    rng = np.random.default_rng(NULL_SEED)
    expect = z2_moments(nu)[0].sum()
    draws = np.empty(NULL_DRAWS)
    chunk = max(1, 2_000_000 // len(nu))
    for i in range(0, NULL_DRAWS, chunk):
        n = min(chunk, NULL_DRAWS - i)
        draws[i:i + n] = (rng.standard_t(nu, size=(n, len(nu))) ** 2).sum(1) / expect
    lo, hi = np.quantile(draws, [alpha / 2, 1 - alpha / 2])
    scale = np.sqrt(len(nu) / pixels)
    return float(1.0 - (1.0 - lo) * scale), float(1.0 + (hi - 1.0) * scale)


def chi2_band(nu: np.ndarray, alpha: float = ALPHA / 2) -> tuple[float, float]:
    """The central ``1 - alpha`` interval of ``R = sum z^2 / sum E[z^2]`` over pixels of
    Student-t ``z`` with degrees of freedom ``nu`` (one per pixel), from
    :data:`NULL_DRAWS` simulated images of at most :data:`NULL_MAX_PIXELS` pixels (the
    pixels' ``nu`` represented by its quantiles, rounded to 0.1)."""
    nu = np.sort(np.asarray(nu, dtype=np.float64).ravel())
    n = len(nu)
    if n == 0:
        return float("nan"), float("nan")
    m = min(n, NULL_MAX_PIXELS)
    rep = nu[np.round(np.linspace(0, n - 1, m)).astype(int)]
    return _null_band(tuple(np.round(rep, 1).tolist()), n, float(alpha))


@dataclass(frozen=True)
class Agreement:
    """The outcome of :func:`compare`; ``verdict`` one of :data:`AGREE`, :data:`DISAGREE`,
    :data:`FEW_PASSES`, :data:`FEW_PIXELS`."""
    pixels: int
    passes: int  #: the fewer passes of the two images (a noise-free one counts as none)
    chi2_dof: float  #: R = sum z^2 / sum E[z^2]: 1 when the images agree
    chi2_se: float  #: its standard error under agreement
    chi2_band: tuple[float, float]  #: the accepted range of R at significance ALPHA / 2
    robust_chi2: float  #: median z^2 over its median under agreement (insensitive to a few pixels)
    median_z: float
    frac_z_gt_3: float
    mean_rel_diff: float  #: mean over pixels of b / a - 1 (ratio bias removed)
    mean_rel_diff_se: float  #: its standard error (from the spread over pixels)
    bias_limit: float  #: the accepted |mean_rel_diff| / mean_rel_diff_se
    no_bias: bool
    verdict: str

    @property
    def ok(self) -> bool:
        return self.verdict == AGREE

    def as_dict(self) -> dict:
        d = asdict(self)
        d["chi2_band"] = list(self.chi2_band)
        return d

    def __str__(self) -> str:
        lo, hi = self.chi2_band
        return (f"{self.verdict}: chi2/dof/E = {self.chi2_dof:.3f} +- {self.chi2_se:.3f} (accepted {lo:.3f}-{hi:.3f}), "
                f"mean rel diff = {self.mean_rel_diff:+.4f} +- {self.mean_rel_diff_se:.4f} "
                f"(accepted within {self.bias_limit:.2f} SE) over {self.pixels} pixels, {self.passes} passes")


def compare(ref, ref_var, ref_passes: int | None, img, img_var, img_passes: int, use=None,
            alpha: float = ALPHA) -> Agreement:
    """Agreement of ``img`` (mean, variance of the mean from ``img_passes`` passes) with
    ``ref`` (likewise; ``ref_passes`` None and ``ref_var`` 0 for a noise-free reference)
    on the pixels ``use`` (default all) where the variance is positive and ``ref > 0``."""
    a, b = np.asarray(ref, np.float64), np.asarray(img, np.float64)
    va = np.broadcast_to(np.asarray(ref_var if ref_var is not None else 0.0, np.float64), a.shape)
    vb = np.broadcast_to(np.asarray(img_var, np.float64), b.shape)
    ka = int(ref_passes) if ref_passes else None
    sel = np.ones(a.shape, bool) if use is None else np.asarray(use, bool).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        sel &= np.isfinite(a) & np.isfinite(b) & (va + vb > 0) & (a > 0)
        a, b, va, vb = a[sel], b[sel], va[sel], vb[sel]
        v = va + vb
        z = (b - a) / np.sqrt(v)
        nu = v**2 / ((va**2 / (ka - 1) if ka else 0.0) + vb**2 / (img_passes - 1))
        rel = b / a - 1.0 - b * va / a**3  # b / a - 1 is biased up by b var_a / a^3 (second order)
    n = z.size
    passes = min(img_passes, ka) if ka else img_passes
    nan = float("nan")
    mean_z2, var_z2 = z2_moments(nu)
    # the bias test needs no distribution of z: the spread over the pixels gives its error
    bias = float(rel.mean()) if n else nan
    bias_se = float(rel.std(ddof=1) / np.sqrt(n)) if n > 1 else nan
    limit = float(stats.norm.isf(alpha / 4))
    no_bias = bool(np.isfinite(bias_se) and abs(bias) <= limit * bias_se)
    finite_mean, finite_var = n and np.isfinite(mean_z2.sum()), n and np.isfinite(var_z2.sum())
    chi2 = float(np.sum(z**2) / mean_z2.sum()) if finite_mean else nan  # no expectation below nu = 2
    chi2_se = float(np.sqrt(var_z2.sum()) / mean_z2.sum()) if finite_var else nan  # nor a variance below 4
    robust = float(np.median(z**2) / np.median(stats.f.median(1, nu))) if n else nan
    median_z = float(np.median(z)) if n else nan
    frac = float(np.mean(np.abs(z) > 3)) if n else nan
    if passes < MIN_PASSES or n == 0:
        return Agreement(n, passes, chi2, chi2_se, (nan, nan), robust, median_z, frac, bias, bias_se, limit,
                         no_bias, FEW_PASSES)
    band = chi2_band(nu, alpha / 2)
    verdict = (FEW_PIXELS if band[1] > 1.0 + RESOLVABLE_EXCESS else
               AGREE if band[0] <= chi2 <= band[1] and no_bias else DISAGREE)
    return Agreement(n, passes, chi2, chi2_se, band, robust, median_z, frac, bias, bias_se, limit, no_bias, verdict)
