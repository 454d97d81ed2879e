"""The scene layer: scene kinds, parameter specs, validation, derived XML parameters.

One Mitsuba XML file per scene *kind* (``scenes/<kind>.xml``) with ``<default>``
parameters; :func:`resolve` turns user-facing parameters (``--set name=value``, all
strings or numbers) into a validated :class:`SceneSpec` whose :meth:`SceneSpec.load`
returns the ``mi.Scene``. Bad input raises :class:`SceneError` naming the parameter and
the value, before anything is rendered.

Geometry (metres, +z up, ground at z = 0, layer top at z = h): the camera sits at
``(0, 0, eye_z)`` and looks along azimuth 0 (+x) at elevation ``view_elevation``
(phi, positive up). The haze is one null-BSDF box, ``|x|, |y| <= extent``, from
``-GROUND_SKIRT_M`` (so the ground lies inside the medium, not on a box face) to the
top of :func:`plugins.haze_medium.slab_box`. Target panels are quads whose corners lie
on the corner rays of whole pixel blocks, so each panel covers exactly its block:
fronto-parallel at a camera-frame depth ``d`` (``inside``, ``above``; pixel rows that
would reach into the ground, or for ``above`` into the layer, are dropped from the
panel, recorded in ``derived["targets_clipped"]``) or lying on the ground (``above_down``). The probe's film is ``len(probe_depths)`` blocks of
``height`` rows by ``width`` columns; block ``i`` measures the mean radiance at
``z_i = h - probe_depths[i]`` (plugins/probe_sensor.py).
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import constants as C
from . import paths


class SceneError(ValueError):
    """Bad scene input; ``.param`` and ``.value`` name the culprit."""

    def __init__(self, message: str, param: str | None = None, value=None):
        super().__init__(message)
        self.param = param
        self.value = value


# ----------------------------------------------------------------- parameter specs
@dataclass(frozen=True)
class ParamSpec:
    """One user-facing parameter: ``type`` is float, int, rgb, choice or list."""

    name: str
    default: object
    unit: str
    type: str
    lo: float | None = None  #: smallest allowed value (per element)
    hi: float | None = None  #: largest allowed value
    lo_open: bool = False  #: True: the value must exceed ``lo``
    hi_open: bool = False
    doc: str = ""
    choices: tuple = ()

    def parse(self, raw):
        """Parse ``raw`` (text or number) into a JSON-able value, checking the range."""
        try:
            if self.type == "choice":
                value = str(raw).strip()
                if value not in self.choices:
                    raise ValueError(f"must be one of {', '.join(self.choices)}")
                return value
            if self.type == "int":
                f = float(raw)
                if not f.is_integer():
                    raise ValueError("must be an integer")
                value = int(f)
                self._check(value)
                return value
            items = _split(raw)
            values = [float(v) for v in items]
            if not values or not all(math.isfinite(v) for v in values):
                raise ValueError("must be finite numbers")
            for v in values:
                self._check(v)
            if self.type == "float":
                if len(values) != 1:
                    raise ValueError("must be one number")
                return values[0]
            if self.type == "rgb":
                if len(values) == 1:
                    values = values * 3
                if len(values) != 3:
                    raise ValueError("must be one number or three (r,g,b)")
                return values
            if self.type == "list":
                return values
        except (TypeError, ValueError) as exc:
            raise SceneError(f"parameter {self.name}={raw!r}: {exc}", self.name, raw) from exc
        raise AssertionError(self.type)

    def _check(self, v):
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            raise ValueError(f"must be {'>' if self.lo_open else '>='} {self.lo:g} {self.unit}".rstrip())
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            raise ValueError(f"must be {'<' if self.hi_open else '<='} {self.hi:g} {self.unit}".rstrip())


def _split(raw) -> list:
    if isinstance(raw, (list, tuple, np.ndarray)):
        return list(raw)
    return [s for s in str(raw).replace(";", ",").split(",") if s.strip()]


_INF = math.inf
#: Every user-facing parameter (a kind uses a subset: :data:`KINDS`).
PARAMS: dict[str, ParamSpec] = {p.name: p for p in (
    ParamSpec("h", C.LAYER_TOP_M, "m", "float", 0, _INF, lo_open=True, doc="layer top height"),
    ParamSpec("mfp", C.MEAN_FREE_PATH_M, "m", "rgb", 0, _INF, lo_open=True,
              doc="mean free path lambda = 1/sigma_t at the profile maximum (ground), per channel"),
    ParamSpec("albedo", C.ALBEDO, "", "rgb", 0, 1, doc="single-scattering albedo, per channel"),
    ParamSpec("g", C.HG_G, "", "float", -1, 1, lo_open=True, hi_open=True, doc="Henyey-Greenstein asymmetry"),
    ParamSpec("profile", C.PROFILE, "", "choice", doc="density profile",
              choices=("uniform", "exponential", "soft_top")),
    ParamSpec("scale_height", C.SCALE_HEIGHT_M, "m", "float", 0, _INF, lo_open=True,
              doc="scale height of the exponential profile"),
    ParamSpec("edge_width", C.EDGE_WIDTH_M, "m", "float", 0, _INF, lo_open=True,
              doc="width of the soft top edge"),
    ParamSpec("noise_amplitude", C.NOISE_AMPLITUDE, "", "float", 0, 1, hi_open=True,
              doc="relative amplitude of the 3-D density noise"),
    ParamSpec("noise_scale", C.NOISE_SCALE_M, "m", "float", 0, _INF, lo_open=True, doc="noise feature size"),
    ParamSpec("noise_seed", 0, "", "int", 0, 2**31 - 1, doc="seed of the noise field"),
    ParamSpec("extent", C.LATERAL_EXTENT_M, "m", "float", 0, _INF, lo_open=True,
              doc="lateral half-width of the layer and the ground"),
    ParamSpec("sun_elevation", C.SUN_ELEVATION_DEG, "deg", "float", 0, 90, lo_open=True,
              doc="sun elevation above the horizon"),
    ParamSpec("sun_azimuth", C.SUN_AZIMUTH_DEG, "deg", "float", -360, 360,
              doc="sun azimuth from +x (the view azimuth) towards +y"),
    ParamSpec("sun_irradiance", C.SUN_IRRADIANCE, "W m^-2", "float", 0, _INF,
              doc="sun irradiance on a plane normal to it"),
    ParamSpec("sky_radiance", C.SKY_RADIANCE, "W m^-2 sr^-1", "rgb", 0, _INF, doc="uniform sky radiance"),
    ParamSpec("ground_albedo", C.GROUND_ALBEDO, "", "rgb", 0, 1, doc="Lambertian ground albedo"),
    ParamSpec("target_albedo", C.TARGET_ALBEDO, "", "rgb", 0, 1, doc="Lambertian target albedo"),
    ParamSpec("target_distances", list(C.TARGET_DISTANCES_MFP), "lambda", "list", 0, _INF, lo_open=True,
              doc="camera-frame depths of the target columns, in units of the channel-mean lambda"),
    ParamSpec("target_rows", C.TARGET_ROWS, "", "int", 1, 64, doc="rows of target panels"),
    ParamSpec("target_columns", C.TARGET_COLUMNS, "", "int", 1, 64, doc="columns of ground targets"),
    ParamSpec("eye_z", None, "m", "float", doc="camera height above the ground (default per kind)"),
    ParamSpec("view_elevation", None, "deg", "float", -90, 90,
              doc="view elevation phi, positive looking up (default per kind)"),
    ParamSpec("fov", C.FOV_DEG, "deg", "float", 0, 170, lo_open=True, doc="horizontal field of view"),
    ParamSpec("width", C.WIDTH_PX, "px", "int", 1, C.MAX_FILM_PX, doc="film width"),
    ParamSpec("height", C.HEIGHT_PX, "px", "int", 1, C.MAX_FILM_PX,
              doc="film height (probe: rows per depth)"),
    ParamSpec("probe_depths", list(C.PROBE_DEPTHS_M), "m", "list", 0, _INF,
              doc="probe depths below the layer top"),
)}

_HAZE = ("h", "mfp", "albedo", "g", "profile", "scale_height", "edge_width", "noise_amplitude",
         "noise_scale", "noise_seed", "extent", "sun_elevation", "sun_azimuth", "sun_irradiance",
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


# ----------------------------------------------------------------- the resolved spec
@dataclass
class SceneSpec:
    """A validated scene: ``params`` (user-facing, JSON-able), ``xml`` (load_file args)."""

    kind: str
    params: dict
    xml: dict
    derived: dict
    targets: list = field(default_factory=list)  #: one dict per panel (see :func:`_panels`)
    mesh: str = ""  #: Wavefront OBJ text of the target panels ("" if none)

    @property
    def file(self) -> Path:
        return KINDS[self.kind].file

    @property
    def film_size(self) -> tuple[int, int]:
        return int(self.xml["width"]), int(self.xml["height"])

    def load(self, **render_overrides):
        """The ``mi.Scene`` (``render_overrides``: ``spp``, ``max_depth``, ``rr_depth``)."""
        from .mitsuba_env import mitsuba

        mi = mitsuba()
        args = {k: str(v) for k, v in self.xml.items()}
        args.update({k: str(int(v)) for k, v in render_overrides.items()})
        if not self.mesh:
            return mi.load_file(str(self.file), **args)
        with tempfile.TemporaryDirectory(prefix="hazestudy-targets-") as tmp:
            mesh_path = Path(tmp) / "targets.obj"
            mesh_path.write_text(self.mesh)
            args["targets_file"] = str(mesh_path)
            return mi.load_file(str(self.file), **args)

    def digest(self, render: dict | None = None) -> str:
        """Stable hash of everything that determines the image: the cache key."""
        blob = {
            "kind": self.kind,
            "scene_file": _sha256(self.file.read_bytes()),
            "plugins": {name: _sha256(p.read_bytes()) for name, p in _plugin_files().items()},
            "params": self.params,
            "xml": {k: v for k, v in self.xml.items() if k != "targets_file"},
            "mesh": _sha256(self.mesh.encode()),
            "render": render or {},
        }
        return _sha256(json.dumps(blob, sort_keys=True, default=str).encode())

    def metadata(self) -> dict:
        """JSON-able description for image headers."""
        return {"scene": self.kind, "params": self.params, "derived": self.derived, "targets": self.targets}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _plugin_files() -> dict[str, Path]:
    d = paths.ROOT / "plugins"
    return {p.name: p for p in sorted(d.glob("*.py"))}


# ----------------------------------------------------------------- resolve
def resolve(kind: str, overrides: dict | None = None) -> SceneSpec:
    """Validate ``overrides`` (name -> text or number) for scene ``kind``; derive XML params."""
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
        p[name] = spec.parse(overrides[name] if name in overrides else default)
    return _build(k, p)


def _fail(param, value, why):
    raise SceneError(f"parameter {param}={_fmt(value)}: {why}", param, value)


def _fmt(v):
    return ",".join(f"{x:g}" for x in v) if isinstance(v, list) else (f"{v:g}" if isinstance(v, float) else repr(v))


def _build(k: SceneKind, p: dict) -> SceneSpec:
    from plugins.haze_medium import slab_box

    h = p["h"]
    sigma_t = [1.0 / m for m in p["mfp"]]
    mfp_mean = float(np.mean(p["mfp"]))
    try:
        zmin, zmax = slab_box(0.0, h, p["extent"], p["profile"], p["edge_width"])
    except ValueError as exc:
        raise SceneError(str(exc), "h", h) from exc
    xml = {
        "sigma_t": _rgb(sigma_t), "albedo": _rgb(p["albedo"]), "g": p["g"],
        "bottom": 0.0, "top": h, "extent": p["extent"], "profile": p["profile"],
        "scale_height": p["scale_height"], "edge_width": p["edge_width"],
        "noise_amplitude": p["noise_amplitude"], "noise_scale": p["noise_scale"], "noise_seed": p["noise_seed"],
        "box_center": _vec([0.0, 0.0, 0.5 * (zmax - C.GROUND_SKIRT_M)]),
        "box_half": _vec([p["extent"], p["extent"], 0.5 * (zmax + C.GROUND_SKIRT_M)]),
        "sun_direction": _vec(-sun_vector(p["sun_elevation"], p["sun_azimuth"])),
        "sun_irradiance": p["sun_irradiance"], "sky_radiance": _rgb(p["sky_radiance"]),
        "ground_albedo": _rgb(p["ground_albedo"]),
    }
    derived = {"sigma_t": sigma_t, "mfp_mean": mfp_mean, "box_z": [-C.GROUND_SKIRT_M, zmax],
               "sun_to": sun_vector(p["sun_elevation"], p["sun_azimuth"]).tolist()}
    spec = SceneSpec(k.name, p, xml, derived)
    if k.eye == "probe":
        _probe(spec)
    else:
        _camera(spec, k, zmax)
    if k.targets:
        _targets(spec, k, zmax)
    # float32 ray restarts skip ~(1 + |p|) RAY_EPSILON_REL of medium at each box entry
    # (STUDY.md); near the top above the camera that is this fraction of a mean free path:
    reach = max(abs(h), abs(p.get("eye_z", h)))
    derived["restart_offset_mfp"] = (1.0 + reach) * C.RAY_EPSILON_REL / min(p["mfp"])
    return spec


def _rgb(v) -> str:
    return ", ".join(repr(float(x)) for x in v)


def _vec(v) -> str:
    return ", ".join(repr(float(x)) for x in v)


def sun_vector(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun (elevation above the horizon, azimuth from +x to +y)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


# ----------------------------------------------------------------- camera
@dataclass(frozen=True)
class Camera:
    """Pinhole camera as Mitsuba's ``perspective`` with ``fov_axis="x"``."""

    origin: np.ndarray
    forward: np.ndarray
    right: np.ndarray  #: image +x (columns increase)
    up: np.ndarray  #: image up (rows decrease)
    tan_x: float
    tan_y: float
    width: int
    height: int

    def direction(self, px, py) -> np.ndarray:
        """Unnormalised direction (forward component 1) through film point ``(px, py)`` [px],
        ``(0, 0)`` the top-left corner."""
        px, py = np.asarray(px, float), np.asarray(py, float)
        sx = (2.0 * px / self.width - 1.0) * self.tan_x
        sy = (1.0 - 2.0 * py / self.height) * self.tan_y
        return self.forward + sx[..., None] * self.right + sy[..., None] * self.up


