"""Per-pixel geometry from Mitsuba ray casts (analysis/geometry.py).

Checked against analytic ray-plane intersections (independent of Mitsuba) on a small
scene of our own, and against the scene layer's own camera model on a project scene.
"""

from __future__ import annotations

import numpy as np
import pytest

from hazestudy.engines import geometry as G
from analysis import model as M

EYE_Z = 10.0
TARGET_Z = 2.0
GROUND_ALBEDO = 0.3
TARGET_ALBEDO = 0.6
W, H = 9, 7  # odd: the middle column's centre ray meets the target edge x = 0


def own_scene(mi):
    """Camera looking straight down at a ground and a half-plane target (x >= 0),
    through a null-BSDF box as the haze box would be (z from -1 to 5)."""
    T = mi.ScalarTransform4f
    diffuse = lambda a: {"type": "diffuse", "reflectance": {"type": "rgb", "value": [a, a, a]}}  # noqa: E731
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 50, "fov_axis": "x",
                   "to_world": T().look_at(origin=[0, 0, EYE_Z], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"}}},
        "ground": {"type": "rectangle", "to_world": T().scale([50, 50, 1]), "bsdf": diffuse(GROUND_ALBEDO)},
        "target": {"type": "rectangle", "to_world": T().translate([25, 0, TARGET_Z]) @ T().scale([25, 50, 1]),
                   "bsdf": diffuse(TARGET_ALBEDO)},
        "box": {"type": "cube", "to_world": T().translate([0, 0, 2]) @ T().scale([60, 60, 3]), "bsdf": {"type": "null"}},
        "sky": {"type": "constant"},
    })


@pytest.fixture(scope="module")
def own(mi):
    scene = own_scene(mi)
    offsets = ((0.5, 0.5),) + G.SUBPIXEL_OFFSETS
    rays = G.trace(scene, W, H, offsets)
    geom = G.trace_geometry(scene, width=W, height=H, layer_top=4.0, sky_radiance=[0.1, 0.2, 0.3])
    return rays, geom


def plane_x(o, d, z):
    """x where rays (o, d) meet the plane at height z."""
    return o[0] + d[..., 0] * (z - o[2]) / d[..., 2]


def test_own_scene_passes_null_box_and_hits_the_right_surface(own):
    rays, g = own
    assert g.eye_z == pytest.approx(EYE_Z, abs=1e-6)
    assert not g.sky.any()
    x_target = plane_x(rays["origin"], rays["d"][0], TARGET_Z)
    on_target = x_target > 0
    clear = np.abs(x_target) > 1e-3  # the middle column's centre ray grazes the edge
    assert clear.sum() >= (W - 1) * H
    z_expected = np.where(on_target, TARGET_Z, 0.0)
    np.testing.assert_allclose(g.surface_z[clear], z_expected[clear], atol=1e-4)  # never the box top (z = 5)
    albedo = np.where(on_target, TARGET_ALBEDO, GROUND_ALBEDO)[..., None]
    np.testing.assert_allclose(g.albedo[clear], np.broadcast_to(albedo, g.albedo.shape)[clear], rtol=1e-6)
    # distance along the ray from the eye to that plane (the box crossing shifts rays by
    # Mitsuba's ~(1 + |p|) 1e-4 restart offset, no more)
    np.testing.assert_allclose(g.distance[clear], ((EYE_Z - z_expected) / -g.sin_phi)[clear], rtol=1e-4)
    np.testing.assert_array_equal(g.sky_radiance, [0.1, 0.2, 0.3])


def test_own_scene_mixed_pixels_are_those_straddling_the_edge(own):
    rays, g = own
    x = plane_x(rays["origin"], rays["d"], TARGET_Z)  # (rays, H, W)
    straddle = np.any(x > 0, axis=0) & np.any(x < 0, axis=0)
    assert straddle.any() and not straddle.all()
    np.testing.assert_array_equal(g.mixed, straddle)


def test_project_scene_matches_camera_model_and_caches(tmp_path, monkeypatch):
    from hazestudy.scenes import camera_of, resolve

    spec = resolve("inside", {"width": "12", "height": "8"})
    g = G.compute_geometry(spec, cache_dir=tmp_path)
    p = spec.params
    cam = camera_of(p)
    x, y = np.meshgrid(np.arange(12) + 0.5, np.arange(8) + 0.5)
    d = cam.direction(x, y)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    np.testing.assert_allclose(g.sin_phi, d[..., 2], atol=1e-6)
    assert g.eye_z == pytest.approx(p["eye_z"], abs=1e-5) and g.layer_top == p["h"]
    solid = ~g.sky
    assert solid.any() and g.sky.any()
    # every real hit is the ground or a panel (never the null medium box) ...
    ground = solid & (np.abs(g.surface_z) < 1e-3)
    np.testing.assert_allclose(g.albedo[ground], np.broadcast_to(p["ground_albedo"], g.albedo[ground].shape))
    np.testing.assert_allclose(g.albedo[solid & ~ground],
                               np.broadcast_to(p["target_albedo"], g.albedo[solid & ~ground].shape))
    np.testing.assert_allclose(g.distance[ground], p["eye_z"] / -g.sin_phi[ground], rtol=1e-3)
    assert np.all(np.isinf(g.distance[g.sky])) and np.all(np.isnan(g.surface_z[g.sky]))
    # ... and the model evaluates on it
    out = M.radiance(g, M.physical_params(p), "exact")
    assert out.shape == (8, 12, 3) and np.all(np.isfinite(out))
    # the second call reads the cache without tracing
    files = list(tmp_path.glob("geometry-*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(G, "trace_geometry", lambda *a, **k: pytest.fail("traced again"))
    again = G.compute_geometry(spec, cache_dir=tmp_path)
    for name in ("sin_phi", "distance", "surface_z", "albedo", "sky", "sky_radiance", "mixed"):
        np.testing.assert_array_equal(getattr(again, name), getattr(g, name))
    assert (again.eye_z, again.layer_top) == (g.eye_z, g.layer_top)
