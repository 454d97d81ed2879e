"""Per-pixel view geometry for the model, from Mitsuba ray casts through the render's scene.

The model (:mod:`analysis.model`) needs, per pixel, the view elevation, the distance
to the first *real* surface, its height and diffuse albedo, and whether the ray
escapes to the sky. They come from the same scene file and camera as the reference
render (:class:`hazestudy.scenes.SceneSpec`), so model images are pixel-aligned with
renders. Rays go through pixel centres; a few sub-pixel rays flag "mixed" pixels
whose footprint straddles an edge (sky/ground, panel/ground), which calibration
should leave out. Null-BSDF surfaces (the medium box) are passed through: Mitsuba's
``aov`` integrator stops at them, so it is not used. The result is computed once per
scene and cached as ``.npz`` keyed by the scene digest.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from analysis import model
from analysis.atomic import atomic_path
from analysis.damaged import read_cached, read_npz
from analysis.model import Geometry
from plugins.haze_medium import extinction_profile

from hazestudy.infra.digests import product_code
from hazestudy.scenes import camera_of, resolve

#: Bump when the traced quantities change, so cached files are not reused.
GEOMETRY_VERSION = 2
#: Sub-pixel offsets (in pixels) of the rays that flag mixed pixels; the centre ray
#: (0.5, 0.5) gives the geometry itself.
SUBPIXEL_OFFSETS = ((0.2, 0.2), (0.8, 0.2), (0.2, 0.8), (0.8, 0.8))
#: Most null-BSDF surfaces a ray may cross before a real surface or the sky [1].
MAX_NULL_CROSSINGS = 16
#: Sub-pixel rays disagree when albedos differ by more than this [1] ...
MIXED_ALBEDO_TOL = 1e-6
#: ... or the surface normals' cosine is below this [1].
MIXED_NORMAL_COS = 0.999


def trace(scene, width: int, height: int, offsets=((0.5, 0.5),)) -> dict:
    """Cast one ray per pixel and offset through ``scene``'s first sensor.

    Returns numpy arrays of shape (len(offsets), H, W[, 3]): ``origin`` (3,, the eye), ``d``
    (unit direction), ``p`` (hit point), ``n`` (shading normal), ``albedo``
    (``bsdf.eval_diffuse_reflectance``), ``sky`` (bool, no real surface), all float64.
    """
    # ``scene`` exists, so Mitsuba is loaded with its variant set (by the application)
    import drjit as dr  # noqa: PLC0415
    import mitsuba as mi  # noqa: PLC0415

    sensor = scene.sensors()[0]
    n_px = width * height
    idx = dr.arange(mi.UInt32, n_px)
    px, py = mi.Float(idx % width), mi.Float(idx // width)
    out = {k: [] for k in ("d", "p", "n", "albedo", "sky")}
    # the eye itself: sample_ray starts rays on the near-clip plane, not at the eye
    origin = np.array(sensor.world_transform().translation(), dtype=np.float64).reshape(-1)[:3]
    for ox, oy in offsets:
        pos = mi.Point2f((px + ox) / width, (py + oy) / height)
        ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        d = mi.Vector3f(ray.d)
        hit_p, hit_n = mi.Point3f(0.0), mi.Vector3f(0.0)
        hit_albedo, found = mi.Color3f(0.0), mi.Bool(False)
        active = mi.Bool(True)
        for _ in range(MAX_NULL_CROSSINGS):
            si = scene.ray_intersect(ray, active)
            valid = active & si.is_valid()
            bsdf = si.bsdf(ray)
            null = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Null)
            real = valid & ~null
            hit_p = dr.select(real, si.p, hit_p)
            hit_n = dr.select(real, si.n, hit_n)
            hit_albedo = dr.select(real, bsdf.eval_diffuse_reflectance(si, real), hit_albedo)
            found |= real
            active = valid & null
            ray = dr.select(active, si.spawn_ray(d), ray)
            dr.eval(hit_p, hit_n, hit_albedo, found, active, ray)
            if not dr.any(active):
                break
        else:
            if dr.any(active):
                raise RuntimeError(f"rays crossed more than {MAX_NULL_CROSSINGS} null-BSDF surfaces")
        shape = (height, width)
        out["d"].append(np.array(d, dtype=np.float64).T.reshape(shape + (3,)))
        out["p"].append(np.array(hit_p, dtype=np.float64).T.reshape(shape + (3,)))
        out["n"].append(np.array(hit_n, dtype=np.float64).T.reshape(shape + (3,)))
        out["albedo"].append(np.array(hit_albedo, dtype=np.float64).T.reshape(shape + (3,)))
        out["sky"].append(~np.array(found, dtype=bool).reshape(shape))
    res = {k: np.stack(v) for k, v in out.items()}
    res["d"] /= np.linalg.norm(res["d"], axis=-1, keepdims=True)
    res["origin"] = origin
    return res


def mixed_pixels(rays: dict) -> np.ndarray:
    """(H, W) bool: the rays of one pixel (axis 0) disagree on sky, albedo or normal."""
    sky = rays["sky"]
    mixed = np.any(sky != sky[:1], axis=0)
    solid = ~np.any(sky, axis=0)
    alb = np.any(np.abs(rays["albedo"] - rays["albedo"][:1]) > MIXED_ALBEDO_TOL, axis=(0, -1))
    cos = np.min(np.sum(rays["n"] * rays["n"][:1], axis=-1), axis=0)
    return mixed | (solid & (alb | (cos < MIXED_NORMAL_COS)))


def trace_geometry(scene, *, width: int, height: int, layer_top: float, sky_radiance,
                   offsets=SUBPIXEL_OFFSETS, sun_dir=None) -> Geometry:
    """:class:`~analysis.model.Geometry` of a loaded ``mi.Scene`` (first sensor).

    ``layer_top`` [m] and ``sky_radiance`` (3,) come from the scene's parameters (the
    model cannot read them from the ray casts). The eye height is the sensor origin's z.
    The optional fields for the corrected methods come from the same trace: ``view_dir``
    (unit ``d``), ``normal`` (unit shading normal, 0 for sky) and ``sun_dir`` (3,) as given.
    """
    rays = trace(scene, width, height, ((0.5, 0.5),) + tuple(offsets))
    d, p, sky = rays["d"][0], rays["p"][0], rays["sky"][0]
    origin = rays["origin"]
    distance = np.where(sky, np.inf, np.linalg.norm(p - origin, axis=-1))
    return Geometry(
        layer_top=float(layer_top),
        eye_z=float(origin[2]),
        sin_phi=np.clip(d[..., 2], -1.0, 1.0),
        distance=distance,
        surface_z=np.where(sky, np.nan, p[..., 2]),
        albedo=np.where(sky[..., None], 0.0, rays["albedo"][0]),
        sky=sky,
        sky_radiance=np.broadcast_to(np.asarray(sky_radiance, dtype=np.float64), (3,)).copy(),
        mixed=mixed_pixels(rays) if len(offsets) else np.zeros(sky.shape, bool),
        view_dir=d,
        normal=np.where(sky[..., None], 0.0, _unit(rays["n"][0])),
        sun_dir=None if sun_dir is None else _unit(np.asarray(sun_dir, dtype=np.float64)),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def sun_direction(params: dict) -> np.ndarray:
    """(3,) unit vector toward the sun from a scene's ``sun_elevation``/``sun_azimuth`` [deg]."""
    e, a = np.radians(float(params["sun_elevation"])), np.radians(float(params.get("sun_azimuth", 0.0)))
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


