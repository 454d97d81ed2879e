"""``hazestudy model``: the paper's model as an EXR pixel-aligned with ``hazestudy render``.

The geometry comes from ray casts through the same scene file and camera as the
render (:mod:`hazestudy.engines.geometry`, cached per scene digest); the model is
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
import math
import time
from pathlib import Path

import numpy as np

from analysis import exr, model as M
from hazestudy.engines.geometry import compute_geometry, geometry_digest
from analysis.calibration.calfile import FIELDS, read_calibration_file, resolve_params

from hazestudy.infra import paths
from hazestudy.infra.calibration_arg import named_calibration
from hazestudy.infra.errors import UsageError
from hazestudy.infra.outpaths import check_output_file, check_replaceable
from hazestudy.infra.argtypes import parse_sets
from hazestudy.scenes import KINDS, SceneError, resolve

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
    parser.add_argument("--force", action="store_true",
                        help="replace a file at --out that is not this model image (refused otherwise)")


def main(args) -> int:
    if args.scene == "probe" or args.scene not in KINDS:
        raise UsageError(f"scene {args.scene!r}: choose an image scene ({', '.join(k for k in KINDS if k != 'probe')})")
    try:
        spec = resolve(args.scene, parse_sets(args.sets))
    except SceneError as exc:
        raise UsageError(str(exc)) from exc
    overrides = parse_params(args.params)
    calibration = named_calibration("--calibration", args.calibration, args.calibration_key, "--calibration-key")
    check_output_file(args.out, paths.model_dir())
    if args.out is not None and str(args.out).lower().endswith(".exr"):
        params, _ = resolve_params(spec.params, overrides, calibration, args.calibration_key or spec.kind)
        check_replaceable(args.out, model_digest(spec, args.method, params), args.force)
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
    for name, text in parse_sets(items, "--param").items():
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
        sizes, lo, hi, inclusive = FIELDS[field]
        for v in values:
            if not (math.isfinite(v) and (v >= lo if inclusive else v > lo) and v <= hi):
                span = f"in [{lo:g}, {hi:g}]" if inclusive else f"> {lo:g}" + (f" and <= {hi:g}" if hi < math.inf else "")
                raise UsageError(f"--param {name}={text!r}: must be finite and {span}")
        out[field] = values
    return out


def model_digest(spec, method: str, params) -> str:
    """The digest of a model image: its scene, method and parameters."""
    inputs = {"scene": spec.digest(), "method": method, "params": params.as_dict()}
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def model_image(spec, method: str, overrides: dict | None = None, calibration=None, calibration_key: str | None = None,
                out=None, cache_dir=None) -> Path:
    """Evaluate ``method`` on ``spec``'s geometry and write the EXR; return its path.

    ``calibration`` a path or an already-read dict (:func:`analysis.calibration.calfile.read_calibration_file`,
    or None); ``out`` an ``.exr`` path, a folder, or None (:func:`hazestudy.infra.paths.model_dir`).
    """
    t0 = time.perf_counter()
    cal = calibration if isinstance(calibration, dict) else (read_calibration_file(calibration) if calibration else None)
    key = calibration_key or spec.kind
    params, sources = resolve_params(spec.params, overrides, cal, key)
    geometry = compute_geometry(spec, cache_dir=cache_dir if cache_dir is not None else paths.cache_dir())
    t_geom = time.perf_counter()
    radiance = M.radiance(geometry, params, method)
    display = M.display(geometry, params, method)
    t_model = time.perf_counter()
    mixed = np.broadcast_to(np.asarray(geometry.mixed, dtype=np.float64)[..., None], radiance.shape)
    scene_digest = spec.digest()
    digest = model_digest(spec, method, params)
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
