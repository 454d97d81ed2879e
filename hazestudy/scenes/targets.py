"""Target panels: quads whose corners lie on the corner rays of whole pixel blocks."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from analysis import constants as C

from .camera import camera_of
from .kinds import SceneKind
from .params import fail, floats_text

if TYPE_CHECKING:  # the spec imports this module to build itself
    from .spec import SceneSpec


#: The mesh of a scene with ``target_rows = 0``: one degenerate triangle (zero area, all three
#: corners at the origin, inside the scene's bounds) that no ray meets. Mitsuba 3.9 loads a
#: mesh without faces but then fails in ray_intersect ("gather from an empty array").
NO_TARGETS_MESH = "# no target panels (target_rows = 0)\nv 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n"


def _blocks(n: int, size: int, param: str, value) -> list[tuple[int, int]]:
    """Split ``size`` pixels into ``n`` cells; the panel is the cell minus a margin."""
    out = []
    for i in range(n):
        a, b = (i * size) // n, ((i + 1) * size) // n
        m = int(round(C.TARGET_MARGIN * (b - a)))
        if b - a - 2 * m < 1:
            fail(param, value, f"{n} target cells need a film of at least {n} px here (got {size} px)")
        out.append((a + m, b - m))
    return out


def place_targets(spec: SceneSpec, k: SceneKind, zmax: float) -> None:
    p = spec.params
    if p["target_rows"] == 0:  # the same view without panels (the agreement's panel-free control)
        spec.targets = []
        spec.derived["targets_clipped"] = []
        spec.mesh = NO_TARGETS_MESH
        spec.xml["target_albedo"] = floats_text(p["target_albedo"])
        spec.xml["targets_file"] = "targets.obj"
        return
    cam = camera_of(p)
    mfp = spec.derived["mfp_mean"]
    if k.targets == "panels":
        depths = [d * mfp for d in p["target_distances"]]
        cols = _blocks(len(depths), p["width"], "target_distances", p["target_distances"])
    else:
        depths = [None] * p["target_columns"]
        cols = _blocks(p["target_columns"], p["width"], "target_columns", p["target_columns"])
    rows = _blocks(p["target_rows"], p["height"], "target_rows", p["target_rows"])
    # fronto-parallel panels stop above this height (ground, or layer top for "above")
    floor_z = (zmax if k.name == "above" else 0.0) + C.TARGET_LIFT_M
    panels, verts, clipped = [], [], []
    for r, (y0, y1_cell) in enumerate(rows):
        for c, (x0, x1) in enumerate(cols):
            y1 = y1_cell
            if depths[c] is not None:
                # drop whole pixel rows that would put the panel into the ground (or layer)
                while y1 > y0 and (cam.origin[2] + depths[c] * cam.direction([x0, x1], [y1, y1])[:, 2]).min() <= floor_z:
                    y1 -= 1
                if y1 < y1_cell:
                    clipped.append({"row": r, "column": c, "rows_removed": y1_cell - y1})
                if y1 == y0:
                    continue
            dirs = cam.direction([x0, x1, x1, x0], [y0, y0, y1, y1])  # corner rays, clockwise
            if depths[c] is not None:
                t = np.full(4, depths[c])
            else:
                dz = dirs[:, 2]
                if np.any(dz >= 0):
                    fail("view_elevation", p["view_elevation"], "the ground targets must be seen from above "
                          "(every corner ray of a target must point down)")
                t = (C.TARGET_LIFT_M - cam.origin[2]) / dz
            corners = cam.origin + t[:, None] * dirs
            centre_dir = cam.direction([(x0 + x1) / 2], [(y0 + y1) / 2])[0]
            t_c = depths[c] if depths[c] is not None else (C.TARGET_LIFT_M - cam.origin[2]) / centre_dir[2]
            centre = cam.origin + t_c * centre_dir
            _check_panel(k, p, corners, zmax, c)
            panels.append({
                "row": r, "column": c, "pixels": [x0, x1, y0, y1],
                "depth_m": float(t_c), "distance_m": float(t_c * np.linalg.norm(centre_dir)),
                "distance_mfp": float(t_c * np.linalg.norm(centre_dir) / mfp),
                "elevation_deg": float(math.degrees(math.asin(centre_dir[2] / np.linalg.norm(centre_dir)))),
                "centre": centre.tolist(), "corners": corners.tolist(),
            })
            verts.append(_facing(corners, cam.origin))
    if not panels:
        param = "target_distances" if k.targets == "panels" else "target_columns"
        fail(param, p[param], f"no target panel fits in view above z = {floor_z:g} m "
              "(look higher, raise eye_z or use smaller distances)")
    spec.targets = panels
    spec.derived["targets_clipped"] = clipped
    spec.mesh = _obj(verts)
    spec.xml["target_albedo"] = floats_text(p["target_albedo"])
    spec.xml["targets_file"] = "targets.obj"


def _check_panel(k, p, corners, zmax, c):
    param = "target_distances" if k.targets == "panels" else "target_columns"
    value = p[param]
    zlo = corners[:, 2].min()
    if k.targets == "panels" and zlo <= 0:  # cannot happen after clipping; kept as a guard
        fail(param, value, f"target column {c} reaches below the ground (z = {zlo:.3g} m)")
    if np.abs(corners[:, :2]).max() >= p["extent"]:
        fail(param, value, f"target column {c} lies outside the layer (|x|, |y| >= extent = {p['extent']:g} m)")


def _facing(corners: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Order the quad so its face normal (p1 - p0) x (p2 - p0) points at the eye."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    return corners if np.dot(n, eye - corners[0]) > 0 else corners[::-1].copy()


def _obj(quads: list[np.ndarray]) -> str:
    lines = ["# target panels written by hazestudy/scenes/targets.py"]
    for q in quads:
        lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in q.tolist()]
    for i in range(len(quads)):
        a = 4 * i + 1
        lines += [f"f {a} {a + 1} {a + 2}", f"f {a} {a + 2} {a + 3}"]
    return "\n".join(lines) + "\n"