def camera_of(p: dict) -> Camera:
    phi = math.radians(p["view_elevation"])
    forward = np.array([math.cos(phi), 0.0, math.sin(phi)])
    up_hint = np.array([0.0, 0.0, 1.0]) if abs(math.cos(phi)) > 1e-6 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_x = math.tan(math.radians(p["fov"]) / 2)
    return Camera(np.array([0.0, 0.0, p["eye_z"]]), forward, right, up, tan_x,
                  tan_x * p["height"] / p["width"], p["width"], p["height"])


def _camera(spec: SceneSpec, k: SceneKind, zmax: float) -> None:
    p = spec.params
    h, eye_z, phi = p["h"], p["eye_z"], p["view_elevation"]
    if not eye_z > 0:
        _fail("eye_z", eye_z, "the camera is inside the ground (z <= 0)")
    if k.eye == "inside" and eye_z > h:
        _fail("eye_z", eye_z, f"scene {k.name!r} needs the eye inside the layer (eye_z <= h = {h:g} m)")
    if k.eye == "above" and not eye_z > zmax:
        _fail("eye_z", eye_z, f"scene {k.name!r} needs the eye above the layer (eye_z > {zmax:g} m, "
              f"the top of the medium box)")
    if k.name == "inside_up" and not phi > 0:
        _fail("view_elevation", phi, "scene 'inside_up' looks up: view_elevation must be > 0 deg")
    if k.name == "above_down" and not phi < 0:
        _fail("view_elevation", phi, "scene 'above_down' looks down: view_elevation must be < 0 deg")
    cam = camera_of(p)
    spec.xml.update({
        "origin": _vec(cam.origin), "target": _vec(cam.origin + cam.forward), "up": _vec(cam.up),
        "fov": p["fov"], "width": p["width"], "height": p["height"],
    })
    spec.derived["camera"] = {"origin": cam.origin.tolist(), "forward": cam.forward.tolist(),
                              "right": cam.right.tolist(), "up": cam.up.tolist(),
                              "tan_x": cam.tan_x, "tan_y": cam.tan_y}


