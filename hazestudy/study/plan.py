"""Study definitions: which scenes, sweeps and stability cases a run covers.

Presets live in ``configs/<name>.yaml`` (readable, not code). :func:`load_study`
validates one and expands it into :class:`RenderJob` items, each a scene kind with
parameter overrides and render settings, identified by a stable, readable id.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from analysis import constants as C
from analysis.agreement import MIN_PASSES
from analysis.model import METHODS

from hazestudy.checks import grid3d, suite3d
from hazestudy.engines.perturbation import PANELS_OUTSIDE_LAYER
from hazestudy.infra import paths
from hazestudy.scenes import INTEGRATORS, KINDS, STUDY_INTEGRATOR, resolve


class StudyError(ValueError):
    """A study file that cannot be run; the message names the offending entry."""


@dataclass(frozen=True)
class RenderSettings:
    spp: int
    passes: int
    width: int
    height: int
    threads: int = C.RENDER_THREADS  #: Dr.Jit threads of each path-traced render (its image depends on it)
    integrator: str = STUDY_INTEGRATOR  #: the path tracer (``haze`` or ``volpath``)

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "RenderSettings":
        try:
            s = cls(int(d["spp"]), int(d["passes"]), int(d["width"]), int(d["height"]),
                    int(d.get("threads", C.RENDER_THREADS)), str(d.get("integrator", STUDY_INTEGRATOR)))
        except (KeyError, TypeError, ValueError) as exc:
            raise StudyError(f"{where}: needs integer spp, passes, width, height ({exc})") from exc
        if min(s.spp, s.passes, s.width, s.height, s.threads) < 1 or s.passes < 2 \
                or s.threads > C.MAX_RENDER_THREADS:
            raise StudyError(f"{where}: spp, width, height must be >= 1, passes >= 2 and threads in "
                             f"1..{C.MAX_RENDER_THREADS}, got {s}")
        if s.integrator not in INTEGRATORS:
            raise StudyError(f"{where}: integrator {s.integrator!r} is not one of {', '.join(INTEGRATORS)}")
        return s


@dataclass(frozen=True)
class RenderJob:
    """One reference render the study needs."""

    id: str  #: e.g. "scene/inside", "sweep/albedo/0.9", "stability/albedo exactly 1"
    group: str  #: "scene", "sweep" or "stability"
    kind: str  #: scene kind (scenes/<kind>.xml)
    overrides: dict  #: scene parameter overrides (strings or numbers)
    settings: RenderSettings
    label: str = ""  #: human-readable description
    sweep: str | None = None  #: sweep name, for group "sweep"
    value: object = None  #: swept value, for group "sweep"
    engine: str = "mitsuba"  #: "mitsuba" (path tracing) or "disort" (plane-parallel, noise-free)
    twin_of: str | None = None  #: for a discrete-ordinates twin: the id of the path-traced job it checks


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    seed: int
    settings: RenderSettings
    calibration: dict
    scenes: dict  #: id -> {"kind": ..., "set": {...}}
    sweeps: dict  #: name -> {"base": scene id, "param": name, "values": [...]}
    stability: list
    stability_settings: RenderSettings
    validation: dict = field(default_factory=lambda: {"spp": 4096, "seeds": 4})
    truth_settings: RenderSettings | None = None  #: size of the discrete-ordinates images
    agreement: list = field(default_factory=list)  #: path tracer vs discrete ordinates: extra cases
    agreement_settings: RenderSettings | None = None
    maps: dict = field(default_factory=dict)  #: name -> {"base", "x": {param, values}, "y": {param, values}}
    map_settings: RenderSettings | None = None
    #: laws across haze states (issue 20): {"states", "seed", "max_pixels", "folds", "corrected"} or {} (none)
    laws: dict = field(default_factory=dict)
    laws_settings: RenderSettings | None = None
    #: the report's shader timing: image side ``px``, timed ``frames``, numpy ``repeats``
    shader_cost: dict = field(default_factory=lambda: dict(SHADER_COST_DEFAULTS))
    #: the recommendation's sun grid for ``table``: see :data:`SHIP_DEFAULTS`
    ship: dict = field(default_factory=lambda: dict(SHIP_DEFAULTS))
    #: the coverage check beside the calibration's, under exponential-kernel misfits:
    #: {"lengths_px": [...], "replicates": n} or {} (none)
    coverage_kernels: dict = field(default_factory=dict)
    #: 3-D haze against the C++ grid medium and the flux balance (:func:`_grid3d_settings`) or {} (none)
    grid3d: dict = field(default_factory=dict)
    #: patchy haze in the failure atlas (:func:`_patchy_settings`, :mod:`hazestudy.stages.patchy_atlas`) or {} (none)
    patchy_atlas: dict = field(default_factory=dict)
    #: converged references near the panels (:func:`_panel_settings`, :mod:`hazestudy.stages.panel_reference`) or {} (none)
    panel_reference: dict = field(default_factory=dict)
    source: str = ""
    jobs: list = field(default_factory=list)

    def scene_jobs(self) -> list[RenderJob]:
        """The study's scenes on their converged reference (discrete ordinates where plane-parallel)."""
        return [j for j in self.jobs if j.group == "scene"]

    def pathtraced_scene_jobs(self) -> list[RenderJob]:
        """The study's scenes as the path tracer renders them (the calibration beside)."""
        return [j for j in self.jobs if j.group in ("scene", "mitsuba") and j.engine == "mitsuba"]

    def twins(self) -> list[RenderJob]:
        """Discrete-ordinates twins of path-traced jobs (pixel-aligned, for the agreement)."""
        return [j for j in self.jobs if j.twin_of]

    def job(self, job_id: str) -> RenderJob:
        for j in self.jobs:
            if j.id == job_id:
                return j
        raise KeyError(job_id)


