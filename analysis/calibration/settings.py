"""The calibration's priors and sampler settings, each a named constant with its unit."""

from __future__ import annotations

#: Priors. Log-uniform bounds of the mean free path lambda [m].
CAL_MFP_PRIOR_M = (0.1, 1.0e4)
#: Log-uniform bounds of the profile decay constant delta (6) [1/m].
CAL_DELTA_PRIOR_PER_M = (1.0e-5, 10.0)
#: Log-uniform bounds of the layer-top mean radiance N0 [radiance units].
CAL_N0_PRIOR = (1.0e-6, 1.0e3)
#: Uniform bounds of the Weber-Fechner parameter a (9) [1].
CAL_A_PRIOR = (0.0, 1.0)
#: Log-uniform bounds of the relative model-discrepancy scale s: likelihood variance
#: of a linear pixel = MC variance + (s * model)^2 [1].
CAL_DISCREPANCY_PRIOR = (1.0e-4, 1.0)
#: Stated scale of the perceptual residual: one CIELAB unit (dE*ab; a just-noticeable
#: difference is ``analysis.perception.JND_DEAB``) [CIELAB units].
CAL_PERCEPTUAL_SIGMA_DE = 1.0
#: Log-uniform bounds of the perceptual discrepancy t: perceptual variance per L*a*b*
#: component = CAL_PERCEPTUAL_SIGMA_DE^2 + t^2 [CIELAB units].
CAL_PERCEPTUAL_DISCREPANCY_PRIOR_DE = (1.0e-2, 100.0)
#: Most pixels per scene the likelihood uses (stratified subsample) [px].
CAL_MAX_PIXELS = 600
#: Convergence: run to at least this many integrated autocorrelation times [1].
CAL_N_TAU = 50
#: Burn-in steps (discarded) after starting around the MAP [steps].
CAL_BURN_STEPS = 300
#: Most production steps before giving up and flagging converged = false [steps].
CAL_MAX_STEPS = 4000
#: Autocorrelation check interval [steps].
CAL_CHECK_EVERY = 250
#: Fewest walkers (at least 2 * dimensions + 2 are used) [1].
CAL_MIN_WALKERS = 24
#: A parameter whose Laplace posterior sd exceeds this fraction of its prior sd is
#: not identified by the data: it is flagged and sampled over its prior (not fixed) [1].
CAL_UNCONSTRAINED_RATIO = 0.5
#: A posterior median closer to a prior bound than this fraction of the prior range
#: (in the sampled, log or linear, coordinate) is flagged as unconstrained [1].
CAL_PRIOR_BOUND_FRACTION = 0.02
#: Acceptance fractions outside this range are flagged [1].
CAL_ACCEPTANCE_RANGE = (0.1, 0.9)
#: Floor of the linear likelihood's variance, relative to the mean reference squared
#: (keeps noise-free pixels, e.g. clear sky, finite) [1].
CAL_VAR_FLOOR_REL = 1.0e-6
#: A dataset's three channels count as identical (a grey scene: one channel carries all
#: the information, the others are copies of it, noise included) when its mean and
#: variance images agree across channels to this relative tolerance (float32 renders
#: stored and combined in float64) [1].
CAL_GREY_RTOL = 1.0e-6
#: Two fitted parameters whose posterior correlation exceeds this in absolute value are
#: reported as a degenerate pair (``degenerate`` in the result) [1].
CAL_DEGENERATE_RHO = 0.95
#: The parameter set a fit ships (results/recommended.json, the report's evaluation of the
#: calibrated and joint sets, ``model --calibration``, ``shader --params``): the MAP, the
#: posterior's mode (the result also holds the ``median``). Not the median: under the
#: tempered likelihood (correlated misfit) a marginal can run flat to a prior bound, and
#: its median then moves with that arbitrary bound while the mode stays where the data put it.
CAL_SHIPPED_SET = "map"
#: The model of the correlated misfit (analysis/calibration/correlation.py): "neff" tempers
#: each term by its effective sample size at the first MAP; "independent" treats the pixels
#: as independent (the intervals are then too narrow, see the coverage check).
CAL_MISFIT = "neff"
