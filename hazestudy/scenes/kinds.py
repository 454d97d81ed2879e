"""Scene kinds: which parameters each uses, where its eye is, which targets it has."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from analysis import constants as C

from hazestudy.infra import paths
from .params import PARAMS

_HAZE = ("h", "mfp", "angstrom", "visibility", "albedo", "g", "profile", "scale_height", "edge_width", "noise_amplitude",
         "noise_scale", "noise_seed", "density_file", "density_period", "density_filter", "extent", "sun_elevation", "sun_azimuth", "sun_irradiance",
         "sky_radiance", "ground_albedo")


_CAMERA = ("eye_z", "view_elevation", "fov", "width", "height")


@dataclass(frozen=True)
class SceneKind:
    name: str
    description: str
    params: tuple  #: the parameters this kind uses
    eye: str  #: "inside", "above" or "probe"
    targets: str | None  #: None, "panels" (fronto-parallel) or "ground"
    defaults: dict = field(default_factory=dict)  #: per-kind defaults

    @property
    def file(self) -> Path:
        return paths.scene_file(self.name)


#: Scene kinds: name -> :class:`SceneKind`.
KINDS: dict[str, SceneKind] = {k.name: k for k in (
    SceneKind("inside", "eye inside the haze looking at target panels at several distances",
              _HAZE + _CAMERA + ("target_albedo", "target_distances", "target_rows"), "inside", "panels",
              {"eye_z": C.EYE_INSIDE_Z_M, "view_elevation": C.VIEW_ELEVATION_INSIDE_DEG}),
    SceneKind("inside_up", "eye inside the haze looking up through the layer top to the sky",
              _HAZE + _CAMERA, "inside", None,
              {"eye_z": C.EYE_INSIDE_Z_M, "view_elevation": C.VIEW_ELEVATION_INSIDE_UP_DEG}),
    SceneKind("above_down", "eye above the layer looking down through it at ground targets",
              _HAZE + _CAMERA + ("target_albedo", "target_rows", "target_columns"), "above", "ground",
              {"eye_z": C.EYE_ABOVE_Z_M, "view_elevation": C.VIEW_ELEVATION_ABOVE_DOWN_DEG}),
    SceneKind("above", "eye and target panels above the layer (optically thin case)",
              _HAZE + _CAMERA + ("target_albedo", "target_distances", "target_rows"), "above", "panels",
              {"eye_z": C.EYE_ABOVE_Z_M, "view_elevation": C.VIEW_ELEVATION_ABOVE_DEG}),
    SceneKind("probe", "mean radiance N(z) (fluence / 4 pi) at depths inside the layer",
              _HAZE + ("width", "height", "probe_depths"), "probe", None),
)}


def describe() -> str:
    """Human-readable table of kinds and parameters (for ``hazestudy render --list``)."""
    lines = ["scene kinds:"]
    lines += [f"  {k.name:<11} {k.description}" for k in KINDS.values()]
    lines.append("parameters (name, default, unit: doc):")
    for s in PARAMS.values():
        kinds = ",".join(k.name for k in KINDS.values() if s.name in k.params)
        per_kind = any(s.name in k.defaults for k in KINDS.values())
        default = s.default if s.default is not None else ("per kind" if per_kind else "unset")
        lines.append(f"  {s.name:<17} {str(default):<22} {s.unit:<13} {s.doc} [{kinds}]")
    return "\n".join(lines)
