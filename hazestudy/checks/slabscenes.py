"""Small validation scenes around the ``hazeslab`` medium (dicts for ``mi.load_dict``).

Used by the renderer's physical validation (``tests/test_validation.py``) and by
``hazestudy bench medium``. Pure builders: every function returns a scene dict; the
only Mitsuba objects made here are transforms and the grid volume (the C++ grid medium
is :mod:`hazestudy.checks.grid3d`'s). The study's own
scenes live in ``scenes/*.xml``; these are deliberately minimal so that
each has an independent analytic or adding-doubling reference.
"""

from __future__ import annotations

import contextlib

import numpy as np

from analysis import constants as C
from analysis.passes import mean_and_variance
from hazestudy.infra.floatmode import worker_float_mode
from hazestudy.infra.mitsuba_env import drjit, mitsuba
from plugins.haze_medium import extinction_field, slab_box

from .grid3d import Grid, heterogeneous_dict


def integrator(rr_depth: int = C.RR_DEPTH, max_depth: int = C.MAX_DEPTH) -> dict:
    """volpath with a large Russian-roulette depth (the default 5 is biased, docs/PHYSICS.md)."""
    return {"type": "volpath", "max_depth": int(max_depth), "rr_depth": int(rr_depth)}


def haze_medium(sigma_t, albedo, g=0.0, **slab) -> dict:
    """A ``hazeslab`` medium dict; ``slab`` takes the plugin's other properties."""
    mi = mitsuba()
    med = {"type": "hazeslab", "sigma_t": mi.ScalarColor3f(*np.broadcast_to(sigma_t, 3).tolist()),
           "albedo": mi.ScalarColor3f(*np.broadcast_to(albedo, 3).tolist())}
    med.update(slab)
    med["phase"] = {"type": "hg", "g": float(g)} if g else {"type": "isotropic"}
    return med


def medium_box(medium: dict, bottom, top, extent, profile="uniform", edge_width=C.EDGE_WIDTH_M) -> dict:
    """Null-BSDF ``cube`` holding ``medium`` as interior, sized by :func:`slab_box`."""
    mi = mitsuba()
    zmin, zmax = slab_box(bottom, top, extent, profile, edge_width)
    to_world = mi.ScalarTransform4f().translate([0.0, 0.0, 0.5 * (zmin + zmax)]).scale(
        [extent, extent, 0.5 * (zmax - zmin)])
    return {"type": "cube", "to_world": to_world, "bsdf": {"type": "null"}, "interior": medium}


def _meter(name, z, half_size, facing_up: bool, spp: int, medium=None) -> dict:
    """An irradiance meter on a horizontal rectangle at height z (null BSDF: transparent)."""
    mi = mitsuba()
    # The rectangle's normal is +z; flip it for a meter that looks down.
    t = mi.ScalarTransform4f().translate([0.0, 0.0, z]).scale([half_size, half_size, 1.0])
    if not facing_up:
        t = t @ mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], 180.0)
    # Mitsuba 3.9's dict parser merges identical sub-trees, which attaches one meter to two
    # shapes; a distinct sampler seed (overridden by mi.render(seed=...)) keeps them apart.
    sensor = {"type": "irradiancemeter",
              "sampler": {"type": "independent", "sample_count": int(spp), "seed": sum(map(ord, name))},
              "film": {"type": "hdrfilm", "width": 1, "height": 1, "rfilter": {"type": "box"},
                       "pixel_format": "rgb", "component_format": "float32"}}
    if medium is not None:
        sensor["medium"] = medium
    return {"type": "rectangle", "to_world": t, "bsdf": {"type": "null"}, f"{name}_sensor": sensor}


def slab_rt_scene(optical_thickness, albedo, g, spp, thickness=1.0, extent=20.0, meter_half_size=0.5,
                  meter_gap=1e-2, rr_depth=C.RR_DEPTH) -> dict:
    """A free homogeneous slab ``0 <= z <= thickness`` under a normal collimated sun.

    Sensor 0 (above, looking down) measures the reflected irradiance, sensor 1 (below,
    looking up) the diffusely transmitted irradiance; with unit sun irradiance they are
    R and T minus the unscattered ``exp(-b)`` (meters never see a delta sun).
    """
    sigma = optical_thickness / thickness
    med = haze_medium(sigma, albedo, g, bottom=0.0, top=float(thickness), extent=float(extent),
                      profile="uniform")
    return {
        "type": "scene",
        "integrator": integrator(rr_depth),
        "sun": {"type": "directional", "direction": [0.0, 0.0, -1.0], "irradiance": {"type": "rgb", "value": 1.0}},
        "slab": medium_box(med, 0.0, thickness, extent),
        "meter_up": _meter("up", thickness + meter_gap, meter_half_size, facing_up=False, spp=spp),
        "meter_down": _meter("down", -meter_gap, meter_half_size, facing_up=True, spp=spp),
    }


