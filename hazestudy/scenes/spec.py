"""The resolved scene: :func:`resolve` validates parameters into a :class:`SceneSpec`
whose XML arguments, targets and digest make the render."""

from __future__ import annotations

import re
import tempfile
from xml.etree import ElementTree
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis import constants as C
from plugins.density_field import content_digest
from plugins.haze_medium import slab_box

from hazestudy.infra.digests import digest, file_digest
from hazestudy.infra.mitsuba_env import mitsuba
from .camera import place_camera, sun_vector
from .integrators import DEFAULT_INTEGRATOR, check_integrator
from .kinds import KINDS, SceneKind
from .params import PARAMS, SceneError, chromatic_mfp, fail, floats_text
from .probe import place_probe
from .targets import place_targets


@dataclass
class SceneSpec:
    """A validated scene: ``params`` (user-facing, JSON-able), ``xml`` (load_file args)."""
    kind: str
    params: dict
    xml: dict
    derived: dict
    targets: list = field(default_factory=list)  #: one dict per panel (see :func:`place_targets`)
    mesh: str = ""  #: Wavefront OBJ text of the target panels ("" if none)
    scene_file: Path | None = None  #: a user's scene file of this kind (None: ``scenes/<kind>.xml``)

    @property
    def file(self) -> Path:
        return self.scene_file or KINDS[self.kind].file

    @property
    def film_size(self) -> tuple[int, int]:
        return int(self.xml["width"]), int(self.xml["height"])

    def load(self, integrator: str = DEFAULT_INTEGRATOR, **render_overrides):
        """The ``mi.Scene`` rendered by ``integrator`` (:data:`.integrators.INTEGRATORS`;
        ``render_overrides``: ``spp``, ``max_depth``, ``rr_depth``)."""
        return self.load_file(self.file, integrator, **render_overrides)

    def load_file(self, file, integrator: str = DEFAULT_INTEGRATOR, **render_overrides):
        """As :meth:`load`, from another scene ``file`` (benchmarks: the same scene with
        another medium plugin); parameters that ``file`` does not name are not passed."""
        mi = mitsuba()
        args = {k: str(v) for k, v in self.xml.items()}
        args.update({k: str(int(v)) for k, v in render_overrides.items()})
        if Path(file) != self.file:
            text = Path(file).read_text()
            args = {k: v for k, v in args.items() if f"${k}" in text}
        args["integrator"] = check_integrator(integrator)
        if not self.mesh:
            return mi.load_file(str(file), **args)
        with tempfile.TemporaryDirectory(prefix="hazestudy-targets-") as tmp:
            mesh_path = Path(tmp) / "targets.obj"
            mesh_path.write_text(self.mesh)
            args["targets_file"] = str(mesh_path)
            return mi.load_file(str(file), **args)

    def digest(self, render: dict | None = None) -> str:
        """Stable hash of the scene (its file, parameters, targets) and of ``render``, what
        the caller adds: an engine's settings and the digest of its code
        (:func:`hazestudy.infra.digests.product_code`), which covers the plugins."""
        field = self.params.get("density_file")
        field = {"sha256": content_digest(field)} if field else field  # its contents, not its path
        return digest({
            "kind": self.kind,
            "scene_file": file_digest(self.file),
            "params": {**self.params, "density_file": field},
            "xml": {k: v for k, v in self.xml.items() if k not in ("targets_file", "density_file")},
            "mesh": digest(self.mesh),
            "render": render or {},
        })

    def metadata(self) -> dict:
        """JSON-able description for image headers."""
        return {"scene": self.kind, "params": self.params, "derived": self.derived, "targets": self.targets}


def resolve(kind: str, overrides: dict | None = None, scene_file=None) -> SceneSpec:
    """Validate ``overrides`` (name -> text or number) for scene ``kind``; derive XML params.

    ``kind`` may also be the path of a Mitsuba scene file (``scenes/inside.xml`` or a
    user's edited copy): its kind is the one it declares (:func:`scene_file_kind`), and it
    is rendered in place of the kind's own file."""
    if scene_file is None and is_scene_file(kind):
        scene_file, kind = Path(kind), scene_file_kind(kind)
    if kind not in KINDS:
        raise SceneError(f"unknown scene {kind!r} (known: {', '.join(KINDS)})", "scene", kind)
    k = KINDS[kind]
    overrides = dict(overrides or {})
    for name in overrides:
        if name not in k.params:
            hint = "" if name not in PARAMS else f" (scene {kind!r} does not use it)"
            raise SceneError(f"unknown parameter {name!r}{hint}; scene {kind!r} takes: {', '.join(k.params)}",
                             name, overrides[name])
    p = {}
    for name in k.params:
        spec = PARAMS[name]
        default = k.defaults.get(name, spec.default)
        raw = overrides[name] if name in overrides else default
        p[name] = None if raw is None else spec.parse(raw)  # None: unset (visibility)
    given = {n for n, v in overrides.items() if v is not None}
    chroma = chromatic_mfp(p, given) if "mfp" in p else None
    spec = _build(k, p)
    if chroma is not None:
        spec.derived["extinction"] = chroma
    spec.scene_file = Path(scene_file) if scene_file is not None else None
    return spec


