"""Per-pixel agreement of two path-traced renders of one scene (e.g. ``haze`` against
``volpath``), from their independent passes.

Each render is ``K`` passes (seeds ``seed + k``, as :mod:`hazestudy.engines.pathtracer`); pixels are
the channel mean (the channels of a grey medium are one sample, not three). Per pixel
``z = (a - b) / sqrt(var_a + var_b)`` with ``var = s^2 / K``. With variances estimated
from ``K`` passes, ``z`` is Student-t distributed with the Welch-Satterthwaite ``nu``, so
``E[z^2] = nu / (nu - 2)``; :func:`compare` reports ``chi^2/dof`` divided by that
expectation (1 when the two agree), and the mean relative difference ``b/a - 1`` with
its standard error (the second-order bias of a ratio of noisy means removed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: ``chi^2/dof / E`` must lie in this range for agreement (the test's criterion) [1].
CHI2_RANGE = (0.7, 1.4)
#: The mean relative difference must lie within this many standard errors of 0 [1].
MEAN_SIGMAS = 3.0
#: Noise amplitude A of the "patchy" case [1].
PATCHY_AMPLITUDE = 0.5
#: The density cases compared: name -> scene parameter overrides.
CASES = {"uniform": {}, "exponential": {"profile": "exponential"}, "soft_top": {"profile": "soft_top"},
         "patchy": {"noise_amplitude": PATCHY_AMPLITUDE}}


@dataclass
class Passes:
    """``passes`` (K, H, W) float64 channel means, and the render time of all of them:
    process CPU seconds (every Dr.Jit thread), robust to other jobs on shared cores."""
    passes: np.ndarray
    seconds: float

    @property
    def mean(self) -> np.ndarray:
        return self.passes.mean(0)

    @property
    def var(self) -> np.ndarray:
        """Variance of the mean over passes, ``s^2 / K``."""
        return self.passes.var(0, ddof=1) / len(self.passes)


def render_passes(mi, scene, passes: int, spp: int, seed: int, channel=None) -> Passes:
    """``passes`` independent renders of ``scene`` (seeds ``seed + k``), timed in process
    CPU seconds; pixels are the channel mean, or ``channel`` (0-2) if given."""
    out = []
    t0 = time.process_time()
    for k in range(passes):
        image = np.array(mi.render(scene, seed=seed + k, spp=spp), dtype=np.float64)[..., :3]
        out.append(image.mean(-1) if channel is None else image[..., channel])
    return Passes(np.stack(out), time.process_time() - t0)


def render_spec(spec, integrator: str, passes: int, spp: int, seed: int, file=None, rr_depth=None,
                channel=None) -> Passes:
    """``passes`` of the scene ``spec`` (a ``SceneSpec``; from scene ``file`` if given)
    with ``integrator`` at ``analysis.constants.MAX_DEPTH`` and ``rr_depth`` (default
    ``RR_DEPTH``, the references'); one warm-up sample first so that the timing excludes
    Dr.Jit's kernel compilation. ``channel`` as :func:`render_passes`."""
    from analysis import constants as C

    from hazestudy.infra.mitsuba_env import mitsuba

    mi = mitsuba()
    depth = {"spp": spp, "max_depth": C.MAX_DEPTH, "rr_depth": C.RR_DEPTH if rr_depth is None else rr_depth}
    scene = spec.load_file(file or spec.file, integrator, **depth)
    mi.render(scene, seed=max(seed - 1, 0), spp=spp)
    return render_passes(mi, scene, passes, spp, seed, channel)


@dataclass
class Agreement:
    chi2_ratio: float  #: chi^2/dof over its Student-t expectation nu/(nu-2)
    mean_rel: float  #: mean over pixels of b/a - 1 - b var_a / a^3 (ratio bias removed)
    mean_rel_se: float  #: its standard error
    pixels: int

    @property
    def ok(self) -> bool:
        lo, hi = CHI2_RANGE
        return lo <= self.chi2_ratio <= hi and abs(self.mean_rel) <= MEAN_SIGMAS * self.mean_rel_se

    def __str__(self) -> str:
        return (f"chi2/dof/E = {self.chi2_ratio:.3f} (range {CHI2_RANGE}), mean rel diff = "
                f"{self.mean_rel:+.4f} +- {self.mean_rel_se:.4f} over {self.pixels} pixels")


def compare(a: Passes, b: Passes) -> Agreement:
    """Agreement of ``b`` with ``a`` (pixels where both have variance and ``a > 0``)."""
    va, vb = a.var, b.var
    ka, kb = len(a.passes), len(b.passes)
    use = (va + vb > 0) & (a.mean > 0)
    z2 = (a.mean - b.mean)[use] ** 2 / (va + vb)[use]
    nu = (va + vb)[use] ** 2 / (va[use] ** 2 / (ka - 1) + vb[use] ** 2 / (kb - 1))
    expect = np.mean(nu / (nu - 2.0))
    ma, mb = a.mean[use], b.mean[use]
    # b/a - 1 is biased up by b var_a / a^3 (second order in a's noise: at 10 % noise, +1 %)
    rel = mb / ma - 1.0 - mb * va[use] / ma**3
    rel_var = (vb[use] + va[use] * (mb / ma) ** 2) / ma**2
    n = int(use.sum())
    return Agreement(float(np.mean(z2) / expect), float(rel.mean()), float(np.sqrt(rel_var.sum()) / n), n)


def efficiency(p: Passes) -> np.ndarray:
    """Per-pixel efficiency ``1 / (variance of one pass x CPU time of one pass)`` [1/s]."""
    k = len(p.passes)
    return 1.0 / (p.passes.var(0, ddof=1) * (p.seconds / k))
