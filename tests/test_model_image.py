"""``hazestudy model`` (hazestudy/modelimage.py): parameter sources, header, alignment."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis import exr
from analysis import model as M
from hazestudy import cli
from hazestudy.infra import paths
from hazestudy.scenes import resolve

SETS = ["--set", "width=8", "--set", "height=6"]


@pytest.fixture()
def results(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "RESULTS_DIR", tmp_path)
    return tmp_path


def test_cli_writes_image_with_sources(results):
    cal = {"scenes": {"inside": {"map": {"delta": 0.07, "mfp": [1.0, 1.0, 1.0]}}},
           "joint": {"map": {"n0": [0.4, 0.5, 0.6], "delta": 9.0}}}
    cal_file = results / "cal.json"
    cal_file.write_text(json.dumps(cal))
    out = results / "m.exr"
    rc = cli.main(["model", "inside", *SETS, "--method", "paper", "--param", "lambda=12,13,14",
                   "--calibration", str(cal_file), "--out", str(out)])
    assert rc == 0
    layers, meta = exr.read_exr(out)
    assert meta["method"] == "paper"
    assert meta["param_sources"] == {"mfp": "param", "delta": "calibration:inside", "n0": "calibration:joint",
                                     "a": "physical"}
    assert meta["model_params"]["mfp"] == [12.0, 13.0, 14.0]
    assert meta["model_params"]["delta"] == 0.07
    assert meta["model_params"]["a"] == M.physical_params().a
    # the image is the model on the scene's geometry (float32 storage)
    from hazestudy.engines.geometry import compute_geometry

    spec = resolve("inside", {"width": "8", "height": "6"})
    params = M.HazeParams(mfp=[12.0, 13.0, 14.0], delta=0.07, n0=[0.4, 0.5, 0.6], a=M.physical_params().a)
    g = compute_geometry(spec, cache_dir=paths.cache_dir())
    assert layers[""].shape == (6, 8, 3)
    np.testing.assert_allclose(layers[""], M.radiance(g, params, "paper"), rtol=1e-6)
    np.testing.assert_allclose(layers["display"], M.display(g, params, "paper"), rtol=1e-6)
    assert set(np.unique(layers["mixed"])) <= {0.0, 1.0}


def test_falls_back_to_physical_without_calibration(results):
    assert not paths.calibration_file().exists()  # no default calibration, none named
    rc = cli.main(["model", "inside", *SETS, "--out", str(results)])
    assert rc == 0
    (path,) = results.glob("inside-exact-*.exr")
    meta = exr.read_meta(path)
    assert set(meta["param_sources"].values()) == {"physical"}
    spec = resolve("inside", {"width": "8", "height": "6"})
    assert meta["model_params"] == M.physical_params(spec.params).as_dict()


@pytest.mark.parametrize("argv", [
    ["model", "inside", *SETS, "--param", "bogus=1"],
    ["model", "inside", *SETS, "--param", "delta=1,2"],
    ["model", "inside", *SETS, "--param", "lambda=-1"],
    ["model", "inside", "--set", "width=zero"],
    ["model", "probe"],
])
def test_bad_input_is_a_usage_error(results, argv, capsys):
    assert cli.main([*argv, "--calibration", str(results / "none.json")]) == 2
    assert "error" in capsys.readouterr().err


def test_sky_pixels_align_with_a_render(results):
    """Eye above the layer: a pixel the geometry calls sky (and not mixed) renders
    exactly the sky radiance; every other pixel sees something else."""
    from hazestudy.engines.pathtracer import render

    spec = resolve("above", {"width": "8", "height": "6"})
    layers, _ = exr.read_exr(render(spec, spp=4, passes=2, seed=0, out=results / "r.exr"))
    from hazestudy.engines.geometry import compute_geometry

    g = compute_geometry(spec)
    sky = np.asarray(spec.params["sky_radiance"])
    is_sky_render = np.all(np.abs(layers[""] - sky) < 1e-6 * sky, axis=-1)
    clean = ~g.mixed
    assert g.sky[clean].any() and (~g.sky[clean]).any()
    np.testing.assert_array_equal(is_sky_render[clean], g.sky[clean])


# ----------------------------------------------------------------- every method of the report
@pytest.fixture()
def coarse_table(monkeypatch):
    from analysis.corrected.table import TableResolution

    res = TableResolution(n_x=9, n_mu=5, n_phi=7, n_xe=5, n_theta=5, n_az=3)
    monkeypatch.setattr(M.CORRECTED_METHODS["table"], "resolution", res)
    return res


@pytest.mark.parametrize("method", list(M.ALL_METHODS))
def test_every_method_images_a_scene_with_one_layout(results, method, coarse_table):
    """Each method of the report (the paper's family and the corrected ones) from the CLI:
    the same layers and header fields; the image is the method's own on the scene's geometry."""
    from hazestudy.commands.model import MODEL_METHODS
    from hazestudy.engines.geometry import compute_geometry

    assert set(MODEL_METHODS) == set(M.ALL_METHODS) | set(M.PATCHY_METHODS)  # the patchy ones: tests/test_patchy.py
    out = results / f"{method}.exr"
    assert cli.main(["model", "inside", *SETS, "--method", method, "--out", str(out)]) == 0
    layers, meta = exr.read_exr(out)
    assert sorted(layers) == ["", "display", "mixed"]
    assert all(layers[k].shape == (6, 8, 3) for k in layers)
    assert meta["method"] == method
    assert set(meta["param_sources"]) == set(meta["model_params"]) - {"table_resolution"}
    for key in ("scene_digest", "geometry_digest", "digest", "mixed_pixels", "model_time_s"):
        assert key in meta
    spec = resolve("inside", {"width": "8", "height": "6"})
    g = compute_geometry(spec, cache_dir=paths.cache_dir())
    if method in M.CORRECTED_METHODS:
        from analysis.corrected.physics import ScenePhysics

        assert set(meta["param_sources"].values()) == {"scene"}
        physics = ScenePhysics.from_scene_params(spec.params)
        want = M.radiance(g, physics, method)
        np.testing.assert_allclose(layers["display"], layers[""], rtol=0)  # shown as its radiance
        if method == "table":
            assert meta["model_params"]["table_resolution"]["n_x"] == coarse_table.n_x
    else:
        assert set(meta["param_sources"].values()) == {"physical"}
        want = M.radiance(g, M.physical_params(spec.params), method)
    np.testing.assert_allclose(layers[""], want, rtol=1e-6)
    assert np.all(np.isfinite(layers[""])) and np.any(layers[""] > 0)


def test_a_bad_method_is_one_line_with_the_choices(results, capsys):
    assert cli.main(["model", "inside", *SETS, "--method", "tabel"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "tabel" in err
    assert all(m in err for m in M.ALL_METHODS)


@pytest.mark.parametrize("extra", [["--param", "lambda=3"], ["--calibration-key", "joint"]])
def test_a_corrected_method_refuses_fit_parameters(results, capsys, extra):
    assert cli.main(["model", "inside", *SETS, "--method", "twostream", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no free parameter" in err and extra[0] in err
    assert not list(results.glob("**/*.exr"))