def preset_path(preset: str) -> Path:
    """A preset name (``quick``, ``full``) or a path to a YAML file."""
    p = Path(preset)
    if not str(preset).strip():
        raise StudyError("--preset '': empty; give a preset name or a .yaml file")
    if p.is_dir():
        raise StudyError(f"{p}: is a folder, not a preset file; give a .yaml file or a preset name")
    if p.suffix in (".yaml", ".yml"):
        if p.is_file():
            return p
        if p.parent != Path("."):
            raise StudyError(f"{p}: no such preset file")
    candidate = paths.CONFIGS_DIR / f"{p.stem if p.suffix in ('.yaml', '.yml') else preset}.yaml"
    if not candidate.is_file():
        known = sorted(f.stem for f in paths.CONFIGS_DIR.glob("*.yaml"))
        raise StudyError(f"unknown preset {preset!r}{_did_you_mean(preset, known)} (known: {', '.join(known)}; "
                         f"or give the path of a .yaml file)")
    return candidate


def load_study(preset: str = "quick", overrides: dict | None = None) -> Study:
    """Read and validate a study; ``overrides`` replace top-level keys (tests use it)."""
    path = preset_path(preset)
    raw = read_preset(path)
    raw.update(overrides or {})
    return study_from_dict(raw, source=str(path))


