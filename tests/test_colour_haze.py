"""Chromatic haze (issue 20, colour): the ``angstrom`` and ``visibility`` scene parameters,
their refusals, the per-channel images of the discrete-ordinates engine, the grey-lambda
option of the point fit, the CIEDE2000 split into lightness, chroma and hue, and the
colour stage."""

from __future__ import annotations

import json
import warnings

import colour
import numpy as np
import pytest

from analysis import constants as C, perception
from analysis.calibration.datasets import Dataset
from analysis.calibration.fit import map_fit
from hazestudy.engines import disort as disort_render
from hazestudy.engines.geometry import compute_geometry
from hazestudy.scenes import SceneError, resolve
from hazestudy.scenes.params import angstrom_factors

from test_bad_inputs import assert_refused, no_work, results  # noqa: F401  (fixtures)

TINY = {"width": 8, "height": 8}


# ------------------------------------------------------------------ the constants
def test_channel_wavelengths_are_the_dominant_wavelengths_of_the_srgb_primaries():
    cs = colour.RGB_COLOURSPACES["sRGB"]
    got = [float(colour.dominant_wavelength(p, cs.whitepoint)[0]) for p in cs.primaries]
    assert got == list(C.CHANNEL_WAVELENGTHS_NM)
    assert C.CHANNEL_WAVELENGTHS_NM[0] > C.REFERENCE_WAVELENGTH_NM > C.CHANNEL_WAVELENGTHS_NM[2]


# ------------------------------------------------------------------ parameters
def test_grey_by_default():
    spec = resolve("inside", TINY)
    assert spec.params["angstrom"] == 0.0 and spec.params["visibility"] is None
    assert spec.params["mfp"] == [C.MEAN_FREE_PATH_M] * 3
    assert spec.derived["extinction"]["mfp_reference_m"] == C.MEAN_FREE_PATH_M


@pytest.mark.parametrize("a", [0.5, 1.3, 4.0])
def test_mfp_per_channel_from_the_angstrom_exponent(a):
    spec = resolve("inside", {**TINY, "mfp": 12.5, "angstrom": a})
    wl = np.array(C.CHANNEL_WAVELENGTHS_NM)
    want = 12.5 * (wl / C.REFERENCE_WAVELENGTH_NM) ** a
    np.testing.assert_allclose(spec.params["mfp"], want, rtol=1e-15)
    np.testing.assert_allclose(angstrom_factors(a), want / 12.5, rtol=1e-15)
    assert spec.params["mfp"][0] > 12.5 > spec.params["mfp"][2]  # red travels further than blue
    # the extinction the path tracer gets is the per-channel one
    sigma = [float(x) for x in spec.xml["sigma_t"].split(",")]
    np.testing.assert_allclose(sigma, 1.0 / want, rtol=1e-15)


def test_visibility_stands_for_mfp_at_the_reference_wavelength():
    spec = resolve("inside", {**TINY, "visibility": "39"})
    assert spec.params["mfp"] == [39.0 / C.KOSCHMIEDER] * 3
    both = resolve("inside", {**TINY, "visibility": 39, "angstrom": 1.3})
    np.testing.assert_allclose(both.params["mfp"], 39.0 / C.KOSCHMIEDER * angstrom_factors(1.3), rtol=1e-15)
    assert both.derived["extinction"]["visibility_reference_m"] == pytest.approx(39.0, rel=1e-15)


def test_resolved_parameters_resolve_to_themselves():
    spec = resolve("inside", {**TINY, "visibility": 39, "angstrom": 1.3})
    again = resolve("inside", spec.params)
    assert again.params == spec.params and again.digest() == spec.digest()
    assert resolve("inside", {**TINY, "angstrom": 1.0}).digest() != resolve("inside", {**TINY, "angstrom": 1.5}).digest()
    assert resolve("inside", {**TINY, "angstrom": 0}).digest() == resolve("inside", TINY).digest()


@pytest.mark.parametrize("over, param, words", [
    ({"mfp": 10, "visibility": 39}, "visibility", "not both"),
    ({"mfp": "8,10,12", "angstrom": 1.3}, "mfp", "angstrom=1.3"),
    ({"angstrom": -0.5}, "angstrom", ">= 0"),
    ({"angstrom": 4.5}, "angstrom", "<= 4"),
    ({"visibility": 0}, "visibility", "> 0"),
    ({"visibility": "10,20,30"}, "visibility", "one number"),
])
def test_refusals(over, param, words):
    with pytest.raises(SceneError) as exc:
        resolve("inside", {**TINY, **over})
    assert exc.value.param == param and words in str(exc.value) and "\n" not in str(exc.value)


