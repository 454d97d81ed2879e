"""A hand-made laws document (both forms, two regimes, designed states with errors) whose
values a test can work out by hand: the tables are bilinear functions of their axes, which
multilinear interpolation reproduces exactly between the nodes."""

from __future__ import annotations

import copy
import math

import numpy as np

from analysis import constants as C
from analysis.laws.features import variables

#: inside: log_mfp_ratio = 0.2 - 0.1 log(tau_h) + 0.05 log(1 - albedo)
INSIDE_MFP = {"form": "loglinear", "features": ["one", "log_tau_h", "log_one_minus_albedo"],
              "coef": [0.2, -0.1, 0.05]}
#: inside: log_delta_lambda = table over (log_tau_h, mu_sun) of bilinear(x, y)
TAU_AXIS = [-1.0, 0.0, 1.0, 2.0]
MU_AXIS = [0.2, 0.6, 1.0]


def bilinear(x, y):
    return 0.1 + 0.3 * x - 0.5 * y + 0.2 * x * y


INSIDE_DELTA = {"form": "table", "axes": [{"feature": "log_tau_h", "values": TAU_AXIS},
                                          {"feature": "mu_sun", "values": MU_AXIS}],
                "values": [[bilinear(x, y) for y in MU_AXIS] for x in TAU_AXIS]}
#: inside: log_n0_over_white = -0.3 + 0.4 mu_sun - 0.2 log(max(eye_depth, 1e-3))
INSIDE_N0 = {"form": "loglinear", "features": ["one", "mu_sun", "log_eye_depth"], "coef": [-0.3, 0.4, -0.2]}
#: above: log_mfp_ratio = table over log_eye_height of 0.5 + 0.1 x, and a one-node g axis
HEIGHT_AXIS = [math.log(0.01), math.log(0.1), math.log(1.0)]
ABOVE_MFP = {"form": "table", "axes": [{"feature": "log_eye_height", "values": HEIGHT_AXIS},
                                       {"feature": "g", "values": [0.7]}],
             "values": [[0.5 + 0.1 * x] for x in HEIGHT_AXIS]}
ABOVE_DELTA = {"form": "loglinear", "features": ["one", "log_sigma_tr_lambda"], "coef": [0.1, 0.9]}
ABOVE_N0 = {"form": "loglinear", "features": ["one", "log_mu_sun", "angstrom"], "coef": [0.05, 0.3, -0.1]}

INSIDE_DOMAIN = {"tau_h": [0.5, 10.0], "albedo": [0.8, 0.99], "g": [0.0, 0.9], "mu_sun": [0.2, 1.0],
                 "eye_depth_mfp": [0.1, 5.0]}
ABOVE_DOMAIN = {"tau_h": [0.2, 5.0], "mu_sun": [0.2, 1.0], "eye_height_h": [0.01, 1.0]}
#: The methods the laws' stage scores at each state (the paper's with three sources of parameters).
METHODS = ("paper_law_heldout", "paper_law", "paper_fit", "table", "twostream")
#: Settings every designed state shares (a state with another profile is warned about).
SETTINGS = {"profile": C.PROFILE, "sun_irradiance": C.SUN_IRRADIANCE, "sky_radiance": [C.SKY_RADIANCE] * 3}


def _state(**kw):
    s = {"h": 100.0, "mfp": [20.0] * 3, "albedo": [0.9] * 3, "g": 0.7, "sun_elevation": 45.0, "eye_z": 20.0,
         **SETTINGS}
    s.update(kw)
    return s


def _designed(state, base):
    v = variables(state)
    return {"state": state, "variables": {k: np.asarray(x).tolist() for k, x in v.items()},
            "fit": {"mfp": state["mfp"]},
            "error_de00": {m: {"median": base + i, "p90": 2 * (base + i)} for i, m in enumerate(METHODS)}}


#: Designed inside states and their errors' base values (median of method i = base + i).
INSIDE_STATES = [(_state(), 1.0), (_state(mfp=[40.0] * 3), 3.0), (_state(sun_elevation=20.0), 5.0)]
#: Designed above states: the eye at 150 m and 190 m above a 100 m layer.
ABOVE_STATES = [(_state(eye_z=150.0), 2.0), (_state(eye_z=190.0), 4.0)]


def laws_document() -> dict:
    """A fresh copy (a test may change it)."""
    return copy.deepcopy({"schema": 1, "regimes": {
        "inside": {"domain": INSIDE_DOMAIN, "targets": {"log_mfp_ratio": INSIDE_MFP, "log_delta_lambda": INSIDE_DELTA,
                                                        "log_n0_over_white": INSIDE_N0},
                   "states": [_designed(s, b) for s, b in INSIDE_STATES]},
        "above": {"domain": ABOVE_DOMAIN, "targets": {"log_mfp_ratio": ABOVE_MFP, "log_delta_lambda": ABOVE_DELTA,
                                                      "log_n0_over_white": ABOVE_N0},
                  "states": [_designed(s, b) for s, b in ABOVE_STATES]},
    }})
