"""The parameter sets the model is evaluated with (the paper's guess, physics, the scene's
fit, the joint fit) and their JSON form."""

from __future__ import annotations

import numpy as np

from analysis import model
from analysis.model import HazeParams
from analysis.corrected.physics import ScenePhysics

from hazestudy.engines import disort as disort_render
from .context import Context

#: Parameter sets the model is evaluated with: the physics, the scene's own fit, the
#: joint fit (one set for the whole layer: what a shader would ship). Figures show the
#: first of SHOWN_ORDER that exists.
SHOWN_ORDER = ("joint", "calibrated", "physical")


#: Every parameter set, in the report's order: the paper's guess ("physical": lambda =
#: 1/sigma_t, delta = 1/lambda), what physics predicts ("physics": delta = sigma_tr, N0
#: from the discrete-ordinates field at the top), this scene's fit, the joint fit.
PARAMETER_SETS = ("physical", "physics", "calibrated", "joint")


def parameter_sets(ctx: Context, key: str | None, phys) -> dict:
    cal = ctx.numbers.get("calibration") or {}
    sets = {"physical": phys}
    entry = (cal.get("scenes") or {}).get(key) if key else None
    if entry and entry.get("map"):
        sets["calibrated"] = HazeParams.from_dict(entry["map"])
    if (cal.get("joint") or {}).get("map"):
        sets["joint"] = HazeParams.from_dict(cal["joint"]["map"])
    return sets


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
REFERENCE_NAMES = {"disort": "discrete-ordinates", "mitsuba": "path-traced"}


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
