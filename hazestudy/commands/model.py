"""``hazestudy model``: any method of the report as an EXR pixel-aligned with ``hazestudy render``.

The geometry comes from ray casts through the same scene file and camera as the
render (:mod:`hazestudy.engines.geometry`, cached per scene digest); the methods are
:data:`analysis.model.ALL_METHODS`, looked up by name in :data:`MODEL_METHODS`:

* the paper's family (``exact``, ``paper``, ``simulator``): parameters, each on its own,
  from ``--param`` if given, else from the calibration file (``scenes.<key>.map``, key =
  the scene kind unless ``--calibration-key``), else from its ``joint.map``, else from
  :func:`analysis.model.physical_params`;
* the corrected methods (``table``, ``twostream``): no free parameter; the scene's own
  physics (:class:`analysis.corrected.physics.ScenePhysics` of its ``--set`` values), so
  ``--param`` and a named calibration are refused for them;
* the patchy-haze methods (``effective``, ``column``, :mod:`analysis.corrected.patchy`): the
  scene's physics with its ``density_file`` (:func:`hazestudy.scenes.patchy.patchy_physics`);
  ``--param cv=`` and ``--param ell=`` [m] replace the statistics measured on the field's
  voxels (``effective``'s inputs), a calibration is refused.

The header records the method, every parameter value and where it came from. Layers:
``""`` linear radiance, ``"display"`` what the display shows (the paper's family: the
Weber-Fechner display (9)/(10); a corrected method shows its linear radiance, as the
report scores it), ``"mixed"`` 1 where the pixel straddles an edge (0 elsewhere).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from analysis import exr, model as M
from analysis.corrected.physics import ScenePhysics
from hazestudy.engines.geometry import compute_geometry, geometry_digest
from analysis.calibration.calfile import FIELDS, read_calibration_file, resolve_params

from hazestudy.infra import paths
from hazestudy.infra.calibration_arg import named_calibration
from hazestudy.infra.errors import UsageError
from hazestudy.infra.outpaths import check_output_file, check_replaceable
from hazestudy.infra.argtypes import PATCHY_PARAMS, parse_patchy_params, parse_sets
from hazestudy.scenes import KINDS, SceneError, resolve
from hazestudy.scenes.patchy import patchy_physics

#: ``--param`` names -> HazeParams fields (``lambda`` is the paper's name for mfp).
PARAM_NAMES = {"lambda": "mfp", "mfp": "mfp", "delta": "delta", "a": "a", "n0": "n0"}
#: Fields with one value per RGB channel.
RGB_FIELDS = ("mfp", "n0")


@dataclass(frozen=True)
class PaperFamily:
    """A method of the paper's family: :class:`~analysis.model.HazeParams` from ``--param``, the
    calibration or the physics; its display is the Weber-Fechner display (9)/(10)."""

    name: str
    fitted = True  #: takes ``--param`` and a calibration

    def params(self, spec, overrides: dict, calibration, key: str):
        """``(params, sources)``: see :func:`analysis.calibration.calfile.resolve_params`."""
        return resolve_params(spec.params, overrides, calibration, key)

    def record(self, params) -> dict:
        return params.as_dict()

    def images(self, geometry, params) -> tuple:
        return M.radiance(geometry, params, self.name), M.display(geometry, params, self.name)


def physics_record(physics) -> dict:
    """The fields of a :class:`ScenePhysics` as JSON values."""
    values = {f.name: getattr(physics, f.name) for f in fields(physics)}
    return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in values.items()}


@dataclass(frozen=True)
class Corrected:
    """A corrected method: no free parameter, the scene's physics; it shows its radiance."""

    name: str
    fitted = False

    def params(self, spec, overrides: dict, calibration, key: str):
        physics = ScenePhysics.from_scene_params(spec.params)
        return physics, {f.name: "scene" for f in fields(physics)}

    def record(self, physics) -> dict:
        out = physics_record(physics)
        resolution = getattr(M.CORRECTED_METHODS[self.name], "resolution", None)  # the table's nodes
        return out | ({"table_resolution": asdict(resolution)} if resolution is not None else {})

    def images(self, geometry, physics) -> tuple:
        radiance = M.radiance(geometry, physics, self.name)
        return radiance, radiance