# ----------------------------------------------------------------- targets
def _blocks(n: int, size: int, param: str, value) -> list[tuple[int, int]]:
    """Split ``size`` pixels into ``n`` cells; the panel is the cell minus a margin."""
    out = []
    for i in range(n):
        a, b = (i * size) // n, ((i + 1) * size) // n
        m = int(round(C.TARGET_MARGIN * (b - a)))
        if b - a - 2 * m < 1:
            _fail(param, value, f"{n} target cells need a film of at least {n} px here (got {size} px)")
        out.append((a + m, b - m))
    return out


def _targets(spec: SceneSpec, k: SceneKind, zmax: float) -> None:
    p = spec.params
    cam = camera_of(p)
    mfp = spec.derived["mfp_mean"]
    if k.targets == "panels":
        depths = [d * mfp for d in p["target_distances"]]
        cols = _blocks(len(depths), p["width"], "target_distances", p["target_distances"])
    else:
        depths = [None] * p["target_columns"]
        cols = _blocks(p["target_columns"], p["width"], "target_columns", p["target_columns"])
    rows = _blocks(p["target_rows"], p["height"], "target_rows", p["target_rows"])
    # fronto-parallel panels stop above this height (ground, or layer top for "above")
    floor_z = (zmax if k.name == "above" else 0.0) + C.TARGET_LIFT_M
    panels, verts, clipped = [], [], []
    for r, (y0, y1_cell) in enumerate(rows):
        for c, (x0, x1) in enumerate(cols):
            y1 = y1_cell
            if depths[c] is not None:
                # drop whole pixel rows that would put the panel into the ground (or layer)
                while y1 > y0 and (cam.origin[2] + depths[c] * cam.direction([x0, x1], [y1, y1])[:, 2]).min() <= floor_z:
                    y1 -= 1
                if y1 < y1_cell:
                    clipped.append({"row": r, "column": c, "rows_removed": y1_cell - y1})
                if y1 == y0:
                    continue
            dirs = cam.direction([x0, x1, x1, x0], [y0, y0, y1, y1])  # corner rays, clockwise
            if depths[c] is not None:
                t = np.full(4, depths[c])
            else:
                dz = dirs[:, 2]
                if np.any(dz >= 0):
                    _fail("view_elevation", p["view_elevation"], "the ground targets must be seen from above "
                          "(every corner ray of a target must point down)")
                t = (C.TARGET_LIFT_M - cam.origin[2]) / dz
            corners = cam.origin + t[:, None] * dirs
            centre_dir = cam.direction([(x0 + x1) / 2], [(y0 + y1) / 2])[0]
            t_c = depths[c] if depths[c] is not None else (C.TARGET_LIFT_M - cam.origin[2]) / centre_dir[2]
            centre = cam.origin + t_c * centre_dir
            _check_panel(k, p, corners, zmax, c)
            panels.append({
                "row": r, "column": c, "pixels": [x0, x1, y0, y1],
                "depth_m": float(t_c), "distance_m": float(t_c * np.linalg.norm(centre_dir)),
                "distance_mfp": float(t_c * np.linalg.norm(centre_dir) / mfp),
                "elevation_deg": float(math.degrees(math.asin(centre_dir[2] / np.linalg.norm(centre_dir)))),
                "centre": centre.tolist(), "corners": corners.tolist(),
            })
            verts.append(_facing(corners, cam.origin))
    if not panels:
        param = "target_distances" if k.targets == "panels" else "target_columns"
        _fail(param, p[param], f"no target panel fits in view above z = {floor_z:g} m "
              "(look higher, raise eye_z or use smaller distances)")
    spec.targets = panels
    spec.derived["targets_clipped"] = clipped
    spec.mesh = _obj(verts)
    spec.xml["target_albedo"] = _rgb(p["target_albedo"])
    spec.xml["targets_file"] = "targets.obj"


