"""``hazestudy shader``: export any model method as a GLSL 330 shader for one scene.

Writes ``haze_<method>.glsl`` (the function ``haze_pixel`` of the per-pixel geometry),
its float tables (``.npy``) if the method has any, an example ``harness.glsl`` and a
``README.md`` into ``--out``. The paper's methods take their parameters from
``--params`` (a calibration JSON: ``scenes.<key>.map`` or ``joint.map``; key = the scene
kind unless ``--key``) or, without it, from the scene's physics
(:func:`analysis.model.physical_params`); the corrected methods from the scene alone; the
patchy-haze methods (``effective``, ``column``) from the scene and its ``density_file``
(:func:`hazestudy.scenes.patchy.patchy_physics`), ``--param cv=`` / ``ell=`` [m] replacing the
statistics measured on the field, as for ``hazestudy model``.
"""

from __future__ import annotations

import sys

from analysis import model as M
from analysis.glsl import export_shader
from analysis.glsl.export import ExportConflict
from analysis.calibration.calfile import resolve_params
from analysis.corrected.physics import ScenePhysics

from hazestudy.infra.errors import UsageError
from hazestudy.infra.calibration_arg import named_calibration
from hazestudy.infra.argtypes import parse_patchy_params, parse_sets
from hazestudy.infra.exportpaths import check_export_out
from hazestudy.scenes import KINDS, SceneError, resolve
from hazestudy.scenes.patchy import patchy_physics


def add_arguments(parser) -> None:
    parser.add_argument("--method", required=True, choices=list(M.ALL_METHODS) + list(M.PATCHY_METHODS),
                        help="model method to export")
    parser.add_argument("--params", default=None, metavar="JSON",
                        help="calibration file for the paper's methods (default: physical parameters)")
    parser.add_argument("--key", default=None, help="scene key in --params (default: the scene kind; 'joint' allowed)")
    parser.add_argument("--scene", default="inside", choices=KINDS, help="scene kind (default inside)")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help="scene parameter override (as for hazestudy render)")
    parser.add_argument("--param", dest="patchy", action="append", default=[], metavar="NAME=VALUE",
                        help=f"the patchy-haze methods' field statistics, cv or ell [m] ({', '.join(M.PATCHY_METHODS)}"
                             "; default: measured on the scene's density_file)")
    parser.add_argument("--out", required=True, help="output folder")


def main(args) -> int:
    try:
        spec = resolve(args.scene, parse_sets(args.sets))
        physics = ScenePhysics.from_scene_params(spec.params)
    except (SceneError, ValueError) as exc:
        raise UsageError(str(exc)) from exc
    if args.patchy and args.method not in M.PATCHY_METHODS:
        raise UsageError(f"--param: only the patchy-haze methods ({', '.join(M.PATCHY_METHODS)}) take it")
    if args.method in M.PATCHY_METHODS:
        stats = parse_patchy_params(args.patchy)
        try:
            physics = patchy_physics(spec.params, stats.get("cv"), stats.get("correlation_length"))
        except (SceneError, ValueError) as exc:
            raise UsageError(str(exc)) from exc
    params = M.physical_params(spec.params)
    if args.params is not None and args.method in M.METHODS:
        key = args.key or spec.kind
        cal = named_calibration("--params", args.params, key, "--key")
        params, _ = resolve_params(spec.params, None, cal, key)
    elif args.params is not None or args.key is not None:  # said, not silently dropped
        print(f"hazestudy shader: note: method {args.method!r} takes no calibration (computed from the scene "
              f"alone); --params/--key not used", file=sys.stderr)
    out = check_export_out(args.out)  # before the tables are computed
    try:
        files = export_shader(args.method, physics, params).write(out)
    except ExportConflict as exc:
        raise UsageError(f"--out {exc}") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    for f in files:
        print(f)
    return 0


