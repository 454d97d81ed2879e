"""Scene layer: validation, derived parameters, pixel-exact target panels, digests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hazestudy import cli, scenes
from hazestudy.infra import paths
from analysis import constants as C

#: One shared tolerance for deterministic maths.
TOL = 1e-9


# ----------------------------------------------------------------- every kind resolves
@pytest.mark.parametrize("kind", list(scenes.KINDS))
def test_defaults_resolve_and_load(kind):
    spec = scenes.resolve(kind, {})
    assert spec.kind == kind and spec.file.is_file()
    assert set(spec.params) == set(scenes.KINDS[kind].params)
    scene = spec.load(spp=1)
    assert len(scene.sensors()) == 1
    w, h = spec.film_size
    assert tuple(scene.sensors()[0].film().size()) == (w, h)


def test_derived_parameters():
    spec = scenes.resolve("inside", {"mfp": "5,10,20", "h": 50, "sun_elevation": 30, "sun_azimuth": 90})
    np.testing.assert_allclose(spec.derived["sigma_t"], [0.2, 0.1, 0.05], rtol=TOL)
    assert spec.params["mfp"] == [5.0, 10.0, 20.0]
    sun_to = np.array(spec.derived["sun_to"])
    assert abs(np.linalg.norm(sun_to) - 1) < TOL
    assert abs(math.degrees(math.asin(sun_to[2])) - 30) < 1e-7
    assert abs(sun_to[0]) < 1e-12 and sun_to[1] > 0  # azimuth 90: towards +y
    zlo, zhi = spec.derived["box_z"]
    assert zlo == -C.GROUND_SKIRT_M and zhi == 50.0
    # scalar albedo broadcasts to rgb
    assert scenes.resolve("inside", {"albedo": "0.9"}).params["albedo"] == [0.9] * 3


def test_target_distances_in_mean_free_paths():
    spec = scenes.resolve("inside", {"mfp": 4, "target_distances": "0.5,1,2"})
    depths = sorted({t["depth_m"] for t in spec.targets})
    np.testing.assert_allclose(depths, [2.0, 4.0, 8.0], rtol=TOL)
    for t in spec.targets:
        assert t["distance_m"] >= t["depth_m"]  # off-axis rays are longer than the depth


# ----------------------------------------------------------------- bad input
BAD = [
    ("nosuchscene", {}, "scene"),
    ("inside", {"nosuchparam": "1"}, "nosuchparam"),
    ("inside", {"probe_depths": "1"}, "probe_depths"),  # known, but not used by this kind
    ("inside", {"h": "-10"}, "h"),
    ("inside", {"mfp": "-1"}, "mfp"),
    ("inside", {"mfp": "1,2"}, "mfp"),
    ("inside", {"scale_height": "0"}, "scale_height"),
    ("inside", {"extent": "-5"}, "extent"),
    ("inside", {"albedo": "1.5"}, "albedo"),
    ("inside", {"albedo": "0.5,-0.1,0.5"}, "albedo"),
    ("inside", {"ground_albedo": "2"}, "ground_albedo"),
    ("inside", {"g": "1"}, "g"),
    ("inside", {"profile": "cubic"}, "profile"),
    ("inside", {"width": "0"}, "width"),
    ("inside", {"width": "3.5"}, "width"),
    ("inside", {"fov": "abc"}, "fov"),
    ("inside", {"fov": "nan"}, "fov"),
    ("inside", {"eye_z": "0"}, "eye_z"),  # in the ground
    ("inside", {"eye_z": "-3"}, "eye_z"),
    ("inside", {"eye_z": "150"}, "eye_z"),  # above the layer top (h = 100)
    ("inside_up", {"eye_z": "101"}, "eye_z"),
    ("inside_up", {"view_elevation": "-10"}, "view_elevation"),
    ("above", {"eye_z": "50"}, "eye_z"),  # below the top
    ("above_down", {"eye_z": "100"}, "eye_z"),  # exactly at the top: not above
    ("above_down", {"view_elevation": "10"}, "view_elevation"),
    ("above_down", {"view_elevation": "-5"}, "view_elevation"),  # upper corners see the sky
    ("above", {"eye_z": "105", "view_elevation": "-60", "target_distances": "2,4"},
     "target_distances"),  # every panel inside the layer
    ("inside", {"eye_z": "1", "view_elevation": "-60"}, "target_distances"),  # every panel in the ground
    ("inside", {"width": "3"}, "target_distances"),  # 4 columns do not fit in 3 px
    ("probe", {"probe_depths": "5,100"}, "probe_depths"),  # depth h is the ground
    ("probe", {"probe_depths": "-1"}, "probe_depths"),
]


def _must_not_render(*args, **kwargs):
    raise AssertionError("bad input reached the renderer")


@pytest.mark.parametrize("kind, overrides, param", BAD)
def test_bad_input_names_the_parameter(kind, overrides, param):
    with pytest.raises(scenes.SceneError) as info:
        scenes.resolve(kind, overrides)
    assert info.value.param == param
    assert param in str(info.value)


@pytest.mark.parametrize("kind, overrides, param", BAD)
def test_bad_input_exit_code_2(kind, overrides, param, capsys, monkeypatch):
    monkeypatch.setattr("hazestudy.commands.render.render", _must_not_render)
    argv = ["render", kind] + [a for n, v in overrides.items() for a in ("--set", f"{n}={v}")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "error" in err and param in err and "Traceback" not in err


@pytest.mark.parametrize("argv", [
    ["render", "inside", "--set", "h"],  # no '='
    ["render", "inside", "--passes", "1"],
    ["render", "inside", "--spp", "0"],
    ["render", "inside", "--seed", "-1"],
    ["render"],
])
def test_bad_render_settings_exit_code_2(argv, capsys, monkeypatch):
    monkeypatch.setattr("hazestudy.commands.render.render", _must_not_render)
    assert cli.main(argv) == 2
    assert "error" in capsys.readouterr().err


def test_edge_cases_accepted():
    """The study's stability cases must resolve (eye at the top, albedo 0 and 1, phi = 90)."""
    scenes.resolve("inside_up", {"eye_z": 100})
    scenes.resolve("inside_up", {"view_elevation": 90})
    scenes.resolve("inside", {"albedo": 0.0})
    scenes.resolve("inside", {"albedo": 1.0})
    scenes.resolve("inside", {"h": 1000, "mfp": 1, "eye_z": 990})
    scenes.resolve("inside", {"sun_elevation": 1})