_FIELDS = ("layer_top", "eye_z", "sin_phi", "distance", "surface_z", "albedo", "sky", "sky_radiance", "mixed")
#: Optional fields: saved when present, None when absent from a file.
_OPTIONAL = ("view_dir", "normal", "sun_dir")


def save_geometry(path, geometry: Geometry, digest: str = "") -> Path:
    """Write ``geometry`` to an ``.npz`` (atomically: a file that exists is complete)."""
    path = Path(path)
    arrays = {k: np.asarray(getattr(geometry, k)) for k in _FIELDS}
    arrays.update({k: np.asarray(getattr(geometry, k)) for k in _OPTIONAL if getattr(geometry, k) is not None})
    with atomic_path(path, needed=sum(a.nbytes + 128 for a in arrays.values())) as tmp:
        np.savez(tmp, digest=np.array(digest), version=np.array(GEOMETRY_VERSION), **arrays)
    return path


def load_geometry(path) -> Geometry:
    """A geometry written by :func:`save_geometry`; :class:`analysis.damaged.DamagedFileError`
    names a truncated or foreign file."""
    f = read_npz(path, "geometry cache", keys=_FIELDS)
    values = {k: f[k] for k in _FIELDS}
    values.update({k: f[k] for k in _OPTIONAL if k in f})
    for k in ("layer_top", "eye_z"):
        values[k] = float(values[k])
    return Geometry(**values)