def _check_panel(k, p, corners, zmax, c):
    param = "target_distances" if k.targets == "panels" else "target_columns"
    value = p[param]
    zlo = corners[:, 2].min()
    if k.targets == "panels" and zlo <= 0:  # cannot happen after clipping; kept as a guard
        _fail(param, value, f"target column {c} reaches below the ground (z = {zlo:.3g} m)")
    if np.abs(corners[:, :2]).max() >= p["extent"]:
        _fail(param, value, f"target column {c} lies outside the layer (|x|, |y| >= extent = {p['extent']:g} m)")


def _facing(corners: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Order the quad so its face normal (p1 - p0) x (p2 - p0) points at the eye."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    return corners if np.dot(n, eye - corners[0]) > 0 else corners[::-1].copy()


def _obj(quads: list[np.ndarray]) -> str:
    lines = ["# target panels written by hazestudy/scenes.py"]
    for q in quads:
        lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in q.tolist()]
    for i in range(len(quads)):
        a = 4 * i + 1
        lines += [f"f {a} {a + 1} {a + 2}", f"f {a} {a + 2} {a + 3}"]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------- probe
def _probe(spec: SceneSpec) -> None:
    p = spec.params
    h = p["h"]
    for d in p["probe_depths"]:
        if not 0 <= d < h:
            _fail("probe_depths", p["probe_depths"], f"depth {d:g} m must lie in [0, h = {h:g} m)")
    z = [h - d for d in p["probe_depths"]]
    n = len(z)
    spec.xml.update({"z_values": ", ".join(repr(v) for v in z), "width": p["width"], "height": n * p["height"]})
    spec.derived["probe"] = {
        "z_m": z, "depths_m": p["probe_depths"], "rows_per_depth": p["height"],
        "direct_sun": probe_direct_sun(p).tolist(),
        "direct_sun_note": "E_sun exp(-tau_sun(z)) / (4 pi), not in the image (delta light); "
                           "smooth profile (noise ignored)",
    }


