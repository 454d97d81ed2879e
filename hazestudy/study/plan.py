"""Study definitions: which scenes, sweeps and stability cases a run covers.

Presets live in ``configs/<name>.yaml`` (readable, not code). :func:`load_study`
validates one and expands it into :class:`RenderJob` items, each a scene kind with
parameter overrides and render settings, identified by a stable, readable id.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from analysis import constants as C

from hazestudy.infra import paths
from hazestudy.scenes import INTEGRATORS, STUDY_INTEGRATOR, resolve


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
    #: the report's shader timing: image side ``px``, timed ``frames``, numpy ``repeats``
    shader_cost: dict = field(default_factory=lambda: dict(SHADER_COST_DEFAULTS))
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
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    candidate = paths.CONFIGS_DIR / f"{preset}.yaml"
    if not candidate.exists():
        known = sorted(f.stem for f in paths.CONFIGS_DIR.glob("*.yaml"))
        raise StudyError(f"unknown preset {preset!r} (known: {', '.join(known)}; or give a .yaml path)")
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


def _mapping(raw: dict, key: str, where: str) -> dict:
    """``raw[key]`` (a mapping, ``{}`` if absent); :class:`StudyError` if it is something else."""
    value = raw.get(key) or {}
    if not isinstance(value, dict):
        raise StudyError(f"{where}: {key!r} must be a mapping, not a {type(value).__name__}")
    return value


def study_from_dict(raw: dict, source: str = "<dict>") -> Study:
    where = source
    for key in ("name", "render", "scenes"):
        if key not in raw:
            raise StudyError(f"{where}: missing key {key!r}")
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
        shader_cost=_shader_cost_settings(_mapping(raw, "shader_cost", where), where),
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


def _size(settings: RenderSettings) -> dict:
    return {"width": settings.width, "height": settings.height}


def plane_parallel(overrides: dict) -> bool:
    """A scene without density noise is plane-parallel: the discrete-ordinates engine solves it."""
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
    ``mfp`` from ``over`` or the scene defaults); None where the eye would sit at or below
    the ground. Without the parameter, ``over`` unchanged."""
    if EYE_DEPTH_PARAM not in over:
        return over
    over = dict(over)
    depth = float(over.pop(EYE_DEPTH_PARAM))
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
