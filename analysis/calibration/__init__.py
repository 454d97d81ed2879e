"""Bayesian calibration of the paper's model with emcee: lambda, delta, N0 (a held fixed).

The package follows the fit's flow: :mod:`.datasets` (the data) -> :mod:`.parameters`
(the space and priors, settings in :mod:`.settings`) -> :mod:`.likelihood` ->
:mod:`.identifiability` (what the data cannot tell) -> :mod:`.sampling` (MAP, emcee)
-> :mod:`.summary` -> :mod:`.fit` (one fit) -> :mod:`.run` (every scene and the joint fit); :mod:`.corner` draws posteriors;
:mod:`.correlation` (the correlated misfit), :mod:`.coverage` (the intervals checked on
a known answer), :mod:`.recalibration` (the shipped intervals set by that check) and :mod:`.validation` (held-out errors, the fits per viewing regime).

Data and likelihood
-------------------
A :class:`Dataset` is one scene: a reference image (mean radiance ``m`` and the
variance ``v`` of that mean, per pixel and channel) with its per-pixel
:class:`~analysis.model.Geometry`, or a light-profile probe (rows = depths ``dz`` below
the layer top). The log-likelihood is a sum of independent Gaussian terms:

* linear radiance, per pixel and channel, with variance
  ``v + (s * model)^2 + (CAL_VAR_FLOOR_REL * mean(m))^2``: the Monte Carlo variance
  plus a relative model-discrepancy scale ``s`` (a free parameter per scene). Image
  pixels are compared with :func:`analysis.model.radiance`, probe rows with eq. (6)
  ``N(dz) = N0 exp(-delta dz)``. This pins lambda, delta and N0.
* perceptual, for image scenes: the CIELAB difference vector between the model's
  Weber-Fechner display (eqs. 9/10, :func:`analysis.model.display`) and the reference,
  Gaussian per component with variance ``CAL_PERCEPTUAL_SIGMA_DE^2 + t^2`` (stated
  scale: one CIELAB unit, plus a free perceptual discrepancy ``t``). One frame per
  scene (:mod:`analysis.perception`): the scene white
  ``W = (E_sun sin(sun_elevation) + pi L_sky) / pi`` per channel
  (:func:`analysis.perception.scene_white`, the radiance of a white Lambertian
  surface under the scene's sun and sky above the layer), fixed by the scene and
  never by a fit parameter. One display model (docs/PHYSICS.md 3.6): the reference is
  ``Lab(m / W)``, the model ``Lab(display / W)`` with ``display`` the radiance the
  model's display shows (the haze colour (9) shown as the stray radiance it stands for
  on its Weber-Fechner scale). The fitted N0 enters the display as the model's light at
  the layer top, never the frame (a frame that followed N0 let a fit move the white
  instead of matching the image). a cancels wherever the factor (9) is not clamped: no
  image pins it, so the fit holds it at ``SIMULATOR_A`` (a display preference).

A dataset with both kinds selected (the default for renders) puts the same reference
pixels into both terms. The perceptual scale is a stated tolerance, not the
reference's noise, so this term is a second, perceptual criterion on the same data,
not independent information.

Channels. A dataset whose three channels are copies of one (mean and variance equal
to ``CAL_GREY_RTOL``, :attr:`Dataset.is_grey`: a grey scene, whose renders carry the
same noise in R, G and B) is ONE observation per pixel, not three: the linear term
uses one channel (the model's channel mean, which in a grey fit is every channel),
the perceptual term L* only (a* = b* = 0 under a grey white). Counting three would
make the posterior sqrt(3) too narrow. A fit of grey datasets only is a grey fit:
one shared ``n0`` and one ``mfp`` (``map`` still reports ``n0`` and ``mfp`` as three
equal numbers). Coloured datasets keep three channels and three CIELAB components
per pixel with a diagonal noise covariance: the renders carry one variance per
channel and no cross-channel covariance. The channels of one path sampler share
their paths, so their errors are correlated; where that correlation is strong a
coloured posterior is too narrow (up to sqrt(3), as in the grey case). This is
not corrected here.

Correlated misfit (:mod:`.correlation`, the stated choice). The model misses the
references by a spatially smooth field (the residual at the MAP shares its sign over
tens of pixels), so the independent-pixel terms above make the intervals far too
narrow. The fit is two-pass (``misfit="neff"``, the default ``CAL_MISFIT``): at the MAP
of the independent-pixel posterior each dataset's standardized residual field over all
its valid pixels gives, per term, its 2-D integrated autocorrelation ``A`` [pixels]
(masked FFTs), the effective sample size of the subsample
``n_eff = n_used / (1 + (n_used / n_valid)(A - 1))``, and the term's log-likelihood is
tempered by ``w = n_eff / n_used`` (variance inflated by ``1 / w``); the MAP (and the
Fisher fixes) are found again and emcee samples the tempered posterior. The result
records, per fit, ``misfit.per_dataset[key][term]``: ``n_used``, ``n_valid``,
``area_px``, ``correlation_length_px`` (``sqrt(A / 2 pi)``), ``n_eff`` and ``weight``.
Why not a Gaussian-process discrepancy: it needs a kernel and hyper-parameters per scene
that the same pixels would have to fit, its cost grows as the cube of the pixels, and
a stationary kernel is the same assumption the effective sample size makes. What it
does not do: model the field's shape (the MAP is the independent-pixel one where one
term dominates), or the correlation between the linear and perceptual terms (both use
the same pixels, see above). :mod:`.coverage` checks the intervals on a known answer
under misfit fields made otherwise (the study's own residual fields, shifted and
flipped, or an exponential-kernel field); the parameter they cover on real data is a
pseudo-true one, set by the pixels and their weights. The posterior's equal-tailed intervals
of delta and N0 under-cover there (their ridge posterior is skewed, its mode off-centre, and
the misfit along the model's gradients is absorbed by the parameters, so the residual cannot
show it), so the intervals a fit ships hold the MAP and are recalibrated on that check
(:mod:`.recalibration`): the posterior's interval about the MAP at the split-conformal level
of the check's emcee fits, scored held out by field and by mechanism.

Reference N0. One definition: the scene white ``W`` above, per channel; it is the
start value of N0 and its value when the fit fixes it. N0 itself stays a free
parameter (the model's mean light at the layer top); the result reports
``n0_over_white`` = fitted N0 / W per channel, the number that transfers to other
lighting. (The probe's shallowest depth measures the mean radiance, fluence / 4 pi,
which is a different quantity.)

Priors (:mod:`analysis.calibration.settings`, ``CAL_*``): log-uniform lambda, delta, N0, s, t;
a is held at ``SIMULATOR_A`` in every fit (``fixed: true``, a display preference; its
prior ``CAL_A_PRIOR`` is unused). Sampling is in ``log`` of the log-uniform parameters.

Parameters the data cannot constrain are detected, never silently fitted: (i)
structurally, and fixed (``fixed: true`` with a note: a always, see above; a probe says
nothing about lambda; an image in which no pixel enters the haze says nothing about
lambda or delta); (ii) from the Fisher information at the MAP: a physical parameter whose
Laplace posterior sd (prior precision added) exceeds ``CAL_UNCONSTRAINED_RATIO`` of its
prior sd is not identified (``identified: false``, listed in ``not_identified``, a note):
it stays free and is sampled over its prior, so its interval is prior-wide, not a
measurement (fixing it at a reference value, as this code once did, shipped a zero-width
interval at a value that is not the pseudo-true one: docs/DESIGN.md). A ratio in
``physical`` of a parameter the fit fixed is None (``not_measured`` says why).
Every fitted parameter (discrepancy scales included) whose median lies within
``CAL_PRIOR_BOUND_FRACTION`` of a prior bound is flagged ``at_prior_bound``; pairs of
fitted parameters with posterior ``|rho| > CAL_DEGENERATE_RHO`` are listed in
``degenerate`` and both carry ``degenerate_with``.

Pixel subsampling (the only reduction of the data): at most ``max_pixels`` valid
pixels per scene, one per stratum of ``n_valid / max_pixels`` consecutive valid pixels
in raster order, jittered within the stratum by the calibration's seeded generator.
Each pixel keeps its own variance, so the posterior stays unbiased and only widens;
``tests/test_calibrate.py`` checks that full and subsampled medians agree.

Sampling: MAP by scipy.optimize (Powell with the prior box as a barrier, then
L-BFGS-B; :func:`~analysis.calibration.sampling.find_map`) from physical start values (N0 = W, delta = sigma_tr);
walkers started around it with the Laplace covariance; emcee ``EnsembleSampler``
with ``vectorize=True`` (the model is evaluated for each walker, each image at once);
its random state seeded explicitly from ``seed`` (recorded). Burn-in is discarded;
the chain runs until it is ``CAL_N_TAU`` integrated autocorrelation times long
(``get_autocorr_time(tol=CAL_N_TAU)``) or ``max_steps``, else ``converged: false``
and a warning.
"""

from __future__ import annotations

from .datasets import CHANNELS, Dataset, combine_renders, dataset_from_render, joint_compatible, load_dataset
from .errors import (
    BadPixelsError,
    CalibrationInputError,
    CalibrationWarning,
    MissingRenderError,
    MixedScenesError,
    ShapeMismatchError,
)
from .fit import fit
from .run import calibrate, write_calibration
from .likelihood import BatchModel, Posterior
from .parameters import Param, Space
from .summary import QUANTILES

__all__ = ["CHANNELS", "Dataset", "combine_renders", "dataset_from_render", "joint_compatible", "load_dataset",
           "BadPixelsError", "CalibrationInputError", "CalibrationWarning", "MissingRenderError", "MixedScenesError",
           "ShapeMismatchError", "calibrate", "fit", "write_calibration", "BatchModel", "Posterior", "Param", "Space",
           "QUANTILES"]