def geometry_digest(spec, offsets=SUBPIXEL_OFFSETS) -> str:
    """Cache key: the scene digest plus what this module traces."""
    return spec.digest(render={"geometry": GEOMETRY_VERSION, "code": product_code("geometry"),
                               "offsets": [list(o) for o in offsets]})


def geometry_cache_file(spec, cache_dir, offsets=SUBPIXEL_OFFSETS) -> Path:
    """Where :func:`compute_geometry` keeps ``spec``'s geometry in ``cache_dir``."""
    return Path(cache_dir) / f"geometry-{geometry_digest(spec, offsets)}.npz"


def compute_geometry(spec, cache_dir=None, offsets=SUBPIXEL_OFFSETS, stream=None) -> Geometry:
    """Geometry of a :class:`hazestudy.scenes.SceneSpec` (the render's scene and camera).

    With ``cache_dir``, reuses ``geometry-<digest>.npz`` there or writes it; a damaged
    entry is reported in one line on ``stream``, removed and recomputed.
    """
    path = None
    if cache_dir is not None:
        path = geometry_cache_file(spec, cache_dir, offsets)
        cached = read_cached(path, "geometry cache", load_geometry, stream)
        if cached is not None:
            return cached
    width, height = spec.film_size
    p = spec.params
    geometry = trace_geometry(spec.load(), width=width, height=height, layer_top=p["h"],
                              sky_radiance=p["sky_radiance"], offsets=offsets,
                              sun_dir=sun_direction(p) if "sun_elevation" in p else None)
    if path is not None:
        save_geometry(path, geometry, digest=path.stem)
    return geometry


def float32_trace(kind: str, px: int):
    """(spec, float32 Geometry) of a Mitsuba trace of scene ``kind`` at ``px`` x ``px``
    (centre rays, not cached): the shaders' input."""
    spec = resolve(kind, {"width": str(px), "height": str(px)})
    g = compute_geometry(spec, cache_dir=None, offsets=())
    f32 = {k: (np.asarray(v, np.float32) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v)
           for k, v in vars(g).items()}
    f32.update(layer_top=np.float32(g.layer_top), eye_z=np.float32(g.eye_z))
    return spec, type(g)(**f32)


#: A ray whose in-haze path the medium box cuts short while its optical depth inside the
#: box is below this is seen differently by the render (sky beyond the box side) and by
#: the plane-parallel model and solver (haze): such pixels are left out and counted [1].
BOX_CLIP_TAU = 30.0


def pixel_directions(params: dict, shape: tuple) -> np.ndarray:
    """(H, W, 3) unit view directions through the pixel centres of the scene's camera
    (:func:`hazestudy.scenes.camera_of`, Mitsuba's perspective map)."""
    h, w = shape
    px, py = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = camera_of(params).direction(px, py)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def box_clipped(spec, geom) -> np.ndarray:
    """(H, W) bool: the render's finite medium box (``|x|, |y| <= extent``) cuts the ray's
    in-haze path after less than :data:`BOX_CLIP_TAU` optical depths (at the layer's
    thinnest extinction), so render and plane-parallel model disagree on what it sees."""
    p = spec.params
    d = pixel_directions(p, geom.sin_phi.shape)
    t0, t1, entered = model.haze_interval(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    with np.errstate(divide="ignore"):
        t_side = np.minimum(p["extent"] / np.abs(d[..., 0]), p["extent"] / np.abs(d[..., 1]))
    sigma_min = float(np.min(extinction_profile(np.asarray(p["h"]), 1.0 / np.max(p["mfp"]), 0.0, p["h"], p["profile"],
                                                p["scale_height"], p["edge_width"])))
    inside = np.clip(np.minimum(t1, t_side) - t0, 0.0, None)
    return entered & (t1 > t_side) & (inside * sigma_min < BOX_CLIP_TAU)


def with_box_cut(spec, geom: Geometry, path_traced: bool) -> tuple[Geometry, int]:
    """(``geom`` with the pixels a path-traced render's finite medium box cuts short
    (:func:`box_clipped`) joined to its ``mixed`` pixels, which every comparison and fit
    leaves out; the discrete-ordinates slab is laterally infinite, as the model's, so its
    geometry is unchanged; the number of pixels cut). The study's geometry stage and
    ``hazestudy calibrate`` both use it, so they fit the same pixels."""
    if not path_traced:
        return geom, 0
    cut = box_clipped(spec, geom)
    mixed = cut if geom.mixed is None else (np.asarray(geom.mixed, bool) | cut)
    return replace(geom, mixed=mixed), int(np.count_nonzero(cut))
