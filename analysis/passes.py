"""The mean over K independent passes and the variance of that mean.

A path-traced image is the mean of ``K`` passes with independent seeds; the variance of
that mean is ``s^2 / K`` with ``s^2`` the sample variance of the passes (``ddof = 1``).
A leaf of its own, so that the products that use it (renders, metrics) do not depend on
the agreement test (:mod:`analysis.agreement`) that uses it too.
"""

from __future__ import annotations

import numpy as np


def mean_and_variance(passes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mean over the ``K`` passes (axis 0) and the variance of that mean,
    ``s^2 / K`` (sample variance, ``ddof = 1``), as float64."""
    stack = np.asarray(passes, dtype=np.float64)
    k = len(stack)
    if k < 2:
        raise ValueError(f"the variance of a mean needs at least 2 passes, got {k}")
    return stack.mean(0), stack.var(0, ddof=1) / k