def read_preset(path: Path) -> dict:
    """The mapping in a preset file; :class:`StudyError` naming it if it is not YAML text
    holding a mapping (a parse error, a binary file, a list)."""
    try:
        raw = yaml.safe_load(Path(path).read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = " ".join(str(exc).split())[:160]
        raise StudyError(f"{path}: not a readable YAML preset ({reason}); fix it or choose another preset") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise StudyError(f"{path}: a preset must be a mapping (name:, render:, scenes:, ...), not a YAML "
                         f"{type(raw).__name__}")
    return raw



# ------------------------------------------------------------------ the preset schema
#
# One declarative table (:data:`PRESET`) says every key a preset may hold, its type and
# range; :func:`check_preset` checks a whole preset against it before anything is built,
# so a typo, a wrong type or a value out of range is one line naming the file and the key
# path (``render.spp``), never a silently ignored or truncated entry. To add a key, add a
# row to the table of its section (and read it in :func:`study_from_dict`).


@dataclass(frozen=True)
class Int:
    """An integer (not a bool, not 4.5) in ``[low, high]``."""
    low: int | None = None
    high: int | None = None

    def check(self, value, key):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"expected {self.wanted()}, got {_shown(value)}"
        if (self.low is not None and value < self.low) or (self.high is not None and value > self.high):
            return f"{value} is out of range: expected {self.wanted()}"
        return None

    def wanted(self):
        bounds = [f">= {self.low}" if self.low is not None else "", f"<= {self.high}" if self.high is not None else ""]
        return " ".join(["an integer", " and ".join(b for b in bounds if b)]).strip()


@dataclass(frozen=True)
class Num:
    """A finite number (an integer or a float, not a bool)."""

    def check(self, value, key):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value \
                or value in (float("inf"), float("-inf")):
            return f"expected a finite number, got {_shown(value)}"
        return None


@dataclass(frozen=True)
class Text:
    """A string; with ``choices``, one of them (did-you-mean for a near miss)."""
    choices: tuple = ()
    nonempty: bool = True

    def check(self, value, key):
        if not isinstance(value, str):
            return f"expected text, got {_shown(value)}"
        if self.nonempty and not value.strip():
            return "must not be empty"
        if self.choices and value not in self.choices:
            return f"{value!r} is not one of {', '.join(self.choices)}{_did_you_mean(value, self.choices)}"
        return None


@dataclass(frozen=True)
class SceneValue:
    """A scene parameter's value as ``--set`` takes it: a number, text, or a list of
    numbers (the scene layer checks its meaning; see :func:`check_refusals`)."""

    def check(self, value, key):
        if isinstance(value, list):
            return None if value and all(not isinstance(v, (bool, list, dict)) and v is not None for v in value) \
                else f"expected a number, text or a non-empty list of numbers, got {_shown(value)}"
        if value is None or isinstance(value, (bool, dict)):
            return f"expected a number, text or a list of numbers, got {_shown(value)}"
        return None


@dataclass(frozen=True)
class Record:
    """A mapping with known ``fields`` (name -> schema); ``required`` names must be there."""
    fields: dict
    required: tuple = ()


@dataclass(frozen=True)
class MapOf:
    """A mapping of free names (scene ids, sweep names) to ``value``s; ``min_len`` entries at least."""
    value: object
    min_len: int = 0


@dataclass(frozen=True)
class ListOf:
    """A list of ``item``s, ``min_len <= len <= max_len``."""
    item: object
    min_len: int = 1
    max_len: int | None = None


def _shown(value) -> str:
    text = "null" if value is None else repr(value)
    kind = "null" if value is None else type(value).__name__
    return text if len(text) <= 40 else f"a {kind}"


def _did_you_mean(name, known) -> str:
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


#: Seeds: numpy's generators take 32-bit seeds [1].
MAX_SEED = 2**32 - 1
#: Largest image side of any render of a preset [px].
MAX_SIDE_PX = 8192
#: Most production steps of a calibration chain [steps].
MAX_CAL_STEPS = 10**7

_SIDE = Int(1, MAX_SIDE_PX)
#: Render settings (``render:``, ``agreement.render_settings``, ``stability.render_settings``,
#: ``truth:`` and ``maps.size``, which take a subset and the rest from ``render:``).
RENDER_FIELDS = {"spp": Int(1, 2**24), "passes": Int(2, 10_000), "width": _SIDE, "height": _SIDE,
                 "threads": Int(1, C.MAX_RENDER_THREADS), "integrator": Text(tuple(INTEGRATORS))}
_RENDER_KEYS = ("spp", "passes", "width", "height")
#: A scene parameter override table (``set:``): names and values as for ``--set``.
SETS = MapOf(SceneValue())
#: A named render case (agreement, stability).
CASE = Record({"name": Text(), "kind": Text(tuple(KINDS)), "set": SETS}, required=("name", "kind"))
AXIS = Record({"param": Text(), "values": ListOf(SceneValue())}, required=("param", "values"))

#: Axes of a ``table`` resolution (:class:`analysis.corrected.table.TableResolution`).
TABLE_AXES = ("n_x", "n_mu", "n_phi", "n_xe", "n_theta", "n_az")

#: The 3-D check (``grid3d:``, :mod:`hazestudy.checks.suite3d`): samples per pass and passes
#: of each side (the agreement test needs MIN_PASSES), the film [px] (default: grid3d's per
#: kind), the kinds and cases, the perturbations and where they run (default: every kind and
#: case asked), the flux balance's samples and passes a meter and its absorbing control's albedo.
_GRID3D_KIND, _GRID3D_CASE = Text(tuple(KINDS)), Text(suite3d.CASES)
GRID3D_FIELDS = {"spp": Int(1, 2**20), "passes": Int(MIN_PASSES, 10_000), "film": Int(2, 1024),
                 "kinds": ListOf(_GRID3D_KIND), "cases": ListOf(_GRID3D_CASE),
                 "perturbations": ListOf(Text(tuple(grid3d.PERTURBATIONS)), 0),
                 "perturb_kinds": ListOf(_GRID3D_KIND), "perturb_cases": ListOf(_GRID3D_CASE),
                 "flux": Record({"spp": Int(1, 2**24), "passes": Int(2, 10_000), "control_albedo": Num()},
                                required=("spp", "passes"))}

#: The patchy-haze atlas (``patchy_atlas:``, :mod:`hazestudy.stages.patchy_atlas`): the views,
#: film [px], samples per pass and passes, the swept CVs and correlation lengths (a factor
#: of one of the scene's scales), the realistic field, the area-mean block [px] and the
#: verdicts' tolerance (relative rms error); ``set``: scene parameters every view takes (optional);
#: ``perturbation``: samples per pass and passes of the perturbation estimator's render of each
#: field up to CV ``max_cv`` (absent: every field), which then is the reference, the path
#: tracer's render at ``check`` (samples, passes; absent: ``spp``, ``passes``) its per-pixel
#: check (optional).
PATCHY_FIELDS = {"kinds": ListOf(Text(("inside", "inside_up", "above_down", "above"))), "film": Int(4, 512),
                 "spp": Int(1, 2**20), "passes": Int(2, 10_000), "cvs": ListOf(Num()),
                 "lengths": MapOf(Record({"scale": Text(("mfp", "transport_mfp", "diffusion_length", "h")),
                                          "factor": Num()}, required=("scale", "factor"))),
                 "realistic": Record({"cv": Num(), "outer_scale_m": Num(), "period_m": Num(), "cells": Int(4, 256),
                                      "slope": Num()}, required=("cv", "outer_scale_m", "period_m", "cells")),
                 "block_px": Int(1, 512), "tolerance": Num(), "set": SETS,
                 "perturbation": Record({"spp": Int(1, 2**20), "passes": Int(MIN_PASSES, 10_000), "max_cv": Num(),
                                         "check": Record({"spp": Int(1, 2**20), "passes": Int(MIN_PASSES, 10_000)},
                                                         required=("spp", "passes"))},
                                        required=("spp", "passes"))}

#: Converged references near the panels (``panel_reference:``, :mod:`hazestudy.stages.panel_reference`):
#: the study scenes (keys of ``scenes:``) rendered by the perturbation estimator at their
#: reference's film (samples per pass, passes), the check at the path tracer's film, and the
#: width [px] of the ring of sky and ground pixels around the panels called "near" them.
PANEL_REFERENCE_FIELDS = {"scenes": ListOf(Text()), "spp": Int(1, 2**20), "passes": Int(MIN_PASSES, 10_000),
                          "check": Record({"spp": Int(1, 2**20), "passes": Int(MIN_PASSES, 10_000)},
                                          required=("spp", "passes")),
                          "near_px": Int(1, 64)}

#: The whole preset.
PRESET = Record({
    "name": Text(),
    "description": Text(nonempty=False),
    "seed": Int(0, MAX_SEED),
    "render": Record(RENDER_FIELDS, required=_RENDER_KEYS),
    "truth": Record({"width": _SIDE, "height": _SIDE}),
    "validation": Record({"spp": Int(1, 2**24), "seeds": Int(2, 10_000), "cases": ListOf(ListOf(Num(), 3, 3))}),
    "shader_cost": Record({"px": Int(16, 4096), "frames": Int(3, 10_000), "repeats": Int(1, 10_000)}),
    "ship": Record({"centres_deg": ListOf(Num()), "spacings_deg": ListOf(Num()), "scenes": ListOf(Text()),
                    "repeats": Int(1, 10_000), "resolution": Record({k: Int(2, 1000) for k in TABLE_AXES})}),
    "calibration": Record({"method": Text(tuple(METHODS)), "max_pixels": Int(0, 10**9),
                           "max_steps": Int(1, MAX_CAL_STEPS), "burn": Int(0, MAX_CAL_STEPS),
                           "check_every": Int(1, MAX_CAL_STEPS), "misfit": Text(("neff", "independent")),
                           "holdout_blocks": Int(0, 64), "coverage_replicates": Int(0, 100_000),
                           "coverage_mechanism": Text(("study", "exponential")),
                           "coverage_emcee_checks": Int(0, 1000)}),
    "scenes": MapOf(Record({"kind": Text(tuple(KINDS)), "set": SETS}, required=("kind",))),
    "sweeps": MapOf(Record({"base": Text(), "param": Text(), "values": ListOf(SceneValue()), "set": SETS},
                           required=("base", "param", "values"))),
    "maps": Record({"size": Record({"width": _SIDE, "height": _SIDE}),
                    "maps": MapOf(Record({"base": Text(), "x": AXIS, "y": AXIS, "set": SETS},
                                         required=("base", "x", "y")))}),
    "agreement": Record({"render_settings": Record(RENDER_FIELDS, required=_RENDER_KEYS), "cases": ListOf(CASE, 0)}),
    "stability": Record({"render": ListOf(CASE, 0), "render_settings": Record(RENDER_FIELDS, required=_RENDER_KEYS)}),
    "coverage_kernels": Record({"lengths_px": ListOf(Num()), "replicates": Int(0, 100_000),
                                "emcee_checks": Int(0, 1000)}),
    "grid3d": Record(GRID3D_FIELDS, required=("spp", "passes", "kinds", "cases")),
    "patchy_atlas": Record(PATCHY_FIELDS, required=tuple(k for k in PATCHY_FIELDS if k not in ("set", "perturbation"))),
    "panel_reference": Record(PANEL_REFERENCE_FIELDS, required=tuple(PANEL_REFERENCE_FIELDS)),
    "laws": Record({"states": Int(0, 4096), "seed": Int(0, MAX_SEED), "size": Record({"width": _SIDE, "height": _SIDE}),
                    "max_pixels": Int(0, 10**9), "folds": Int(2, 100),
                    "corrected": ListOf(Text(("table", "twostream")), 0, 2)}),
}, required=("name", "render", "scenes"))


def schema_problems(schema, value, key: str = ""):
    """Yield ``(key path, problem)`` for every place ``value`` breaks ``schema``."""
    here = key or "the preset"
    if isinstance(schema, Record):
        if not isinstance(value, dict):
            yield here, f"must be a mapping, not {_shown(value)}"
            return
        for name in value:  # a typo first: it also explains a missing key
            if name not in schema.fields:
                yield (f"{key}.{name}" if key else str(name)), (
                    f"unknown key{_did_you_mean(name, schema.fields)}; known: {', '.join(schema.fields)}")
        for name in schema.required:
            if name not in value:
                yield here, f"needs {name!r}"
        for name, item in value.items():
            if name in schema.fields:
                yield from schema_problems(schema.fields[name], item, f"{key}.{name}" if key else str(name))
    elif isinstance(schema, MapOf):
        if not isinstance(value, dict):
            yield here, f"must be a mapping, not {_shown(value)}"
            return
        if len(value) < schema.min_len:
            yield here, f"needs at least {schema.min_len} entry"
        for name, item in value.items():
            yield from schema_problems(schema.value, item, f"{key}.{name}")
    elif isinstance(schema, ListOf):
        if not isinstance(value, list):
            yield here, f"must be a list, not {_shown(value)}"
            return
        if len(value) < schema.min_len or (schema.max_len is not None and len(value) > schema.max_len):
            n = (f"{schema.min_len}" if schema.max_len == schema.min_len else
                 f"at least {schema.min_len}" + (f" and at most {schema.max_len}" if schema.max_len else ""))
            yield here, f"must hold {n} item(s), got {len(value)}" + (" (nothing would run)" if not value else "")
        for i, item in enumerate(value):
            yield from schema_problems(schema.item, item, f"{key}[{i}]")
    else:
        problem = schema.check(value, key)
        if problem:
            yield here, problem


def check_preset(raw, source: str) -> None:
    """:class:`StudyError` naming ``source`` and the first key path that breaks :data:`PRESET`,
    or a part of the preset the study would silently drop; nothing is built before."""
    for path, problem in schema_problems(PRESET, raw):
        raise StudyError(f"{source}: {path}: {problem}")
    scenes = raw["scenes"]
    bases = [(f"sweeps.{n}.base", e["base"]) for n, e in (raw.get("sweeps") or {}).items()]
    bases += [(f"maps.maps.{n}.base", e["base"]) for n, e in ((raw.get("maps") or {}).get("maps") or {}).items()]
    for path, base in bases:
        if base not in scenes:
            raise StudyError(f"{source}: {path}: {base!r} is not a scene of the study"
                             f"{_did_you_mean(base, scenes)}; known: {', '.join(map(str, scenes))}")
    for i, case in enumerate((raw.get("agreement") or {}).get("cases") or []):
        if not plane_parallel(case.get("set") or {}):
            raise StudyError(f"{source}: agreement.cases[{i}] ({case['name']!r}): has density noise, so the "
                             f"discrete-ordinates comparison it exists for cannot be made; remove "
                             f"noise_amplitude or move the case to stability.render")
    for section, field_name in (("agreement", "cases"), ("stability", "render")):
        names = [c["name"] for c in (raw.get(section) or {}).get(field_name) or []]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise StudyError(f"{source}: {section}.{field_name}: duplicate case names {dup}")
    for path, values in [(f"sweeps.{n}.values", e["values"]) for n, e in (raw.get("sweeps") or {}).items()] + [
            (f"maps.maps.{n}.{a}.values", e[a]["values"])
            for n, e in ((raw.get("maps") or {}).get("maps") or {}).items() for a in ("x", "y")]:
        texts = [str(v) for v in values]
        dup = sorted({t for t in texts if texts.count(t) > 1})
        if dup:
            raise StudyError(f"{source}: {path}: duplicate values {dup}")


def _mapping(raw: dict, key: str, where: str) -> dict:
    """``raw[key]`` (a mapping, ``{}`` if absent); :class:`StudyError` if it is something else."""
    value = raw.get(key) or {}
    if not isinstance(value, dict):
        raise StudyError(f"{where}: {key!r} must be a mapping, not a {type(value).__name__}")
    return value


def study_from_dict(raw: dict, source: str = "<dict>") -> Study:
    """The study of the preset mapping ``raw``, checked whole first (:func:`check_preset`)."""
    where = source
    check_preset(raw, source)
    settings = RenderSettings.from_dict(_mapping(raw, "render", where), f"{where}: render")
    scenes = {}
    for sid, entry in _mapping(raw, "scenes", where).items():
        if not isinstance(entry, dict) or "kind" not in entry:
            raise StudyError(f"{where}: scene {sid!r} needs a 'kind'")
        scenes[sid] = {"kind": entry["kind"], "set": dict(entry.get("set") or {})}
    sweeps = {}
    for name, entry in _mapping(raw, "sweeps", where).items():
        for key in ("base", "param", "values"):
            if not isinstance(entry, dict) or key not in entry:
                raise StudyError(f"{where}: sweep {name!r} needs {key!r}")
        if entry["base"] not in scenes:
            raise StudyError(f"{where}: sweep {name!r}: base {entry['base']!r} is not a scene of the study")
        sweeps[name] = {"base": entry["base"], "param": entry["param"], "values": list(entry["values"]),
                        "set": dict(entry.get("set") or {})}
    stab = _mapping(raw, "stability", where)
    stability = list(stab.get("render") or [])
    stab_settings = RenderSettings.from_dict(stab.get("render_settings") or raw["render"], f"{where}: stability")
    truth = _mapping(raw, "truth", where)
    truth_settings = RenderSettings.from_dict({**raw["render"], **truth}, f"{where}: truth")
    agr = _mapping(raw, "agreement", where)
    agreement = list(agr.get("cases") or [])
    for case in agreement:
        if not isinstance(case, dict) or "name" not in case or "kind" not in case:
            raise StudyError(f"{where}: agreement case {case!r} needs 'name' and 'kind'")
    agr_settings = RenderSettings.from_dict(agr.get("render_settings") or raw["render"], f"{where}: agreement")
    mp = _mapping(raw, "maps", where)
    maps = {}
    for name, entry in (mp.get("maps") or {}).items():
        ok = isinstance(entry, dict) and entry.get("base") in scenes and all(
            isinstance(entry.get(a), dict) and "param" in entry[a] and list(entry[a].get("values") or [])
            for a in ("x", "y"))
        if not ok:
            raise StudyError(f"{where}: map {name!r} needs a 'base' scene of the study and 'x', 'y' with 'param' "
                             f"and 'values'")
        maps[name] = {"base": entry["base"], "x": dict(entry["x"]), "y": dict(entry["y"]),
                      "set": dict(entry.get("set") or {})}
    map_settings = RenderSettings.from_dict({**raw["render"], **(mp.get("size") or {})}, f"{where}: maps")
    study = Study(
        name=str(raw["name"]),
        description=str(raw.get("description", "")).strip(),
        seed=int(raw.get("seed", 0)),
        settings=settings,
        calibration=dict(raw.get("calibration") or {}),
        scenes=scenes,
        sweeps=sweeps,
        stability=stability,
        stability_settings=stab_settings,
        validation=_validation_settings(_mapping(raw, "validation", where), where),
        truth_settings=truth_settings,
        agreement=agreement,
        agreement_settings=agr_settings,
        maps=maps,
        map_settings=map_settings,
        laws=_laws_settings(_mapping(raw, "laws", where)),
        laws_settings=RenderSettings.from_dict({**raw["render"], **((raw.get("laws") or {}).get("size") or {})},
                                               f"{where}: laws"),
        shader_cost=_shader_cost_settings(_mapping(raw, "shader_cost", where), where),
        ship=_ship_settings(_mapping(raw, "ship", where), where),
        coverage_kernels=dict(_mapping(raw, "coverage_kernels", where)),
        grid3d=_grid3d_settings(_mapping(raw, "grid3d", where), where),
        patchy_atlas=_patchy_settings(_mapping(raw, "patchy_atlas", where), where),
        panel_reference=_panel_settings(_mapping(raw, "panel_reference", where), raw["scenes"], where),
        source=source,
    )
    study.jobs.extend(_expand(study))
    return study


#: The report's shader timing when the preset gives none: image side [px], timed frames,
#: numpy repeats (medians of each).
SHADER_COST_DEFAULTS = {"px": 512, "frames": 9, "repeats": 3}
#: Largest image side of the shader timing [px].
MAX_SHADER_COST_PX = 4096


def _shader_cost_settings(entry: dict, where: str) -> dict:
    """The shader-cost stage's settings: ``px`` in 16..MAX_SHADER_COST_PX, ``frames`` >= 3,
    ``repeats`` >= 1, all integers."""
    out = {**SHADER_COST_DEFAULTS, **entry}
    unknown = sorted(set(out) - set(SHADER_COST_DEFAULTS))
    try:
        ok = not unknown and 16 <= int(out["px"]) <= MAX_SHADER_COST_PX and int(out["frames"]) >= 3 \
            and int(out["repeats"]) >= 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise StudyError(f"{where}: shader_cost needs integer px in 16..{MAX_SHADER_COST_PX}, frames >= 3 and "
                         f"repeats >= 1 (and nothing else), got {entry}")
    return {k: int(v) for k, v in out.items()}


#: The recommendation's sun grid when the preset gives none: sun elevations at which the
#: table interpolated between suns is scored [deg], the grid spacings [deg] (nodes at
#: centre -/+ spacing/2), the study scenes it is scored on, the repeats of the cheap
#: per-frame updates timed, and the table's nodes per axis: a coarse table here (a tiny
#: study's seconds); the axes not given take the shipped table's, so ``resolution: {}``
#: is the shipped table (about 4 s a solve).
SHIP_DEFAULTS = {"centres_deg": [30.0], "spacings_deg": [10.0, 20.0], "scenes": ["inside", "above"], "repeats": 50,
                 "resolution": {"n_x": 17, "n_mu": 9, "n_phi": 13, "n_xe": 9, "n_theta": 7, "n_az": 4}}


def _ship_settings(entry: dict, where: str) -> dict:
    """The recommendation stage's settings: every ``centre -/+ spacing/2`` a sun elevation in
    (0, 90] deg, spacings > 0 (the schema checked the types)."""
    out = {**SHIP_DEFAULTS, **entry}
    bad = [(c, s) for c in out["centres_deg"] for s in out["spacings_deg"]
           if not (s > 0 and 0 < c - s / 2 and c + s / 2 <= 90)]
    if bad:
        c, s = bad[0]
        raise StudyError(f"{where}: ship: centre {c:g} deg with spacing {s:g} deg puts a grid node outside (0, 90] "
                         f"deg of sun elevation")
    return {**out, "centres_deg": [float(c) for c in out["centres_deg"]],
            "spacings_deg": [float(s) for s in out["spacings_deg"]], "resolution": dict(out["resolution"])}


def _validation_settings(entry: dict, where: str) -> dict:
    """The adding-doubling stage's settings: positive integers ``spp`` and ``seeds``, optional ``cases``."""
    out = {"spp": 4096, "seeds": 4, **entry}
    try:
        ok = int(out["spp"]) >= 1 and int(out["seeds"]) >= 2 and all(
            len([float(x) for x in c]) == 3 for c in out.get("cases") or [])
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise StudyError(f"{where}: validation needs integer spp >= 1, seeds >= 2 and cases of three numbers "
                         f"(albedo, optical thickness, g), got {entry}")
    return out


def _patchy_settings(entry: dict, where: str) -> dict:
    """The patchy atlas's settings (the schema checked the types), or {} (none): CVs in (0, 3],
    length factors and the realistic field's scales > 0, its CV in (0, 3], the block within
    the film, the tolerance in (0, 1)."""
    if not entry:
        return {}
    re = dict(entry["realistic"])
    problems = [f"cvs: {v} must be in (0, 3]" for v in entry["cvs"] if not 0 < v <= 3]
    problems += [f"lengths.{k}.factor: {v['factor']} must be > 0" for k, v in entry["lengths"].items()
                 if not v["factor"] > 0]
    problems += [f"realistic.{k}: {re[k]} must be > 0" for k in ("outer_scale_m", "period_m") if not re[k] > 0]
    if not 0 < re["cv"] <= 3:
        problems.append(f"realistic.cv: {re['cv']} must be in (0, 3]")
    if entry["block_px"] > entry["film"]:
        problems.append(f"block_px: {entry['block_px']} is wider than the film ({entry['film']} px)")
    if not 0 < entry["tolerance"] < 1:
        problems.append(f"tolerance: {entry['tolerance']} must be in (0, 1)")
    if problems:
        raise StudyError(f"{where}: patchy_atlas." + problems[0])
    return {**{k: entry[k] for k in PATCHY_FIELDS if k in entry}, "kinds": list(entry["kinds"]),
            "set": dict(entry.get("set") or {}),
            "cvs": [float(v) for v in entry["cvs"]], "lengths": {k: dict(v) for k, v in entry["lengths"].items()},
            "realistic": re}


#: Scene kinds the perturbation estimator does not render with their panels (the ``above``
#: view's stand above the layer, where its walk does not go; the probe it refuses).
PANEL_REFERENCE_REFUSED = (*PANELS_OUTSIDE_LAYER, "probe")


def _panel_settings(entry: dict, scenes: dict, where: str) -> dict:
    """The panel references' settings (the schema checked the types), or {} (none): each
    scene once, among the preset's scenes, of a kind the estimator renders with its panels,
    plane-parallel (it has a discrete-ordinates reference) and with panels."""
    if not entry:
        return {}
    names = list(entry["scenes"])
    problems = [f"scenes: {n!r} is listed twice" for n in sorted({n for n in names if names.count(n) > 1})]
    for n in names:
        sc = scenes.get(n)
        if sc is None:
            problems.append(f"scenes: {n!r} is not a scene of this preset (scenes: {', '.join(scenes)})")
        elif sc["kind"] in PANEL_REFERENCE_REFUSED:
            problems.append(f"scenes: {n!r} is of kind {sc['kind']!r}, which the perturbation estimator does not "
                            f"render with its panels")
        elif not plane_parallel(sc.get("set") or {}):
            problems.append(f"scenes: {n!r} is not plane-parallel: it has no discrete-ordinates reference to compare")
        elif KINDS[sc["kind"]].targets is None or (sc.get("set") or {}).get("target_rows") == 0:
            problems.append(f"scenes: {n!r} has no panels or targets")
    if problems:
        raise StudyError(f"{where}: panel_reference." + problems[0])
    return {"scenes": names, "spp": int(entry["spp"]), "passes": int(entry["passes"]), "check": dict(entry["check"]),
            "near_px": int(entry["near_px"])}


def _grid3d_settings(entry: dict, where: str) -> dict:
    """The 3-D check's settings (the schema checked the types), or {} (none): no name
    twice in a list, the perturbations' kinds and cases among those run, the control's
    albedo in [0, 1); defaults filled in (perturbations none, on every kind and case)."""
    if not entry:
        return {}
    for name in ("kinds", "cases", "perturbations", "perturb_kinds", "perturb_cases"):
        values = list(entry.get(name) or [])
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            raise StudyError(f"{where}: grid3d.{name}: duplicate entries {dup}")
    for name, among in (("perturb_kinds", "kinds"), ("perturb_cases", "cases")):
        extra = [v for v in entry.get(name) or [] if v not in entry[among]]
        if extra:
            raise StudyError(f"{where}: grid3d.{name}: {extra[0]!r} is not one of grid3d.{among} "
                             f"({', '.join(entry[among])})")
    flux = dict(entry.get("flux") or {})
    if flux.get("control_albedo") is not None and not 0.0 <= flux["control_albedo"] < 1.0:
        raise StudyError(f"{where}: grid3d.flux.control_albedo: {flux['control_albedo']} must be in [0, 1) "
                         f"(the control absorbs)")
    return {"spp": entry["spp"], "passes": entry["passes"], "film": entry.get("film"),
            "kinds": list(entry["kinds"]), "cases": list(entry["cases"]),
            "perturbations": list(entry.get("perturbations") or []),
            "perturb_kinds": list(entry.get("perturb_kinds") or entry["kinds"]),
            "perturb_cases": list(entry.get("perturb_cases") or entry["cases"]), "flux": flux}


#: The laws' design when the preset's ``laws:`` block does not say: states per regime,
#: design seed, pixels per fit, folds of the held-out check, the corrected methods scored.
LAWS_DEFAULTS = {"states": 0, "seed": 0, "max_pixels": 300, "folds": 4, "corrected": ["table", "twostream"]}

#: The laws' design box per regime: variable -> (low, high, scale); "log" spaces the
#: scrambled Sobol coordinate logarithmically. The inside eye depth's top is also capped
#: at LAWS_EYE_DEPTH_CAP of the layer's optical thickness (the eye stays above the ground).
LAWS_DESIGN = {
    "inside": {"tau_h": (3.0, 100.0, "log"), "co_albedo": (1.0e-3, 0.2, "log"), "g": (0.0, 0.85, "lin"),
               "sun_elevation": (5.0, 80.0, "lin"), "eye_depth_mfp": (0.3, 16.0, "log")},
    "above": {"tau_h": (0.5, 50.0, "log"), "co_albedo": (1.0e-3, 0.2, "log"), "g": (0.0, 0.85, "lin"),
              "sun_elevation": (5.0, 80.0, "lin"), "eye_height_h": (0.05, 2.0, "log")},
}
LAWS_EYE_DEPTH_CAP = 0.9
#: The views of the laws' states (panel-free, so the discrete-ordinates image is exact):
#: inside, the ``inside`` kind's horizontal view (half sky through the layer, half ground);
#: above, ``above_down`` tilted to 30 deg below the horizon (view elevations about -60 to
#: 0 deg: the layer seen from steep to grazing). The layer top is the default h.
LAWS_VIEWS = {"inside": ("inside", {"target_rows": 0, "view_elevation": 0.0}),
              "above": ("above_down", {"target_rows": 0, "view_elevation": -30.0})}


def _laws_settings(entry: dict) -> dict:
    return {**LAWS_DEFAULTS, **{k: v for k, v in entry.items() if k != "size"}} if entry else {}


def laws_design(n: int, seed: int) -> dict:
    """regime -> list of n haze states (scene parameters) of a scrambled Sobol design with
    ``seed`` over :data:`LAWS_DESIGN` (one design per regime, seeds ``seed`` and ``seed + 1``)."""
    import warnings

    from scipy.stats import qmc

    out = {}
    for r, (regime, box) in enumerate(LAWS_DESIGN.items()):
        with warnings.catch_warnings():  # n need not be a power of 2 for a design that is stated
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(len(box), scramble=True, seed=seed + r).random(n) if n else []
        states = []
        for row in u:
            x = {}
            for (name, (lo, hi, scale)), ui in zip(box.items(), row):
                if name == "eye_depth_mfp":
                    hi = min(hi, LAWS_EYE_DEPTH_CAP * x["tau_h"])
                x[name] = float(math.exp(math.log(lo) + ui * (math.log(hi) - math.log(lo))) if scale == "log"
                                else lo + ui * (hi - lo))
            h = C.LAYER_TOP_M
            mfp = h / x["tau_h"]
            st = {"h": h, "mfp": round(mfp, 6), "albedo": round(1.0 - x["co_albedo"], 6), "g": round(x["g"], 6),
                  "sun_elevation": round(x["sun_elevation"], 4)}
            st["eye_z"] = round(h - x["eye_depth_mfp"] * st["mfp"], 6) if regime == "inside" \
                else round(h * (1.0 + x["eye_height_h"]), 6)
            states.append(st)
        out[regime] = states
    return out


def laws_jobs(study: Study) -> list[RenderJob]:
    """The laws' states as discrete-ordinates jobs (group ``laws``, value (regime, index))."""
    if not study.laws or not study.laws.get("states"):
        return []
    s = study.laws_settings or study.settings
    jobs = []
    for regime, states in laws_design(int(study.laws["states"]), int(study.laws["seed"])).items():
        kind, view = LAWS_VIEWS[regime]
        for i, st in enumerate(states):
            jobs.append(RenderJob(f"laws/{regime}/{i:03d}", "laws", kind, {**_size(s), **view, **st}, s,
                                  label=f"laws {regime} state {i}", value=(regime, i), engine="disort"))
    return jobs


def _size(settings: RenderSettings) -> dict:
    return {"width": settings.width, "height": settings.height}


def plane_parallel(overrides: dict) -> bool:
    """A scene without density noise or a density field is plane-parallel: the
    discrete-ordinates engine solves it."""
    if overrides.get("density_file"):
        return False
    try:
        return float(overrides.get("noise_amplitude", 0.0) or 0.0) == 0.0
    except (TypeError, ValueError):
        return False  # the scene layer refuses it with its own message


#: A study parameter of sweeps and maps, not the scene layer's: the eye's depth below the
#: layer top in mean free paths, so that thickness and eye depth vary separately (the
#: job gets ``eye_z = h - depth * lambda``, lambda the channel mean of ``mfp``).
EYE_DEPTH_PARAM = "eye_depth_mfp"


def with_eye_depth(over: dict) -> dict | None:
    """``over`` with :data:`EYE_DEPTH_PARAM` replaced by the ``eye_z`` it means (``h`` and
    the mean free path from ``over`` or the scene defaults: the channel mean of ``mfp``, or
    ``visibility / KOSCHMIEDER``, the mean free path at the reference wavelength, where the
    haze is given by its visibility); None where the eye would sit at or below the ground.
    Without the parameter, ``over`` unchanged."""
    if EYE_DEPTH_PARAM not in over:
        return over
    over = dict(over)
    depth = float(over.pop(EYE_DEPTH_PARAM))
    if over.get("visibility") is not None:
        mfp = [float(over["visibility"]) / C.KOSCHMIEDER]
    else:
        mfp = over.get("mfp", C.MEAN_FREE_PATH_M)
        mfp = [float(v) for v in (mfp if isinstance(mfp, (list, tuple)) else str(mfp).replace(";", ",").split(","))]
    eye_z = float(over.get("h", C.LAYER_TOP_M)) - depth * sum(mfp) / len(mfp)
    if not eye_z > 0:
        return None
    over["eye_z"] = eye_z
    return over


def _expand(study: Study) -> list[RenderJob]:
    """Every job of the study. Scenes and sweeps stand on the converged reference: the
    discrete-ordinates image (at the ``truth`` size) where the scene is plane-parallel,
    else the path tracer. Every study scene is also path traced (group ``mitsuba``, the
    calibration beside), and every plane-parallel path-traced job gets a pixel-aligned
    discrete-ordinates twin for the per-pixel agreement."""
    jobs = []
    truth = study.truth_settings or study.settings
    for sid, entry in study.scenes.items():
        over = entry["set"]
        if plane_parallel(over):
            jobs.append(RenderJob(f"scene/{sid}", "scene", entry["kind"], {**_size(truth), **over}, truth,
                                  label=sid, engine="disort"))
            jobs.append(RenderJob(f"mitsuba/{sid}", "mitsuba", entry["kind"], {**_size(study.settings), **over},
                                  study.settings, label=sid))
        else:
            jobs.append(RenderJob(f"scene/{sid}", "scene", entry["kind"], {**_size(study.settings), **over},
                                  study.settings, label=sid))
    for name, sw in study.sweeps.items():
        base = study.scenes[sw["base"]]
        for value in sw["values"]:
            over = with_eye_depth({**base["set"], **sw.get("set", {}), sw["param"]: value})
            if over is None:
                raise StudyError(f"{study.source}: sweep {name!r} = {value!r} puts the eye at or below the ground")
            pp = plane_parallel(over)
            s = truth if pp else study.settings
            jobs.append(
                RenderJob(
                    f"sweep/{name}/{value}", "sweep", base["kind"], {**_size(s), **over},
                    s, label=f"{name} = {value}", sweep=name, value=value, engine="disort" if pp else "mitsuba",
                )
            )
    for name, mp in study.maps.items():
        base = study.scenes[mp["base"]]
        for xv in mp["x"]["values"]:
            for yv in mp["y"]["values"]:
                over = with_eye_depth({**base["set"], **mp.get("set", {}), mp["x"]["param"]: xv,
                                       mp["y"]["param"]: yv})
                if over is None:  # an eye depth deeper than this cell's layer: no such scene
                    continue
                pp = plane_parallel(over)
                s = study.map_settings if pp else study.settings
                jobs.append(RenderJob(f"map/{name}/{xv}/{yv}", "map", base["kind"], {**_size(s), **over}, s,
                                      label=f"{name}: {mp['x']['param']} = {xv}, {mp['y']['param']} = {yv}",
                                      value=(name, xv, yv), engine="disort" if pp else "mitsuba"))
    jobs += laws_jobs(study)
    for case in study.agreement:
        jobs.append(RenderJob(f"agreement/{case['name']}", "agreement", case["kind"],
                              {**_size(study.agreement_settings), **(case.get("set") or {})},
                              study.agreement_settings, label=case["name"]))
    for case in study.stability:
        if "name" not in case or "kind" not in case:
            raise StudyError(f"{study.source}: stability case {case!r} needs 'name' and 'kind'")
        jobs.append(
            RenderJob(
                f"stability/{case['name']}", "stability", case["kind"],
                {**_size(study.stability_settings), **(case.get("set") or {})},
                study.stability_settings, label=case["name"],
            )
        )
    jobs += [RenderJob(f"disort:{j.id}", "twin", j.kind, j.overrides, j.settings, label=j.label, engine="disort",
                       twin_of=j.id)
             for j in list(jobs) if j.engine == "mitsuba" and plane_parallel(j.overrides)]
    ids = [j.id for j in jobs]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise StudyError(f"{study.source}: duplicate render ids {sorted(dup)}")
    return jobs


# ------------------------------------------------------------------ the plan against the scene layer


def job_spec(job: RenderJob):
    """The :class:`hazestudy.scenes.SceneSpec` of ``job``; ``ValueError`` if the scene layer
    refuses it (the scene layer parses numbers and lists as it parses text)."""
    return resolve(job.kind, job.overrides)


def refused_parts(study: Study) -> dict[str, str]:
    """job id -> the scene layer's reason, for every job of ``study`` it refuses."""
    refused = {}
    for job in (j for j in study.jobs if not j.twin_of):  # a twin repeats its job's scene
        try:
            job_spec(job)
        except ValueError as exc:
            refused[job.id] = str(exc)
    return refused


def check_refusals(study: Study) -> None:
    """Raise :class:`StudyError` naming every refused part of ``study`` (run before any stage)."""
    refused = refused_parts(study)
    if refused:
        parts = "; ".join(f"{job_id}: {reason}" for job_id, reason in refused.items())
        raise StudyError(f"{study.source}: the scene layer refuses {len(refused)} part(s) of study "
                         f"{study.name!r} ({parts}); fix them in the preset")
