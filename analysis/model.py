"""Renk (2011), "Rendering light propagation in an optically thick medium": the model.

CONTRACT (shared by calibration, model images and the report; implemented by the
model work, issue 3). Pure, vectorised float64 functions; equation numbers are the
paper's. Lengths in metres, radiance in the scene's units.

Physical sign convention: ``dz = (h - z_eye) - s * sin(phi)`` at distance ``s`` along
a ray of elevation ``phi`` (positive looking up); the paper prints ``+``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Names of the alternative methods, looked up in a table, not if/elif.
METHODS = ("exact", "paper", "simulator")


@dataclass(frozen=True)
class Geometry:
    """Per-pixel view geometry of one scene and camera (arrays of shape (H, W)).

    Produced once per scene by :mod:`analysis.geometry` (Mitsuba ray casts that ignore
    null-BSDF medium boxes) and reused for every parameter set a fit tries.
    """

    layer_top: float  #: h, height of the layer top [m]
    eye_z: float  #: eye height above ground [m]
    sin_phi: np.ndarray  #: (H, W) sine of the view elevation, + looking up
    distance: np.ndarray  #: (H, W) distance to the first real surface [m]; inf for sky
    surface_z: np.ndarray  #: (H, W) height of that surface [m]; nan for sky
    albedo: np.ndarray  #: (H, W, 3) Lambertian albedo of that surface; 0 for sky
    sky: np.ndarray  #: (H, W) bool, the ray leaves the scene
    sky_radiance: np.ndarray  #: (3,) radiance of the sky dome


@dataclass(frozen=True)
class HazeParams:
    """Parameters of the model (what calibration infers)."""

    mfp: np.ndarray  #: (3,) lambda, mean free path per RGB channel [m]
    delta: float  #: decay constant of the light profile (6) [1/m]
    n0: np.ndarray  #: (3,) mean radiance at the layer top (and above it)
    a: float  #: Weber-Fechner parameter (9) [1]


def radiance(geometry: Geometry, params: HazeParams, method: str = "exact") -> np.ndarray:
    """Linear radiance image (H, W, 3): ``T * direct + (1 - T) * N_stray`` (section 4)."""
    raise NotImplementedError


def display(geometry: Geometry, params: HazeParams, method: str = "exact") -> np.ndarray:
    """Weber-Fechner display image (H, W, 3), eqs. (9)/(10), in units of rgb_light."""
    raise NotImplementedError
