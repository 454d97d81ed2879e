"""A calibration file as a user hands it to a command: read, checked whole, and turned into
the paper's parameters for one scene.

One reader for ``hazestudy model --calibration`` and ``hazestudy shader --params``: the
file must be a JSON object whose ``scenes`` (an object of objects) and ``joint`` hold a
parameter set (the shipped posterior ``median``, else a ``map``); every parameter given there must be finite, in its range, and of its
shape (``mfp``, ``n0``: one value or one per RGB channel; ``delta``, ``a``: one value). A
``null`` value is refused rather than silently replaced by another source. Errors are
:class:`CalibrationFileError` (a ``ValueError``) naming the file and the entry.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis import model as M
from analysis.calibration.settings import CAL_SHIPPED_SET
from analysis.jsonio import read_json

#: The key of the joint fit (every scene at once): the parameter set to use.
JOINT = "joint"
#: Parameter fields of a calibration map -> (allowed sizes, lowest, highest, inclusive low).
FIELDS = {
    "mfp": ((1, 3), 0.0, math.inf, False),   # mean free path [m], > 0
    "delta": ((1,), 0.0, math.inf, False),   # light-profile decay [1/m], > 0
    "n0": ((1, 3), 0.0, math.inf, False),    # light at the layer top [radiance], > 0
    "a": ((1,), 0.0, 1.0, True),             # Weber-Fechner parameter [1], in [0, 1]
}


class CalibrationFileError(ValueError):
    """A calibration file that cannot serve: names the file and what is wrong."""


def _check_map(path, where: str, table) -> dict:
    if not isinstance(table, dict):
        raise CalibrationFileError(f"{path}: {where} must be an object of parameters, got {type(table).__name__}")
    out = {}
    for name, value in table.items():
        if name not in FIELDS:
            continue  # other summaries (e.g. the discrepancy scale) are not model parameters
        sizes, lo, hi, inclusive = FIELDS[name]
        values = value if isinstance(value, list) else [value]
        if value is None or not values:
            raise CalibrationFileError(f"{path}: {where}.{name} is empty (null); give a number")
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in values):
            raise CalibrationFileError(f"{path}: {where}.{name} = {value!r}: expected a number or a list of numbers")
        if len(values) not in sizes:
            raise CalibrationFileError(f"{path}: {where}.{name} has {len(values)} values; expected "
                                       f"{' or '.join(map(str, sizes))}")
        for v in values:
            ok_lo = v >= lo if inclusive else v > lo
            if not (math.isfinite(v) and ok_lo and v <= hi):
                span = f"[{lo:g}, {hi:g}]" if inclusive else f"> {lo:g}" + (f" and <= {hi:g}" if hi < math.inf else "")
                raise CalibrationFileError(f"{path}: {where}.{name} = {v!r}: must be finite and {span}")
        out[name] = [float(v) for v in values] if isinstance(value, list) else float(value)
    return out


def _shipped(fit: dict) -> str | None:
    """Which parameter set of a fit a user gets: the shipped one (``CAL_SHIPPED_SET``, the
    MAP) where the file has it, else its ``map`` (a hand-written file)."""
    for name in (CAL_SHIPPED_SET, "map"):
        if fit.get(name) is not None:
            return name
    return None


def read_calibration_file(path) -> dict:
    """``{"scenes": {key: map}, "joint": map or None}`` of the calibration JSON at ``path``,
    every map checked (:data:`FIELDS`). ``FileNotFoundError`` if there is no file;
    :class:`~analysis.damaged.DamagedFileError` if it is not JSON; :class:`CalibrationFileError`
    if its content cannot serve."""
    path = Path(path)
    cal = read_json(path, "calibration")
    scenes = cal.get("scenes") or {}
    if not isinstance(scenes, dict):
        raise CalibrationFileError(f"{path}: 'scenes' must be an object of scene fits, got {type(scenes).__name__}")
    maps = {}
    for key, fit in scenes.items():
        if not isinstance(fit, dict):
            raise CalibrationFileError(f"{path}: scenes.{key} must be an object, got {type(fit).__name__}")
        name = _shipped(fit)
        if name is not None:
            maps[key] = _check_map(path, f"scenes.{key}.{name}", fit[name])
    joint = cal.get(JOINT)
    if joint is not None and not isinstance(joint, dict):
        raise CalibrationFileError(f"{path}: 'joint' must be an object, got {type(joint).__name__}")
    name = _shipped(joint) if joint else None
    joint_map = _check_map(path, f"joint.{name}", joint[name]) if name is not None else None
    # the scene white each fit was made under: its N0 is applied as N0 / that white x the
    # white of the scene it is used in (docs/PHYSICS.md 3.6.1)
    fits = {**{k: f for k, f in scenes.items() if k in maps}, **({JOINT: joint} if joint_map else {})}
    whites = {}
    for key, fit in fits.items():
        if fit.get("white") is not None:
            whites[key] = _check_map(path, f"{key}.white", {"n0": fit["white"]})["n0"]
    return {"scenes": maps, JOINT: joint_map, "whites": whites}


def keys_of(calibration: dict) -> list[str]:
    """The keys a user may ask for: every fitted scene, and ``joint`` if there is one."""
    return sorted(calibration["scenes"]) + ([JOINT] if calibration.get(JOINT) else [])


def resolve_params(scene_params: dict, overrides: dict | None, calibration: dict | None, key: str):
    """``(HazeParams, sources)``: each field from ``overrides``, the calibration's ``key``
    (a scene key, or ``joint``), the joint fit, else the scene's physics.

    A calibration's N0 is light: it is applied in this scene's light, as the fit's N0 over
    the white it was fitted under (the file's ``white``) times this scene's white
    (docs/PHYSICS.md 3.6.1); a file without ``white`` gives N0 as it is.

    ``calibration`` is what :func:`read_calibration_file` returns (or None). ``sources``
    maps each field to ``"param"``, ``"calibration:<key>"``, ``"calibration:joint"`` or
    ``"physical"``.
    """
    physical = M.physical_params(scene_params).as_dict()
    calibration = calibration or {"scenes": {}, JOINT: None}
    layers = [("param", overrides or {}, None)]
    whites = calibration.get("whites") or {}
    if key != JOINT:
        layers.append((f"calibration:{key}", calibration["scenes"].get(key) or {}, whites.get(key)))
    layers.append((f"calibration:{JOINT}", calibration.get(JOINT) or {}, whites.get(JOINT)))
    values, sources = {}, {}
    for name in FIELDS:
        for source, table, white in layers:
            if table.get(name) is not None:
                values[name], sources[name] = table[name], source
                if name == "n0" and white is not None:
                    values[name] = (np.asarray(table[name], float) * (np.asarray(physical["n0"], float)
                                                                     / np.asarray(white, float))).tolist()
                break
        else:
            values[name], sources[name] = physical[name], "physical"
    for name in ("delta", "a"):
        v = np.asarray(values[name], dtype=np.float64).reshape(-1)
        if v.size != 1:
            raise ValueError(f"model parameter {name} must be one number, got {values[name]!r}")
        values[name] = float(v[0])
    return M.HazeParams(**values), sources
