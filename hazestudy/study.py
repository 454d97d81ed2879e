"""Study definitions: which scenes, sweeps and stability cases a run covers.

Presets live in ``configs/<name>.yaml`` (readable, not code). :func:`load_study`
validates one and expands it into :class:`RenderJob` items, each a scene kind with
parameter overrides and render settings, identified by a stable, readable id.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from . import paths


class StudyError(ValueError):
    """A study file that cannot be run; the message names the offending entry."""


@dataclass(frozen=True)
class RenderSettings:
    spp: int
    passes: int
    width: int
    height: int

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "RenderSettings":
        try:
            s = cls(int(d["spp"]), int(d["passes"]), int(d["width"]), int(d["height"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise StudyError(f"{where}: needs integer spp, passes, width, height ({exc})") from exc
        if min(s.spp, s.passes, s.width, s.height) < 1 or s.passes < 2:
            raise StudyError(f"{where}: spp, width, height must be >= 1 and passes >= 2, got {s}")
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
    source: str = ""
    jobs: list = field(default_factory=list)

    def scene_jobs(self) -> list[RenderJob]:
        return [j for j in self.jobs if j.group == "scene"]

    def job(self, job_id: str) -> RenderJob:
        for j in self.jobs:
            if j.id == job_id:
                return j
        raise KeyError(job_id)


def preset_path(preset: str) -> Path:
    """A preset name (``quick``, ``full``) or a path to a YAML file."""
    p = Path(preset)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    candidate = paths.CONFIGS_DIR / f"{preset}.yaml"
    if not candidate.exists():
        known = sorted(f.stem for f in paths.CONFIGS_DIR.glob("*.yaml"))
        raise StudyError(f"unknown preset {preset!r} (known: {', '.join(known)}; or give a .yaml path)")
    return candidate


def load_study(preset: str = "quick", overrides: dict | None = None) -> Study:
    """Read and validate a study; ``overrides`` replace top-level keys (tests use it)."""
    path = preset_path(preset)
    with open(path) as f:
        raw = yaml.safe_load(f) or {}
    raw.update(overrides or {})
    return study_from_dict(raw, source=str(path))


def study_from_dict(raw: dict, source: str = "<dict>") -> Study:
    where = source
    for key in ("name", "render", "scenes"):
        if key not in raw:
            raise StudyError(f"{where}: missing key {key!r}")
    settings = RenderSettings.from_dict(raw["render"], f"{where}: render")
    scenes = {}
    for sid, entry in (raw.get("scenes") or {}).items():
        if not isinstance(entry, dict) or "kind" not in entry:
            raise StudyError(f"{where}: scene {sid!r} needs a 'kind'")
        scenes[sid] = {"kind": entry["kind"], "set": dict(entry.get("set") or {})}
    sweeps = {}
    for name, entry in (raw.get("sweeps") or {}).items():
        for key in ("base", "param", "values"):
            if key not in entry:
                raise StudyError(f"{where}: sweep {name!r} needs {key!r}")
        if entry["base"] not in scenes:
            raise StudyError(f"{where}: sweep {name!r}: base {entry['base']!r} is not a scene of the study")
        sweeps[name] = {"base": entry["base"], "param": entry["param"], "values": list(entry["values"])}
    stab = raw.get("stability") or {}
    stability = list(stab.get("render") or [])
    stab_settings = RenderSettings.from_dict(stab.get("render_settings") or raw["render"], f"{where}: stability")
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
        validation=dict(raw.get("validation") or {"spp": 4096, "seeds": 4}),
        source=source,
    )
    study.jobs.extend(_expand(study))
    return study


def _size(settings: RenderSettings) -> dict:
    return {"width": settings.width, "height": settings.height}


def _expand(study: Study) -> list[RenderJob]:
    jobs = []
    for sid, entry in study.scenes.items():
        jobs.append(
            RenderJob(f"scene/{sid}", "scene", entry["kind"], {**_size(study.settings), **entry["set"]},
                      study.settings, label=sid)
        )
    for name, sw in study.sweeps.items():
        base = study.scenes[sw["base"]]
        for value in sw["values"]:
            jobs.append(
                RenderJob(
                    f"sweep/{name}/{value}", "sweep", base["kind"],
                    {**_size(study.settings), **base["set"], sw["param"]: value},
                    study.settings, label=f"{name} = {value}", sweep=name, value=value,
                )
            )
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
    ids = [j.id for j in jobs]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise StudyError(f"{study.source}: duplicate render ids {sorted(dup)}")
    return jobs