# ----------------------------------------------------------------- targets cover whole pixel blocks
def _first_hits(spec):
    """Per pixel centre: 1 = target panel, 2 = other opaque surface, 0 = nothing (null boxes skipped)."""
    from hazestudy.infra.mitsuba_env import mitsuba

    mi = mitsuba()
    scene = spec.load(spp=1)
    w, h = spec.film_size
    xs, ys = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.0, mi.Point2f(xs.ravel(), ys.ravel()), mi.Point2f(0.5, 0.5))
    shapes = {s.id(): mi.ShapePtr(s) for s in scene.shapes()}
    hit = np.zeros(w * h, dtype=int)
    alive = np.ones(w * h, dtype=bool)
    for _ in range(4):  # cross at most a few null-BSDF box faces
        si = scene.ray_intersect(ray)
        valid = np.array(si.is_valid())
        is_target = np.array(si.shape == shapes["targets"])
        is_box = np.array(si.shape == shapes["haze_box"])
        hit[alive & valid & is_target] = 1
        hit[alive & valid & ~is_target & ~is_box] = 2
        alive &= valid & is_box
        ray = si.spawn_ray(ray.d)
    return hit.reshape(h, w)


@pytest.mark.parametrize("kind, overrides", [
    ("inside", {}),
    ("inside", {"view_elevation": 12, "width": 30, "height": 20, "fov": 45}),
    ("above", {"target_rows": 3}),
    ("above_down", {}),
    ("above_down", {"view_elevation": -60, "target_columns": 2}),
])
def test_targets_cover_exactly_their_pixel_blocks(kind, overrides):
    spec = scenes.resolve(kind, {"width": 24, "height": 16, **overrides})
    expected = np.zeros(spec.film_size[::-1], dtype=bool)
    for t in spec.targets:
        x0, x1, y0, y1 = t["pixels"]
        assert x1 > x0 and y1 > y0
        expected[y0:y1, x0:x1] = True
    hits = _first_hits(spec)
    assert np.array_equal(hits == 1, expected)


@pytest.mark.parametrize("kind, distances, floor", [("inside", "1,8", 0.0), ("above", "1,12", C.LAYER_TOP_M)])
def test_panels_clipped_above_ground_or_layer(kind, distances, floor):
    spec = scenes.resolve(kind, {"target_distances": distances, "width": 16, "height": 16})
    assert spec.derived["targets_clipped"]  # the far lower panel was cut
    for t in spec.targets:
        assert np.array(t["corners"])[:, 2].min() > floor
    hits = _first_hits(spec)
    for t in spec.targets:
        x0, x1, y0, y1 = t["pixels"]
        assert np.all(hits[y0:y1, x0:x1] == 1)


@pytest.mark.parametrize("kind", ["inside", "above", "above_down"])
def test_no_target_rows_is_the_same_view_without_panels(kind):
    """``target_rows = 0``: no panel, no pixel meets one, the camera is unchanged and the
    digest tells it from the view with panels."""
    bare = scenes.resolve(kind, {"width": 16, "height": 12, "target_rows": 0})
    full = scenes.resolve(kind, {"width": 16, "height": 12})
    assert bare.targets == [] and full.targets
    assert {k: v for k, v in bare.xml.items()} == {k: v for k, v in full.xml.items()}  # same camera, same layer
    assert not np.any(_first_hits(bare) == 1)
    assert np.any(_first_hits(full) == 1)
    assert bare.digest() != full.digest()


