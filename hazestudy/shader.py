"""``hazestudy shader``: export any model method as a GLSL 330 shader for one scene.

Writes ``haze_<method>.glsl`` (the function ``haze_pixel`` of the per-pixel geometry),
its float tables (``.npy``) if the method has any, an example ``harness.glsl`` and a
``README.md`` into ``--out``. The paper's methods take their parameters from
``--params`` (a calibration JSON: ``scenes.<key>.map`` or ``joint.map``; key = the scene
kind unless ``--key``) or, without it, from the scene's physics
(:func:`analysis.model.physical_params`); the corrected methods from the scene alone.
"""

from __future__ import annotations

from pathlib import Path

from analysis import model as M
from analysis.glsl import export_shader
from analysis.physics import ScenePhysics

from .errors import UsageError
from .modelimage import read_calibration, resolve_params
from .render import parse_sets
from .scenes import KINDS, SceneError, resolve


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True, choices=list(M.ALL_METHODS), help="model method to export")
    parser.add_argument("--params", default=None, metavar="JSON",
                        help="calibration file for the paper's methods (default: physical parameters)")
    parser.add_argument("--key", default=None, help="scene key in --params (default: the scene kind; 'joint' allowed)")
    parser.add_argument("--scene", default="inside", choices=KINDS, help="scene kind (default inside)")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help="scene parameter override (as for hazestudy render)")
    parser.add_argument("--out", required=True, help="output folder")


def calibrated_params(path: str, key: str, scene_params: dict):
    """HazeParams from calibration file ``path`` at ``key`` (``joint`` or a scene key)."""
    if not Path(path).is_file():
        raise UsageError(f"--params {path}: no such file")
    try:
        cal = read_calibration(path)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    known = sorted((cal.get("scenes") or {})) + (["joint"] if cal.get("joint") else [])
    if key not in known:
        raise UsageError(f"--params {path}: no calibration for key {key!r} (has {', '.join(known) or 'none'})")
    if key == "joint":
        cal = {"joint": cal["joint"]}
    params, _ = resolve_params(scene_params, None, cal, key)
    return params


def main(args) -> int:
    try:
        spec = resolve(args.scene, parse_sets(args.sets))
        physics = ScenePhysics.from_scene_params(spec.params)
    except (SceneError, ValueError) as exc:
        raise UsageError(str(exc)) from exc
    params = M.physical_params(spec.params)
    if args.params is not None and args.method in M.METHODS:
        params = calibrated_params(args.params, args.key or spec.kind, spec.params)
    try:
        files = export_shader(args.method, physics, params).write(args.out)
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc)) from exc
    for f in files:
        print(f)
    return 0