def probe_direct_sun(params: dict) -> np.ndarray:
    """Direct-sun part of the mean radiance, ``E_sun exp(-tau(z)/sin(e)) / (4 pi)``, (n_depths, 3).

    ``tau(z)`` is the vertical optical depth from ``z`` to the top of the medium box
    (:func:`plugins.haze_medium.optical_depth`, smooth profile: the noise is ignored).
    """
    from plugins.haze_medium import optical_depth

    z = np.array([params["h"] - d for d in params["probe_depths"]], dtype=np.float64)
    sigma_t = [1.0 / m for m in params["mfp"]]
    tau = optical_depth(z, np.full_like(z, _INF), sigma_t, 0.0, params["h"], params["profile"],
                        params["scale_height"], params["edge_width"])
    sin_e = math.sin(math.radians(params["sun_elevation"]))
    return params["sun_irradiance"] * np.exp(-tau / sin_e) / (4.0 * math.pi)


def probe_profile(layers: dict, meta: dict) -> dict:
    """Mean radiance per depth from a probe render: ``z``, ``depth``, ``N`` (n, 3) without the
    direct sun, ``N_var`` (its variance), ``direct_sun`` (n, 3), ``N_total`` = N + direct sun."""
    probe = meta["derived"]["probe"]
    rows = int(probe["rows_per_depth"])
    img, var = np.asarray(layers[""]), np.asarray(layers["var"])
    n = len(probe["z_m"])
    w = img.shape[1]
    blocks = img.reshape(n, rows * w, 3)
    vblocks = var.reshape(n, rows * w, 3)
    N = blocks.mean(axis=1)
    N_var = vblocks.sum(axis=1) / (rows * w) ** 2
    sun = np.asarray(probe["direct_sun"])
    return {"z": np.asarray(probe["z_m"]), "depth": np.asarray(probe["depths_m"]), "N": N, "N_var": N_var,
            "direct_sun": sun, "N_total": N + sun}


def describe() -> str:
    """Human-readable table of kinds and parameters (for ``hazestudy render --list``)."""
    lines = ["scene kinds:"]
    lines += [f"  {k.name:<11} {k.description}" for k in KINDS.values()]
    lines.append("parameters (name, default, unit: doc):")
    for s in PARAMS.values():
        kinds = ",".join(k.name for k in KINDS.values() if s.name in k.params)
        default = s.default if s.default is not None else "per kind"
        lines.append(f"  {s.name:<17} {str(default):<22} {s.unit:<13} {s.doc} [{kinds}]")
    return "\n".join(lines)


__all__ = ["SceneError", "ParamSpec", "PARAMS", "SceneKind", "KINDS", "SceneSpec", "resolve", "Camera",
           "camera_of", "sun_vector", "probe_direct_sun", "probe_profile", "describe"]