#: The line by which a scene file declares its kind (read by :func:`scene_file_kind`).
KIND_DECLARATION = re.compile(r'<default\s+name="hazestudy_kind"\s+value="([^"]*)"\s*/>')


def is_scene_file(name) -> bool:
    """Whether ``name`` names a scene file (ends in ``.xml``) rather than a kind."""
    return str(name).lower().endswith(".xml")


def scene_file_kind(path) -> str:
    """The kind a Mitsuba scene file declares with ``<default name="hazestudy_kind"
    value="KIND"/>``; :class:`SceneError` names the file if it is unreadable or declares
    none (the kind says which parameters, camera and targets the file expects)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SceneError(f"scene file {p}: not a text file (not UTF-8); give a Mitsuba scene XML", "scene",
                         str(p)) from None
    except OSError as exc:
        raise SceneError(f"scene file {p}: cannot read it ({exc.strerror or exc})", "scene", str(p)) from None
    try:
        ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise SceneError(f"scene file {p}: not well-formed XML ({exc}); fix it or start again from a copy of "
                         f"scenes/<kind>.xml", "scene", str(p)) from None
    m = KIND_DECLARATION.search(text)
    if not m:
        raise SceneError(f"scene file {p} declares no kind: it needs <default name=\"hazestudy_kind\" "
                         f"value=\"KIND\"/> with KIND one of {', '.join(KINDS)}", "scene", str(p))
    if m.group(1) not in KINDS:
        raise SceneError(f"scene file {p} declares the unknown kind {m.group(1)!r} (known: {', '.join(KINDS)})",
                         "scene", str(p))
    return m.group(1)


def _density_xml(p: dict) -> dict:
    """The medium's field properties (empty strings: none), after the checks that need more
    than one parameter: a period needs a field; a field excludes the noise."""
    path, period = p.get("density_file"), p.get("density_period")
    if period is not None and not path:
        fail("density_period", period, "needs a density_file (the field it tiles)")
    if path and p["noise_amplitude"] > 0:
        fail("density_file", path, f"with noise_amplitude={p['noise_amplitude']:g}: give the field or the "
             "noise, not both")
    return {"density_file": path or "", "density_period": floats_text(period) if period else "",
            "density_filter": p["density_filter"]}


def _build(k: SceneKind, p: dict) -> SceneSpec:
    h = p["h"]
    sigma_t = [1.0 / m for m in p["mfp"]]
    mfp_mean = float(np.mean(p["mfp"]))
    try:
        zmin, zmax = slab_box(0.0, h, p["extent"], p["profile"], p["edge_width"])
    except ValueError as exc:
        raise SceneError(str(exc), "h", h) from exc
    xml = {
        "sigma_t": floats_text(sigma_t), "albedo": floats_text(p["albedo"]), "g": p["g"],
        "bottom": 0.0, "top": h, "extent": p["extent"], "profile": p["profile"],
        "scale_height": p["scale_height"], "edge_width": p["edge_width"],
        "noise_amplitude": p["noise_amplitude"], "noise_scale": p["noise_scale"], "noise_seed": p["noise_seed"],
        **_density_xml(p),
        "box_center": floats_text([0.0, 0.0, 0.5 * (zmax - C.GROUND_SKIRT_M)]),
        "box_half": floats_text([p["extent"], p["extent"], 0.5 * (zmax + C.GROUND_SKIRT_M)]),
        "sun_direction": floats_text(-sun_vector(p["sun_elevation"], p["sun_azimuth"])),
        "sun_irradiance": p["sun_irradiance"], "sky_radiance": floats_text(p["sky_radiance"]),
        "ground_albedo": floats_text(p["ground_albedo"]),
    }
    derived = {"sigma_t": sigma_t, "mfp_mean": mfp_mean, "box_z": [-C.GROUND_SKIRT_M, zmax],
               "sun_to": sun_vector(p["sun_elevation"], p["sun_azimuth"]).tolist()}
    spec = SceneSpec(k.name, p, xml, derived)
    if k.eye == "probe":
        place_probe(spec)
    else:
        place_camera(spec, k, zmax)
    if k.targets:
        place_targets(spec, k, zmax)
    # float32 ray restarts skip ~(1 + |p|) RAY_EPSILON_REL of medium at each box entry
    # (docs/PHYSICS.md); near the top above the camera that is this fraction of a mean free path:
    reach = max(abs(h), abs(p.get("eye_z", h)))
    derived["restart_offset_mfp"] = (1.0 + reach) * C.RAY_EPSILON_REL / min(p["mfp"])
    return spec
