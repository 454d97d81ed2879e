"""``hazestudy model``: the paper's model as an EXR pixel-aligned with ``hazestudy render``.

The geometry comes from ray casts through the same scene file and camera as the
render (:mod:`analysis.geometry`, cached per scene digest); the model is
:mod:`analysis.model`. Parameters, each on its own, are taken from ``--param`` if
given, else from the calibration file (``scenes.<key>.map``, key = the scene kind
unless ``--calibration-key``), else from its ``joint.map``, else from
:func:`analysis.model.physical_params`; the header records every value and where it
came from. Layers: ``""`` linear radiance, ``"display"`` the Weber-Fechner display
image (9)/(10), ``"mixed"`` 1 where the pixel straddles an edge (0 elsewhere).
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from analysis import exr, model as M
from analysis.damaged import DamagedFileError
from analysis.geometry import compute_geometry, geometry_digest
from analysis.jsonio import read_json

from . import paths
from .errors import UsageError
from .outpaths import check_output_file
from .render import parse_sets
from .scenes import KINDS, SceneError, resolve

#: ``--param`` names -> HazeParams fields (``lambda`` is the paper's name for mfp).
PARAM_NAMES = {"lambda": "mfp", "mfp": "mfp", "delta": "delta", "a": "a", "n0": "n0"}
#: Fields with one value per RGB channel.
RGB_FIELDS = ("mfp", "n0")


def add_arguments(parser) -> None:
    parser.add_argument("scene", help=f"scene kind: {', '.join(k for k in KINDS if k != 'probe')}")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help="scene parameter (repeatable), as for hazestudy render")
    parser.add_argument("--method", choices=list(M.METHODS), default="exact", help="model variant (default exact)")
    parser.add_argument("--param", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help="model parameter lambda|delta|a|n0 (rgb ones take r,g,b or one value)")
    parser.add_argument("--calibration", default=None,
                        help="calibration JSON (default results/calibration.json)")
    parser.add_argument("--calibration-key", default=None, help="scene key in the calibration (default: the kind)")
    parser.add_argument("--out", default=None, help="output .exr file or folder (default results/model/)")


def main(args) -> int:
    if args.scene == "probe" or args.scene not in KINDS:
        raise UsageError(f"scene {args.scene!r}: choose an image scene ({', '.join(k for k in KINDS if k != 'probe')})")
    try:
        spec = resolve(args.scene, parse_sets(args.sets))
    except SceneError as exc:
        raise UsageError(str(exc)) from exc
    overrides = parse_params(args.params)
    calibration = named_calibration(args.calibration, args.calibration_key)
    check_output_file(args.out, paths.model_dir())
    try:
        path = model_image(spec, args.method, overrides=overrides, calibration=calibration,
                           calibration_key=args.calibration_key, out=args.out)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    print(path)
    return 0


def parse_params(items: list[str]) -> dict:
    """``["lambda=10", "n0=1,1,1.2"]`` -> ``{"mfp": [10.0], "n0": [1.0, 1.0, 1.2]}``."""
    out = {}
    for name, text in parse_sets(items).items():
        if name not in PARAM_NAMES:
            raise UsageError(f"--param {name}: unknown (choose from {', '.join(PARAM_NAMES)})")
        field = PARAM_NAMES[name]
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise UsageError(f"--param {name}={text!r}: expected numbers") from None
        n_ok = (1, 3) if field in RGB_FIELDS else (1,)
        if len(values) not in n_ok:
            raise UsageError(f"--param {name}={text!r}: expected {' or '.join(map(str, n_ok))} value(s)")
        out[field] = values
    return out


def resolve_params(scene_params: dict, overrides: dict | None, calibration: dict | None, key: str):
    """``(HazeParams, sources)``: each field from overrides, ``scenes[key]``, ``joint``, physics.

    ``sources`` maps each field to ``"param"``, ``"calibration:<key>"``,
    ``"calibration:joint"`` or ``"physical"``.
    """
    physical = M.physical_params(scene_params).as_dict()
    layers = [("param", overrides or {})]
    calibration = calibration or {}
    layers.append((f"calibration:{key}", ((calibration.get("scenes") or {}).get(key) or {}).get("map") or {}))
    layers.append(("calibration:joint", (calibration.get("joint") or {}).get("map") or {}))
    values, sources = {}, {}
    for field in ("mfp", "delta", "n0", "a"):
        for source, table in layers:
            if table.get(field) is not None:
                values[field], sources[field] = table[field], source
                break
        else:
            values[field], sources[field] = physical[field], "physical"
    for field in ("delta", "a"):
        v = np.asarray(values[field], dtype=np.float64).reshape(-1)
        if v.size != 1:
            raise ValueError(f"model parameter {field} must be one number, got {values[field]!r}")
        values[field] = float(v[0])
    return M.HazeParams(**values), sources


def named_calibration(name: str | None, key: str | None) -> dict:
    """The calibration of ``--calibration`` (default ``results/calibration.json`` if it
    exists); a file or ``--calibration-key`` the user names must exist."""
    if name is not None and not name.strip():
        raise UsageError("--calibration '': empty path; give a calibration JSON file")
    path = Path(name) if name is not None else paths.calibration_file()
    flag = "--calibration" if name is not None else "the default calibration"
    if name is not None and not path.is_file():
        problem = "is a folder, not a file" if path.is_dir() else "no such file"
        raise UsageError(f"--calibration {path}: {problem} (run `hazestudy calibrate` or name an existing one)")
    try:
        cal = read_calibration(path)
    except DamagedFileError as exc:
        raise UsageError(f"{flag}: {exc}") from None
    scenes = cal.get("scenes") or {}
    if key is not None and not (isinstance(scenes, dict) and isinstance(scenes.get(key), dict)):
        known = ", ".join(sorted(scenes)) if isinstance(scenes, dict) and scenes else "none"
        raise UsageError(f"--calibration-key {key!r}: no such scene in {path} (known: {known})")
    return cal


def read_calibration(path) -> dict:
    """A calibration JSON object, ``{}`` if ``path`` does not exist;
    :class:`~analysis.damaged.DamagedFileError` if it is not one."""
    path = Path(path)
    if not path.is_file():
        return {}
    return read_json(path, "calibration")


def model_image(spec, method: str, overrides: dict | None = None, calibration=None, calibration_key: str | None = None,
                out=None, cache_dir=None) -> Path:
    """Evaluate ``method`` on ``spec``'s geometry and write the EXR; return its path.

    ``calibration`` a path or an already-read dict (or None); ``out`` an ``.exr`` path,
    a folder, or None (:func:`hazestudy.paths.model_dir`).
    """
    t0 = time.perf_counter()
    cal = calibration if isinstance(calibration, dict) else (read_calibration(calibration) if calibration else {})
    key = calibration_key or spec.kind
    params, sources = resolve_params(spec.params, overrides, cal, key)
    geometry = compute_geometry(spec, cache_dir=cache_dir if cache_dir is not None else paths.cache_dir())
    t_geom = time.perf_counter()
    radiance = M.radiance(geometry, params, method)
    display = M.display(geometry, params, method)
    t_model = time.perf_counter()
    mixed = np.broadcast_to(np.asarray(geometry.mixed, dtype=np.float64)[..., None], radiance.shape)
    scene_digest = spec.digest()
    inputs = {"scene": scene_digest, "method": method, "params": params.as_dict()}
    digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()
    meta = spec.metadata() | {
        "kind": "model",
        "method": method,
        "model_params": params.as_dict(),
        "param_sources": sources,
        "calibration_key": key,
        "calibration_file": None if isinstance(calibration, dict) or calibration is None else str(calibration),
        "scene_digest": scene_digest,
        "geometry_digest": geometry_digest(spec),
        "digest": digest,
        "mixed_pixels": int(np.count_nonzero(geometry.mixed)),
        "geometry_time_s": t_geom - t0,
        "model_time_s": t_model - t_geom,
    }
    name = f"{spec.kind}-{method}-{digest[:12]}.exr"
    path = Path(out) if out is not None else paths.model_dir()
    path = path if path.suffix.lower() == ".exr" else path / name
    return exr.write_exr(path, {"": radiance, "display": display, "mixed": mixed}, meta)
