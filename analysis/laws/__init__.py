"""Transferable laws of the paper's parameters across haze states (issue 20).

A *haze state* is what a simulator knows about its haze: the scene parameters of
``hazestudy render --set`` (``h``, ``mfp`` per channel or ``visibility`` + ``angstrom``,
``albedo``, ``g``, ``sun_elevation``, ``eye_z``). The laws map its dimensionless
variables (:data:`analysis.laws.features.VARIABLES`, computed per colour channel by
:func:`analysis.laws.features.variables`) to the paper's parameters in dimensionless
form, per regime (``inside``: eye below the layer top; ``above``: eye above it):

* ``log_mfp_ratio``      log(lambda_fit / lambda_c), lambda_c the channel's true mean free path;
* ``log_delta_lambda``   log(delta * lambda_c);
* ``log_n0_over_white``  log(N0 / W_c), W the scene white (:func:`analysis.perception.scene_white`);
* ``a`` is a display preference (held at the simulator's 0.1), not a law.

The laws document (``results/laws.json``, ``numbers["laws"]``) is::

    {"schema": 1,
     "regimes": {REGIME: {
         "domain": {VARIABLE: [lo, hi], ...},      # what was calibrated (per channel)
         "targets": {TARGET: LAW, ...},
         ...evidence: states, residuals, held-out errors...}},
     ...}

    LAW = {"form": "loglinear", "features": [FEATURE, ...], "coef": [c, ...],
           "residual_rms": ..., "heldout_rms": ..., ...}
          # TARGET = sum_i coef_i * FEATURE_i(variables)   (feature "one" is the intercept)
        | {"form": "table", "axes": [{"feature": FEATURE, "values": [x0 < x1 < ...]}, ...],
           "values": nested list (one level per axis), ...}
          # multilinear interpolation in the features' coordinates, clamped at the edges
        | {"form": "none", "note": why}
          # too few states identify the target: it takes its physical value (0: lambda_fit =
          # lambda_c, delta = 1/lambda_c, N0 = W) and a user is warned
        | {"form": "derived", "expression": "log_n_eye_over_white + exp(log_delta_lambda) * eye_depth_mfp"}
          # (added by analysis.laws.fit) the only derived form: regime inside fits the light at the
          # eye, target ``log_n_eye_over_white`` = log(N(z_eye) / W) with N(z_eye) = N0 exp(-delta
          # (h - z_eye)) (what an image from inside pins), as a loglinear or table LAW; its
          # ``log_n0_over_white`` is then this expression of the other two laws and the variable
          # eye_depth_mfp. :func:`analysis.laws.fit.targets_at` and
          # :func:`analysis.laws.evaluate.evaluate_targets` evaluate all three targets.

A regime also holds (additive, written by :mod:`hazestudy.stages.laws`): ``states``, a list of
``{"state": {scene params}, "variables": {VARIABLE: [r, g, b]}, "fit": {...}, "error_de00":
{METHOD: {"median", "p90", "n"}}, ...}`` with METHOD among ``paper_fit`` (its own MAP),
``paper_law`` / ``paper_law_heldout`` (parameters from the laws, in sample / fitted without
the state's fold), ``paper_physical``, ``paper_joint``, ``table``, ``twostream``; and
``error_summary`` (per METHOD over the states).

Features are named entries of :data:`analysis.laws.features.FEATURES`, each with its
NumPy and its GLSL expression in one place, so the law a shader evaluates is the law
the study fitted. The fitting is :mod:`analysis.laws.fit`; the evaluation (NumPy, and
the model parameters it gives) :mod:`analysis.laws.evaluate`; the GLSL export
:mod:`analysis.glsl.laws`.
"""