def transmission_scene(medium: dict, bottom, top, extent, view_zenith_deg, spp, film_px=8, origin=(0.0, 0.0),
                       profile="uniform", edge_width=C.EDGE_WIDTH_M, looking_up=False, rr_depth=C.RR_DEPTH) -> dict:
    """Orthographic camera above the slab looking down through it at a unit emitter
    (``looking_up``: camera below, emitter above).

    All camera rays are parallel (zenith angle ``view_zenith_deg``) and cross the same
    vertical column, so with albedo 0 every pixel's expectation is
    ``exp(-tau_vertical / cos(zenith))``. ``origin`` (x, y) shifts the whole set-up
    (to expose the float32 ray-restart offset far from the scene origin).
    """
    mi = mitsuba()
    zmin, zmax = slab_box(bottom, top, extent, profile, edge_width)
    ox, oy = origin
    th = np.radians(view_zenith_deg)
    d = np.array([np.sin(th), 0.0, np.cos(th) if looking_up else -np.cos(th)])
    centre = np.array([ox, oy, 0.5 * (zmin + zmax)])
    eye = centre - d * (0.5 * (zmax - zmin) / np.cos(th) + 1.0)
    up = [0.0, 1.0, 0.0]
    cam = {"type": "orthographic", "to_world": mi.ScalarTransform4f().look_at(eye.tolist(), (eye + d).tolist(), up)
           @ mi.ScalarTransform4f().scale([0.05, 0.05, 1.0]),
           "sampler": {"type": "independent", "sample_count": int(spp)},
           "film": {"type": "hdrfilm", "width": film_px, "height": film_px, "rfilter": {"type": "box"},
                    "pixel_format": "rgb", "component_format": "float32"}}
    lamp_size = (zmax - zmin) * np.tan(th) + 2.0 + 2.0 * (zmax - zmin)
    lamp = {"type": "rectangle", "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}},
            "to_world": mi.ScalarTransform4f().translate([ox, oy, zmax + 0.5 if looking_up else zmin - 0.5])
            @ mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], 180.0 if looking_up else 0.0)
            @ mi.ScalarTransform4f().scale([lamp_size, lamp_size, 1.0])}
    # The lateral extent of the box is measured from the scene origin (plugin property).
    return {"type": "scene", "integrator": integrator(rr_depth), "sensor": cam, "lamp": lamp,
            "slab": medium_box(medium, bottom, top, extent, profile, edge_width)}


def grid_medium(sigma_t, albedo, g, bottom, top, extent, profile, nz, nxy=2, **field) -> tuple[dict, dict]:
    """Mitsuba's ``heterogeneous`` medium on a ``gridvolume`` sampled from :func:`extinction_field`.

    Returns ``(medium dict, box kwargs)``; the grid spans the same box as the plugin,
    with ``nz`` cell centres in z (trilinear interpolation between them). ``sigma_t`` is
    a scalar (the grid is one channel; :func:`hazestudy.checks.grid3d.heterogeneous_dict`).
    """
    edge_width = field.get("edge_width", C.EDGE_WIDTH_M)
    zmin, zmax = slab_box(bottom, top, extent, profile, edge_width)
    # gridvolume samples at cell centres of a unit cube mapped onto the box.
    zc = zmin + (np.arange(nz) + 0.5) / nz * (zmax - zmin)
    xc = -extent + (np.arange(nxy) + 0.5) / nxy * 2 * extent
    zz, yy, xx = np.meshgrid(zc, xc, xc, indexing="ij")
    dens = extinction_field(xx, yy, zz, float(sigma_t), bottom, top, extent, profile, **field)
    grid = Grid(dens.astype(np.float32), (-extent, -extent, zmin), (2 * extent, 2 * extent, zmax - zmin))
    return heterogeneous_dict(grid, albedo, g), {"bottom": bottom, "top": top, "extent": extent, "profile": profile,
                                                 "edge_width": edge_width}


def sensor_index(scene, sensor_id: str) -> int:
    """Index of the sensor called ``sensor_id`` in ``scene.sensors()``."""
    ids = [s.id() for s in scene.sensors()]
    if sensor_id not in ids:
        raise KeyError(f"no sensor {sensor_id!r} in the scene (have {ids})")
    return ids.index(sensor_id)


