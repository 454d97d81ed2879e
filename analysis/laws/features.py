"""The laws' dimensionless variables of a haze state and their named features, each
feature with its NumPy and its GLSL expression (one table: the law a shader evaluates is
the law the study fitted)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

#: The regimes the paper's model treats differently: the eye below the layer top, or above it.
REGIMES = ("inside", "above")

#: Dimensionless variables of a haze state, per colour channel c (GLSL: a float of this name).
VARIABLES = {
    "tau_h": "layer optical thickness h / lambda_c",
    "albedo": "single-scattering albedo of channel c",
    "g": "Henyey-Greenstein asymmetry",
    "mu_sun": "sine of the sun elevation",
    "eye_depth_mfp": "eye depth below the layer top (h - eye_z) / lambda_c (inside; 0 above)",
    "eye_height_h": "eye height above the layer top (eye_z - h) / h (above; 0 inside)",
    "angstrom": "Angstrom exponent of the extinction (0: grey)",
}


def regime(state: dict) -> str:
    """``inside`` when the eye is below the layer top, else ``above``."""
    return "inside" if float(state["eye_z"]) < float(state["h"]) else "above"


def variables(state: dict) -> dict:
    """The :data:`VARIABLES` of a resolved haze state (scene parameters: ``h``, ``mfp`` and
    ``albedo`` per channel, ``g``, ``sun_elevation`` [deg], ``eye_z``, optional
    ``angstrom``), each an array of the three channels' values."""
    mfp = np.broadcast_to(np.asarray(state["mfp"], dtype=np.float64), (3,))
    albedo = np.broadcast_to(np.asarray(state["albedo"], dtype=np.float64), (3,))
    h, eye_z = float(state["h"]), float(state["eye_z"])
    inside = eye_z < h
    ones = np.ones(3)
    return {
        "tau_h": h / mfp,
        "albedo": albedo.copy(),
        "g": float(state["g"]) * ones,
        "mu_sun": math.sin(math.radians(float(state["sun_elevation"]))) * ones,
        "eye_depth_mfp": (h - eye_z) / mfp if inside else 0.0 * ones,
        "eye_height_h": 0.0 * ones if inside else (eye_z - h) / h * ones,
        "angstrom": float(state.get("angstrom", 0.0)) * ones,
    }


@dataclass(frozen=True)
class Feature:
    """One regressor of a law: ``numpy(v)`` of the variables dict ``v`` (arrays), and the
    same expression in GLSL over floats named as in :data:`VARIABLES`."""
    numpy: Callable
    glsl: str
    doc: str


#: Floors that keep the logarithms finite at albedo 1 and at the layer top.
ONE_MINUS_ALBEDO_FLOOR = 1.0e-6
EYE_DEPTH_FLOOR_MFP = 1.0e-3
EYE_HEIGHT_FLOOR_H = 1.0e-3

FEATURES: dict[str, Feature] = {
    "one": Feature(lambda v: np.ones_like(v["tau_h"]), "1.0", "intercept"),
    "log_tau_h": Feature(lambda v: np.log(v["tau_h"]), "log(tau_h)", "log optical thickness"),
    "log_one_minus_albedo": Feature(
        lambda v: np.log(np.maximum(1.0 - v["albedo"], ONE_MINUS_ALBEDO_FLOOR)),
        f"log(max(1.0 - albedo, {ONE_MINUS_ALBEDO_FLOOR:.1e}))", "log co-albedo"),
    "g": Feature(lambda v: v["g"], "g", "asymmetry"),
    "log_one_minus_g": Feature(lambda v: np.log(1.0 - v["g"]), "log(1.0 - g)", "log(1 - g)"),
    "mu_sun": Feature(lambda v: v["mu_sun"], "mu_sun", "sine of the sun elevation"),
    "log_mu_sun": Feature(lambda v: np.log(v["mu_sun"]), "log(mu_sun)", "log sine of the sun elevation"),
    "log_eye_depth": Feature(lambda v: np.log(np.maximum(v["eye_depth_mfp"], EYE_DEPTH_FLOOR_MFP)),
                             f"log(max(eye_depth_mfp, {EYE_DEPTH_FLOOR_MFP:.1e}))", "log eye depth in lambda"),
    "log_eye_height": Feature(lambda v: np.log(np.maximum(v["eye_height_h"], EYE_HEIGHT_FLOOR_H)),
                              f"log(max(eye_height_h, {EYE_HEIGHT_FLOOR_H:.1e}))", "log eye height in h"),
    "angstrom": Feature(lambda v: v["angstrom"], "angstrom", "Angstrom exponent"),
    # the diffusion constant sigma_tr lambda = sqrt(3 (1 - albedo)(1 - albedo g)) (docs/PHYSICS.md)
    "log_sigma_tr_lambda": Feature(
        lambda v: 0.5 * np.log(3.0 * np.maximum(1.0 - v["albedo"], ONE_MINUS_ALBEDO_FLOOR)
                               * (1.0 - v["albedo"] * v["g"])),
        f"0.5 * log(3.0 * max(1.0 - albedo, {ONE_MINUS_ALBEDO_FLOOR:.1e}) * (1.0 - albedo * g))",
        "log of the diffusion constant sigma_tr lambda"),
}


def design(names, v: dict) -> np.ndarray:
    """The features ``names`` of the variables ``v`` as columns: shape v's + (len(names),)."""
    return np.stack([np.broadcast_to(FEATURES[n].numpy(v), np.shape(v["tau_h"])) for n in names], axis=-1)