def test_per_channel_mfp_stays_allowed_without_an_exponent():
    assert resolve("inside", {**TINY, "mfp": "8,10,12"}).params["mfp"] == [8.0, 10.0, 12.0]


def test_the_command_line_refuses_mfp_with_visibility_in_one_line(results, capsys, no_work):  # noqa: F811
    assert_refused(capsys, results, ["render", "inside", "--set", "mfp=10", "--set", "visibility=39",
                                     "--engine", "disort"], "visibility", "mfp")
    assert_refused(capsys, results, ["render", "inside", "--set", "mfp=8,10,12", "--set", "angstrom=1"],
                   "angstrom")


# ------------------------------------------------------------------ the discrete-ordinates image
def test_chromatic_image_is_per_channel_the_grey_image_of_that_channel():
    """Albedo, g, sun, sky and ground grey: channel c of the chromatic image is the grey
    scene of mean free path mfp_c (no panels, so the geometry does not move with lambda)."""
    over = {**TINY, "target_rows": 0}
    spec = resolve("inside", {**over, "angstrom": 1.3, "visibility": 39})
    img = disort_render.image(spec)
    assert img[..., 0].mean() > img[..., 1].mean() > img[..., 2].mean()  # the channels differ
    for c, m in enumerate(spec.params["mfp"]):
        grey = disort_render.image(resolve("inside", {**over, "mfp": m}))
        np.testing.assert_allclose(img[..., c], grey[..., c], rtol=1e-12, atol=0.0)


# ------------------------------------------------------------------ the grey-lambda fit
@pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")
def test_map_fit_forces_one_lambda_where_asked():
    spec = resolve("inside", {**TINY, "target_rows": 0, "angstrom": 1.5})
    ref = disort_render.image(spec)
    ds = Dataset("chromatic", "inside", spec.params, ref, np.zeros_like(ref), geometry=compute_geometry(spec))
    per = map_fit([ds], method="paper", seed=1, max_pixels=40)
    grey = map_fit([ds], method="paper", seed=1, max_pixels=40, grey_mfp=True)
    assert {"mfp_r", "mfp_g", "mfp_b"} <= set(per["free"]) and "mfp" not in per["free"]
    assert "mfp" in grey["free"] and len(set(grey["params"]["mfp"])) == 1
    assert len(set(per["params"]["mfp"])) == 3
    # the grey fit is nested in the per-channel one: it cannot fit better
    assert per["log_like"] >= grey["log_like"] - 1e-6 * abs(grey["log_like"])