def test_inside_without_panels_renders_as_the_bare_scene():
    """The panel-free ``inside`` view renders, seed for seed, as ``inside_up`` turned to the
    same view (the same scene file but for the target shape): the empty mesh changes nothing."""
    from hazestudy.infra.mitsuba_env import mitsuba
    mi = mitsuba()
    size = {"width": 6, "height": 4}
    bare = scenes.resolve("inside", {**size, "target_rows": 0, "view_elevation": 10})
    up = scenes.resolve("inside_up", {**size, "view_elevation": 10})
    imgs = [np.asarray(mi.render(s.load("haze", spp=4), seed=7, spp=4)) for s in (bare, up)]
    assert np.all(np.isfinite(imgs[0])) and imgs[0].max() > 0
    np.testing.assert_array_equal(imgs[0], imgs[1])


def test_ground_targets_lie_on_the_ground():
    spec = scenes.resolve("above_down", {"view_elevation": -70})
    for t in spec.targets:
        np.testing.assert_allclose(np.array(t["corners"])[:, 2], C.TARGET_LIFT_M, atol=1e-9)


# ----------------------------------------------------------------- probe helpers
def test_probe_direct_sun_uniform_is_beer_lambert():
    p = scenes.resolve("probe", {"mfp": "5,10,20", "h": 40, "probe_depths": "1,10,30",
                                 "sun_elevation": 30, "sun_irradiance": 2}).params
    got = scenes.probe_direct_sun(p)
    depth = np.array([1.0, 10.0, 30.0])[:, None]
    mfp = np.array([5.0, 10.0, 20.0])[None, :]
    want = 2.0 * np.exp(-depth / mfp / math.sin(math.radians(30))) / (4 * math.pi)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_probe_film_layout():
    spec = scenes.resolve("probe", {"width": 5, "height": 3, "probe_depths": "1,2"})
    assert spec.film_size == (5, 6)
    np.testing.assert_allclose(spec.derived["probe"]["z_m"], [99.0, 98.0])


# ----------------------------------------------------------------- digest
def test_digest_stable_and_sensitive():
    a = scenes.resolve("inside", {"albedo": "0.9"})
    b = scenes.resolve("inside", {"albedo": 0.9})
    assert a.digest({"spp": 4}) == b.digest({"spp": 4})
    assert a.digest({"spp": 4}) != a.digest({"spp": 8})
    assert a.digest() != scenes.resolve("inside", {"albedo": "0.91"}).digest()
    assert a.digest() != scenes.resolve("inside", {"target_albedo": "0.4"}).digest()


# ------------------------------------------------------------------ scene files


def test_a_scene_file_resolves_like_its_kind(tmp_path):
    by_file = scenes.resolve(str(paths.ROOT / "scenes" / "inside.xml"), {"width": "8", "height": "8"})
    by_kind = scenes.resolve("inside", {"width": "8", "height": "8"})
    assert by_file.kind == "inside" and by_file.params == by_kind.params and by_file.xml == by_kind.xml
    assert by_file.digest() == by_kind.digest()  # the same file, the same image


def test_an_edited_copy_renders_in_place_of_the_kind_file(tmp_path):
    copy = tmp_path / "my_inside.xml"
    text = (paths.ROOT / "scenes" / "inside.xml").read_text()
    copy.write_text(text.replace("<scene version=\"3.0.0\">", "<scene version=\"3.0.0\">\n    <!-- edited -->"))
    spec = scenes.resolve(str(copy), {"width": "4", "height": "4"})
    assert spec.file == copy
    assert spec.digest() != scenes.resolve("inside", {"width": "4", "height": "4"}).digest()
    assert [int(v) for v in spec.load().sensors()[0].film().size()] == [4, 4]


@pytest.mark.parametrize("text, message", [
    ("<scene version=\"3.0.0\"/>", "declares no kind"),
    ("<scene version=\"3.0.0\"><default name=\"hazestudy_kind\" value=\"volcano\"/></scene>", "unknown kind"),
])
def test_a_scene_file_without_a_known_kind_is_refused(tmp_path, text, message):
    f = tmp_path / "bad.xml"
    f.write_text(text)
    with pytest.raises(scenes.SceneError, match=message):
        scenes.resolve(str(f))


def test_a_missing_scene_file_is_refused_with_its_name(tmp_path):
    with pytest.raises(scenes.SceneError, match="nothere.xml"):
        scenes.resolve(str(tmp_path / "nothere.xml"))