@dataclass(frozen=True)
class Patchy:
    """A patchy-haze method: the scene's physics and density field, its statistics measured
    or from ``--param cv=/ell=``; it shows its radiance."""

    name: str
    fitted = False

    def params(self, spec, overrides: dict, calibration, key: str):
        pp = patchy_physics(spec.params, overrides.get("cv"), overrides.get("correlation_length"))
        measured = "measured on the field" if pp.field is not None else "no field: 0"
        sources = {f.name: "scene" for f in fields(pp.physics)}
        sources |= {"mean_density": "the field's voxels" if pp.field is not None else "no field: 1",
                    **{f: "--param" if f in overrides else measured for f in PATCHY_PARAMS.values()}}
        return pp, sources

    def record(self, pp) -> dict:
        return physics_record(pp.physics) | {
            "cv": pp.cv, "correlation_length": pp.correlation_length, "mean_density": pp.mean_density}

    def images(self, geometry, pp) -> tuple:
        radiance = M.radiance(geometry, pp, self.name)
        return radiance, radiance


#: Every method ``hazestudy model`` images, by name: the paper's family, the corrected ones and
#: the patchy-haze ones.
MODEL_METHODS = {**{m: PaperFamily(m) for m in M.METHODS}, **{m: Corrected(m) for m in M.CORRECTED_METHODS},
                 **{m: Patchy(m) for m in M.PATCHY_METHODS}}
#: The methods that take ``--param`` and a calibration.
FITTED = tuple(m for m, v in MODEL_METHODS.items() if v.fitted)


def add_arguments(parser) -> None:
    parser.add_argument("scene", help=f"scene kind: {', '.join(k for k in KINDS if k != 'probe')}")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                        help="scene parameter (repeatable), as for hazestudy render")
    parser.add_argument("--method", choices=list(MODEL_METHODS), default="exact",
                        help=f"model variant: {', '.join(MODEL_METHODS)} (default exact)")
    parser.add_argument("--param", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help=f"model parameter lambda|delta|a|n0 (rgb ones take r,g,b or one value; "
                             f"{', '.join(FITTED)} only), or cv|ell [m] ({', '.join(M.PATCHY_METHODS)})")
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
    method = MODEL_METHODS[args.method]
    patchy = isinstance(method, Patchy)
    if not method.fitted:
        named = [flag for flag, given in (("--param", args.params and not patchy), ("--calibration", args.calibration),
                                          ("--calibration-key", args.calibration_key)) if given]
        if named:
            raise UsageError(f"{named[0]}: method {args.method!r} has no free parameter (the scene's physics); "
                             f"{named[0]} applies to {', '.join(FITTED)}")
    overrides = parse_patchy_params(args.params) if patchy else parse_params(args.params)
    calibration = (named_calibration("--calibration", args.calibration, args.calibration_key, "--calibration-key")
                   if method.fitted else None)
    check_output_file(args.out, paths.model_dir())
    if args.out is not None and str(args.out).lower().endswith(".exr"):
        try:
            params, _ = method.params(spec, overrides, calibration, args.calibration_key or spec.kind)
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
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
    inputs = {"scene": spec.digest(), "method": method, "params": MODEL_METHODS[method].record(params)}
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def model_image(spec, method: str, overrides: dict | None = None, calibration=None, calibration_key: str | None = None,
                out=None, cache_dir=None) -> Path:
    """Evaluate ``method`` (a name of :data:`MODEL_METHODS`) on ``spec``'s geometry and write
    the EXR; return its path. ``ValueError`` names an unknown method.

    ``calibration`` a path or an already-read dict (:func:`analysis.calibration.calfile.read_calibration_file`,
    or None); ``out`` an ``.exr`` path, a folder, or None (:func:`hazestudy.infra.paths.model_dir`).
    """
    if method not in MODEL_METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(MODEL_METHODS)}")
    m = MODEL_METHODS[method]
    t0 = time.perf_counter()
    cal = calibration if isinstance(calibration, dict) else (read_calibration_file(calibration) if calibration else None)
    key = calibration_key or spec.kind
    params, sources = m.params(spec, overrides, cal, key)
    geometry = compute_geometry(spec, cache_dir=cache_dir if cache_dir is not None else paths.cache_dir())
    t_geom = time.perf_counter()
    radiance, display = m.images(geometry, params)
    t_model = time.perf_counter()
    mixed = np.broadcast_to(np.asarray(geometry.mixed, dtype=np.float64)[..., None], radiance.shape)
    scene_digest = spec.digest()
    digest = model_digest(spec, method, params)
    meta = spec.metadata() | {
        "kind": "model",
        "method": method,
        "model_params": m.record(params),
        "param_sources": sources,
        "calibration_key": key if m.fitted else None,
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
