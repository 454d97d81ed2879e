"""The test suite's shared tolerances, each a claim about how close two numbers must be
and why. A test imports the one that names its kind of comparison; a bound measured for
one figure (a regression guard such as ``test_corrected.TWOSTREAM_DE00``) stays beside
its test with its measurement.

Statistical checks are seeded, so each passes or fails the same way every run; the
significance says how likely a correct code would have failed with another seed.
"""

from __future__ import annotations

from scipy import stats

#: Rounding of float64: the same sums in another order, or a closed form against its own
#: algebraic rearrangement [1].
EXACT = 1e-12
#: Deterministic float64 maths against an independent float64 evaluation of the same
#: quantity (quadrature of a closed form, two closed forms, a fit to noise-free data) [1].
DETERMINISTIC = 1e-9
#: Numerical quadrature along rays of the medium (adaptive, against a closed form over
#: optical depths up to ~40: the quadrature's own error, not the code's) [1].
QUADRATURE = 1e-8
#: float32 evaluation (shader, Dr.Jit single precision) against float64 from the same
#: float32-rounded inputs [1].
FLOAT32 = 1e-4
#: Significance of a statistical check that tests one hypothesis (two-sided) [1].
ALPHA = 1e-3
#: Scalar z-tests: |z| < Z_MAX (two-sided p ~ 6e-5; used where a file makes many
#: such tests, so that the suite as a whole stays near ALPHA) [1].
Z_MAX = 4.0
#: A count from a known rate: within this many binomial standard errors (p ~ 6e-5) [1].
BINOMIAL_SIGMAS = 4.0


def ks_bound(samples: int, alpha: float = ALPHA) -> float:
    """Kolmogorov-Smirnov distance that ``samples`` draws of the right distribution exceed
    with probability ``alpha`` (asymptotic: ``kstwobign.isf(alpha) / sqrt(samples)``)."""
    return float(stats.kstwobign.isf(alpha)) / samples**0.5
