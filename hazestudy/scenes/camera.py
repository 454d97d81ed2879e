"""The camera and the sun: Mitsuba's perspective map, the camera's placement checks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .kinds import SceneKind
from .params import fail, floats_text

if TYPE_CHECKING:  # the spec imports this module to build itself
    from .spec import SceneSpec


def sun_vector(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun (elevation above the horizon, azimuth from +x to +y)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


@dataclass(frozen=True)
class Camera:
    """Pinhole camera as Mitsuba's ``perspective`` with ``fov_axis="x"``."""
    origin: np.ndarray
    forward: np.ndarray
    right: np.ndarray  #: image +x (columns increase)
    up: np.ndarray  #: image up (rows decrease)
    tan_x: float
    tan_y: float
    width: int
    height: int

    def direction(self, px, py) -> np.ndarray:
        """Unnormalised direction (forward component 1) through film point ``(px, py)`` [px],
        ``(0, 0)`` the top-left corner."""
        px, py = np.asarray(px, float), np.asarray(py, float)
        sx = (2.0 * px / self.width - 1.0) * self.tan_x
        sy = (1.0 - 2.0 * py / self.height) * self.tan_y
        return self.forward + sx[..., None] * self.right + sy[..., None] * self.up


def camera_of(p: dict) -> Camera:
    phi = math.radians(p["view_elevation"])
    forward = np.array([math.cos(phi), 0.0, math.sin(phi)])
    up_hint = np.array([0.0, 0.0, 1.0]) if abs(math.cos(phi)) > 1e-6 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_x = math.tan(math.radians(p["fov"]) / 2)
    return Camera(np.array([0.0, 0.0, p["eye_z"]]), forward, right, up, tan_x,
                  tan_x * p["height"] / p["width"], p["width"], p["height"])


def place_camera(spec: SceneSpec, k: SceneKind, zmax: float) -> None:
    p = spec.params
    h, eye_z, phi = p["h"], p["eye_z"], p["view_elevation"]
    if not eye_z > 0:
        fail("eye_z", eye_z, "the camera is inside the ground (z <= 0)")
    if k.eye == "inside" and eye_z > h:
        fail("eye_z", eye_z, f"scene {k.name!r} needs the eye inside the layer (eye_z <= h = {h:g} m)")
    if k.eye == "above" and not eye_z > zmax:
        fail("eye_z", eye_z, f"scene {k.name!r} needs the eye above the layer (eye_z > {zmax:g} m, "
              f"the top of the medium box)")
    if k.name == "inside_up" and not phi > 0:
        fail("view_elevation", phi, "scene 'inside_up' looks up: view_elevation must be > 0 deg")
    if k.name == "above_down" and not phi < 0:
        fail("view_elevation", phi, "scene 'above_down' looks down: view_elevation must be < 0 deg")
    cam = camera_of(p)
    spec.xml.update({
        "origin": floats_text(cam.origin), "target": floats_text(cam.origin + cam.forward), "up": floats_text(cam.up),
        "fov": p["fov"], "width": p["width"], "height": p["height"],
    })
    spec.derived["camera"] = {"origin": cam.origin.tolist(), "forward": cam.forward.tolist(),
                              "right": cam.right.tolist(), "up": cam.up.tolist(),
                              "tan_x": cam.tan_x, "tan_y": cam.tan_y}