def measure_slab_rt(optical_thickness, albedo, g, spp, seeds, **scene_kw) -> dict:
    """Total R and T of a free slab (normal sun), one estimate per seed, float64.

    T includes the unscattered part ``exp(-b)`` added analytically. Returns
    ``{"R": array, "T": array, "seeds": list}``; seeds of the transmitted meter are
    offset by ``len(seeds)`` so no two renders share a seed.
    """
    mi = mitsuba()
    scene = mi.load_dict(slab_rt_scene(optical_thickness, albedo, g, spp, **scene_kw))
    up, down = sensor_index(scene, "up_sensor"), sensor_index(scene, "down_sensor")
    seeds = [int(s) for s in seeds]
    with dr_threads(METER_THREADS), worker_float_mode():
        r = [float(np.asarray(mi.render(scene, sensor=up, seed=s, spp=spp)).ravel()[0]) for s in seeds]
        t = [float(np.asarray(mi.render(scene, sensor=down, seed=s + len(seeds), spp=spp)).ravel()[0])
             for s in seeds]
    return {"R": np.array(r), "T": np.array(t) + np.exp(-optical_thickness), "seeds": seeds}


#: Dr.Jit threads of the irradiance-meter renders of :func:`measure_slab_rt`. A meter's
#: film is one pixel, so every sample of a render is added (float32) into the same value;
#: with several threads the order of those additions follows the thread scheduling and
#: changes the last bits from run to run (docs/PHYSICS.md, "Thread count and the bits").
#: One thread adds them in lane order: the same bits in any process.
METER_THREADS = 1


@contextlib.contextmanager
def dr_threads(n: int):
    """Run the block with ``n`` Dr.Jit threads, then restore the process's thread count."""
    dr = drjit()
    before = dr.thread_count()
    dr.set_thread_count(int(n))
    try:
        yield
    finally:
        dr.set_thread_count(before)


def haze_view_scene(medium: dict, box: dict, spp, width=16, height=16, eye=(0.0, 0.0, 14.0), target=(0.0, 30.0, 0.0),
                    fov_deg=C.FOV_DEG, sun_elevation_deg=C.SUN_ELEVATION_DEG, ground_albedo=C.GROUND_ALBEDO,
                    sky_radiance=C.SKY_RADIANCE, rr_depth=C.RR_DEPTH) -> dict:
    """A camera viewing a Lambertian ground through the layer, sun + uniform sky.

    ``box`` are :func:`medium_box`'s keyword arguments. The ground lies 1 cm below the box
    bottom so the two surfaces never coincide.
    """
    mi = mitsuba()
    el = np.radians(sun_elevation_deg)
    ext = box["extent"]
    zmin, zmax = slab_box(box["bottom"], box["top"], ext, box.get("profile", "uniform"),
                          box.get("edge_width", C.EDGE_WIDTH_M))
    inside = zmin < eye[2] < zmax and abs(eye[0]) < ext and abs(eye[1]) < ext
    extra = {}
    if inside:  # a sensor inside a medium needs it attached (docs/PHYSICS.md)
        extra["haze_medium"] = medium
        medium = {"type": "ref", "id": "haze_medium"}
    scene = {
        "type": "scene",
        "integrator": integrator(rr_depth),
        "sensor": {"type": "perspective", "fov": float(fov_deg),
                   "to_world": mi.ScalarTransform4f().look_at(list(eye), list(target), [0.0, 0.0, 1.0]),
                   "sampler": {"type": "independent", "sample_count": int(spp)},
                   "film": {"type": "hdrfilm", "width": int(width), "height": int(height), "rfilter": {"type": "box"},
                            "pixel_format": "rgb", "component_format": "float32"}},
        "sun": {"type": "directional", "direction": [-np.cos(el), 0.0, -np.sin(el)],
                "irradiance": {"type": "rgb", "value": C.SUN_IRRADIANCE}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": float(sky_radiance)}},
        "ground": {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": float(ground_albedo)}},
                   "to_world": mi.ScalarTransform4f().translate([0.0, 0.0, box["bottom"] - 0.01]).scale([ext, ext, 1.0])},
        "slab": medium_box(medium, **box),
    }
    if inside:
        scene["sensor"]["medium"] = {"type": "ref", "id": "haze_medium"}
    scene.update(extra)
    return scene


def render_passes(scene, passes, spp, base_seed=C.BASE_SEED) -> dict:
    """K independent renders -> per-pixel mean, variance of the mean (float64), seeds, times."""
    import time

    mi = mitsuba()
    imgs, times, seeds = [], [], [int(base_seed) + k for k in range(passes)]
    for s in seeds:
        t0 = time.perf_counter()
        with worker_float_mode():
            img = np.asarray(mi.render(scene, seed=s, spp=int(spp)), dtype=np.float64)
        times.append(time.perf_counter() - t0)
        imgs.append(img)
    mean, var = mean_and_variance(np.stack(imgs))
    return {"mean": mean, "var": var, "seeds": seeds, "times": times}
