"""The parameter sets the model is evaluated with (the paper's guess, physics, the scene's
fit, the joint fit) and their JSON form."""

from __future__ import annotations

import numpy as np

from analysis import model
from analysis.calibration import settings as CS
from analysis.calibration.settings import CAL_SHIPPED_SET
from analysis.model import HazeParams
from analysis.corrected.physics import ScenePhysics

from hazestudy.engines import disort as disort_render
from .context import Context

#: The calibration's priors of the physical parameters: (natural bounds, log-uniform).
PHYSICAL_PRIORS = {"mfp": (CS.CAL_MFP_PRIOR_M, True), "delta": (CS.CAL_DELTA_PRIOR_PER_M, True),
                   "n0": (CS.CAL_N0_PRIOR, True), "a": (CS.CAL_A_PRIOR, False)}


def near_prior_bound(name: str, values) -> bool:
    """Whether any of ``values`` of the physical parameter ``name`` lies within the
    calibration's ``CAL_PRIOR_BOUND_FRACTION`` of a prior bound (in the sampled coordinate:
    log for the log-uniform ones), the rule of :func:`analysis.calibration.identifiability.at_prior_bound`."""
    (lo, hi), log = PHYSICAL_PRIORS[name]
    t = np.asarray(values, float)
    if log:
        lo, hi, t = np.log(lo), np.log(hi), np.log(t)
    return bool(np.any(np.minimum(t - lo, hi - t) < CS.CAL_PRIOR_BOUND_FRACTION * (hi - lo)))


#: The shipped set of a fit in words (``CAL_SHIPPED_SET``).
SHIPPED_SET_NAME = {"map": "posterior mode (MAP)", "median": "posterior median"}[CAL_SHIPPED_SET]

#: Parameter sets the model is evaluated with: the physics, the scene's own fit, the
#: joint fit (one set for the whole layer: what a shader would ship). Figures show the
#: first of SHOWN_ORDER that exists.
SHOWN_ORDER = ("joint", "calibrated", "physical")


#: Every parameter set, in the report's order: the paper's guess ("physical": lambda =
#: 1/sigma_t, delta = 1/lambda), what physics predicts ("physics": delta = sigma_tr, N0
#: from the discrete-ordinates field at the top), this scene's fit, the joint fit.
PARAMETER_SETS = ("physical", "physics", "calibrated", "joint")


#: How each parameter set follows the scene's light, as a user applies it in a scene: N0
#: is light (it scales with the scene white W, per channel); lambda, delta and a describe
#: the haze and the display and are used as they are.
SET_RULES = {
    "physical": "N0 = 1 x W, the scene white, per channel; lambda = 1/sigma_t and delta = 1/lambda of the scene",
    "physics": "N0 = the scene's own discrete-ordinates mean radiance at the layer top (its sun and sky), per "
               "channel; lambda = 1/sigma_t and delta = sigma_tr of the scene",
    "calibrated": "N0 = (fitted N0 / W of the fitted scene) x W of this scene, per channel (the fit's MAP); lambda, delta, "
                  "a as fitted",
    "joint": "N0 = (fitted N0 / W of the joint fit's scenes) x W of this scene, per channel (the fit's MAP); lambda, "
             "delta, a as fitted (what results/recommended.json ships)",
}


def fitted_set(entry: dict, white) -> HazeParams:
    """A calibration result's shipped set (``CAL_SHIPPED_SET``: its MAP)
    instantiated for a scene of white ``white`` (3,): N0 as the fit's ratio to the white it was
    fitted under, times this scene's white (SET_RULES)."""
    m = entry[CAL_SHIPPED_SET]
    scale = np.asarray(white, float) / np.asarray(entry["white"], float)  # exactly 1 in the fitted scene's light
    return HazeParams(mfp=m["mfp"], delta=m["delta"], n0=np.asarray(m["n0"], float) * scale, a=m["a"])


def parameter_sets(ctx: Context, key: str | None, phys) -> dict:
    """The parameter sets as applied in a scene whose physical set is ``phys`` (its N0 is
    the scene white W): the paper's guess, the calibration of scene ``key`` and the joint
    fit, each instantiated for this scene by its rule in :data:`SET_RULES`."""
    cal = ctx.numbers.get("calibration") or {}
    white = np.asarray(phys.n0, float)
    sets = {"physical": phys}
    entry = (cal.get("scenes") or {}).get(key) if key else None
    if entry and entry.get(CAL_SHIPPED_SET):
        sets["calibrated"] = fitted_set(entry, white)
    if (cal.get("joint") or {}).get(CAL_SHIPPED_SET):
        sets["joint"] = fitted_set(cal["joint"], white)
    return sets


def sets_used(sets: dict, white) -> dict:
    """JSON record of the sets a case was evaluated with: each set's parameters as used,
    its N0 / W per channel and the rule it was instantiated by."""
    white = np.asarray(white, float)
    return {w: {**p.as_dict(), "n0_over_white": (np.asarray(p.n0, float) / white).tolist(), "rule": SET_RULES[w]}
            for w, p in sets.items()}


def shown_set(sets) -> str:
    return next(w for w in SHOWN_ORDER if w in sets)


def physics_params(meta: dict):
    """What physics alone predicts for the model's parameters: lambda = 1/sigma_t, delta =
    diffusion theory's sigma_tr (channel mean), N0 = the discrete-ordinates mean radiance
    at the layer top (sun included), a = the simulator's ``SIMULATOR_A`` (physics has no a)."""
    p = meta["params"]
    phys = model.physical_params(p)
    sigma_tr = float(np.mean(model.diffusion_sigma_tr(1.0 / np.asarray(p["mfp"], float),
                                                      np.asarray(p["albedo"], float), float(p["g"]))))
    n0 = [float(sol.mean_intensity(np.zeros(1))[1][0]) for sol in disort_render.solutions(p)]
    return model.HazeParams(mfp=phys.mfp, delta=sigma_tr, n0=np.asarray(n0), a=phys.a)


#: Names of the reference engines in the report.
REFERENCE_NAMES = {"disort": "discrete-ordinates", "mitsuba": "path-traced",
                   "perturbation": "3-D (perturbation estimator)"}


#: The parameter set a corrected method is evaluated with: the scene's own physics (it has
#: no free parameters; :class:`analysis.corrected.physics.ScenePhysics`).
CORRECTED_SET = "physics"


def method_sets(method: str, sets: dict, scene_params: dict) -> dict:
    """The parameter sets ``method`` is evaluated with: the paper's methods take every
    :class:`~analysis.model.HazeParams` set, a corrected method its scene's physics only."""
    if method in model.CORRECTED_METHODS:
        return {CORRECTED_SET: ScenePhysics.from_scene_params(scene_params)}
    return sets


def shown_for(method: str, shown: str) -> str:
    """The set shown in figures for ``method`` (``shown`` for the paper's methods)."""
    return CORRECTED_SET if method in model.CORRECTED_METHODS else shown