# ------------------------------------------------------------------ CIEDE2000 split
def test_de2000_terms_recombine_to_colour_sciences_total():
    rng = np.random.default_rng(3)
    ref = rng.uniform([0, -90, -90], [100, 90, 90], (5000, 3))
    mod = ref + rng.normal(0, 6, ref.shape)
    mod[:50] = ref[:50]           # no difference
    ref[50:100, 1:] = 0.0         # achromatic reference
    t = perception.delta_e_2000_terms(mod, ref)
    want = colour.delta_E(ref, mod, method="CIE 2000")
    recombined = np.sqrt(t["lightness"] ** 2 + t["chroma"] ** 2 + t["hue"] ** 2 + t["rotation"] * t["chroma"] * t["hue"])
    np.testing.assert_allclose(recombined, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(t["total"], want, rtol=1e-12, atol=1e-12)
    # Sharma, Wu and Dalal (2005) table 1, pair 1
    pair = perception.delta_e_2000_terms(np.array([50.0, 0.0, -82.7485]), np.array([50.0, 2.6772, -79.7751]))
    assert float(pair["total"]) == pytest.approx(2.0425, abs=5e-5)


def test_de2000_terms_separate_lightness_chroma_and_hue():
    ref = np.array([60.0, 20.0, 30.0])
    lighter = perception.delta_e_2000_terms(ref + [5.0, 0, 0], ref)
    assert lighter["lightness"] > 0 and lighter["chroma"] == 0 and abs(lighter["hue"]) < 1e-12
    more = perception.delta_e_2000_terms(ref * [1, 1.2, 1.2], ref)
    assert more["chroma"] > 0 and abs(more["hue"]) < 1e-12 and more["lightness"] == 0
    c, h = np.hypot(20.0, 30.0), np.arctan2(30.0, 20.0) + 0.2
    turned = perception.delta_e_2000_terms(np.array([60.0, c * np.cos(h), c * np.sin(h)]), ref)
    assert abs(turned["hue"]) > 10 * abs(turned["chroma"]) and turned["lightness"] == 0


# ------------------------------------------------------------------ the stage
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")
def test_colour_stage_on_a_tiny_study(tmp_path):
    from hazestudy.infra.progress import Progress
    from hazestudy.stages import colour as stage
    from hazestudy.stages.context import Context
    from hazestudy.study.plan import study_from_dict
    from test_pipeline import TINY as STUDY

    raw = json.loads(json.dumps(STUDY))
    raw["sweeps"]["angstrom"] = {"base": "inside", "param": "angstrom", "values": [0, 1.3]}
    raw["calibration"]["max_pixels"] = 40
    ctx = Context(study=study_from_dict(raw, source="tests/tiny-colour"), out=tmp_path, progress=Progress())
    assert stage.sweep_angstroms(ctx.study) == [1.3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stage.colour(ctx)
    col = ctx.numbers["colour"]
    assert [s["kind"] for s in col["states"]] == [k for _, k, _ in stage.COLOUR_SCENES]
    for s in col["states"]:
        assert s["tau"] == [c["tau"] for c in s["channels"]]
        assert len(set(s["fits"]["grey"]["params"]["mfp"])) == 1
        for k in stage.SET_LABELS:
            assert set(s["scores"][k]) == set(stage.TERMS)
            assert all(np.isfinite(v["median"]) and v["p90"] >= v["median"] for v in s["scores"][k].values())
    sm = col["summary"][stage.COLOUR_SCENES[0][0]]
    assert sm["angstrom"] == [1.3] and sm["max_abs_ratio_difference"] == max(
        abs(c["ratio_difference"]) for c in col["states"][0]["channels"])
    json.dumps(col)  # numbers.json takes it
    anchor, title, body = stage.colour_section(ctx, ctx.numbers)
    assert anchor == "colour" and "chroma" in body and "tau_c" in body


@pytest.mark.slow
def test_chromatic_agreement_case_is_compared_per_channel(tmp_path):
    """The path tracer against its discrete-ordinates twin per channel on a chromatic case
    (a few samples: the verdict is not the point, the per-channel rows and their mfp are)."""
    from hazestudy.engines import pathtracer
    from hazestudy.infra.progress import Progress
    from hazestudy.stages import colour as stage
    from hazestudy.stages.context import Context
    from hazestudy.study.plan import study_from_dict
    from test_pipeline import TINY as STUDY

    raw = json.loads(json.dumps(STUDY))
    raw["agreement"]["cases"] = [{"name": "chromatic", "kind": "inside",
                                  "set": {"angstrom": 1.3, "visibility": 39, "target_rows": 0}},
                                 {"name": "grey", "kind": "inside", "set": {"target_rows": 0}}]
    ctx = Context(study=study_from_dict(raw, source="tests/tiny-colour"), out=tmp_path, progress=Progress())
    for twin in ctx.study.twins():
        if not twin.twin_of.startswith("agreement/"):
            continue
        src = ctx.study.job(twin.twin_of)
        spec = resolve(src.kind, src.overrides)
        ctx.renders[src.id] = pathtracer.render(spec, spp=4, passes=4, seed=1, out=tmp_path / "r")
        ctx.renders[twin.id] = disort_render.render(spec, out=tmp_path / "r")
    rows = stage.chromatic_agreement(ctx)
    assert [r["channel"] for r in rows] == ["r", "g", "b"] and {r["case"] for r in rows} == {"agreement/chromatic"}
    np.testing.assert_allclose([r["mfp_m"] for r in rows], 39 / C.KOSCHMIEDER * angstrom_factors(1.3), rtol=1e-12)
    assert all(r["pixels"] == 64 and np.isfinite(r["chi2_dof"]) for r in rows)
