"""Per-pixel facts shared by the evaluation stages: the paper's four cases, the camera's
view directions, the pixels the finite medium box cuts short, and which pixels count."""

from __future__ import annotations

import numpy as np


from hazestudy.engines import disort as disort_render
from hazestudy.engines.geometry import pixel_directions

#: Pixel case labels (eye in/out of the haze x object or sky in/out).
CASES = ("eye in, object in", "eye in, object/sky above", "eye above, object in", "eye above, object above")
#: The label of all four cases pooled.
ALL_CASES = "all cases"


def pixel_cases(geom) -> np.ndarray:
    """Case label per pixel from the geometry (object 'in' = a surface inside the layer)."""
    eye_in = geom.eye_z < geom.layer_top
    obj_in = (~geom.sky) & (np.nan_to_num(geom.surface_z, nan=np.inf) < geom.layer_top)
    idx = np.where(eye_in, np.where(obj_in, 0, 1), np.where(obj_in, 2, 3))
    return np.asarray(CASES, dtype=object)[idx]


def valid_pixels(ref, geom) -> np.ndarray:
    """Pixels every comparison uses: a finite reference, not straddling an edge nor cut
    by the finite box (the geometry's ``mixed``, which the geometry stage extends by
    :func:`box_clipped`; calibration leaves the same pixels out)."""
    ok = np.isfinite(ref).all(-1)
    if geom.mixed is not None:
        ok &= ~np.asarray(geom.mixed, bool)
    return ok


def view_azimuth(spec, geom) -> np.ndarray:
    """(H, W) azimuth of each pixel's view direction from the sun's azimuth, folded to
    [0, 180] deg (0: looking toward the sun, 90: across, 180: away)."""
    d = pixel_directions(spec.params, geom.sin_phi.shape)
    az = np.degrees(np.arctan2(d[..., 1], d[..., 0])) - float(spec.params["sun_azimuth"])
    return np.abs((az + 180.0) % 360.0 - 180.0)


def exact_pixels(geom) -> np.ndarray:
    """Pixels whose ray ends on the sky or the ground, where the discrete-ordinates image
    is exact for the plane-parallel slab (target panels carry its panel approximation)."""
    return np.asarray(geom.sky, bool) | (np.nan_to_num(geom.surface_z, nan=np.inf) <= disort_render.GROUND_Z_TOL)


def sun_direction(params: dict) -> np.ndarray:
    """(3,) unit vector toward the sun (elevation above the horizon, azimuth from +x toward +y)."""
    el, az = np.radians(float(params["sun_elevation"])), np.radians(float(params["sun_azimuth"]))
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def scattering_angle(spec, geom) -> np.ndarray:
    """(H, W) angle [deg] between each pixel's view direction and the direction toward the
    sun: the scattering angle of sunlight scattered once into the eye (0: looking into
    the sun, forward scattering; 180: the sun behind the eye). Unlike the azimuth from
    the sun it includes the elevations of view and sun: a horizontal view toward the sun
    at elevation 30 deg has azimuth 0 and scattering angle 30 deg."""
    d = pixel_directions(spec.params, geom.sin_phi.shape)
    return np.degrees(np.arccos(np.clip(d @ sun_direction(spec.params), -1.0, 1.0)))
