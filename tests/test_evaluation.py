"""The evaluation's verdicts: the finite box, the profile-shape test and the slips'
verdicts, each with the case that failed before."""

from __future__ import annotations

import io

import numpy as np
import pytest

from analysis.calibration.settings import CAL_SHIPPED_SET
from analysis import model
from analysis.exr import read_exr
from hazestudy.engines.geometry import compute_geometry
from analysis.profile import fit_profile
from hazestudy.engines import pathtracer as R
from hazestudy import scenes
from hazestudy.engines.geometry import box_clipped
from hazestudy.stages.slips import slip_verdicts


def test_reference_and_model_agree_on_which_rays_enter_the_haze(tmp_path):
    """Eye 150 m up, looking at the horizon: rays less than ~1.4 deg below it miss the
    2000 m box, so the render sees bare sky there while the laterally infinite model puts
    them in haze. Those pixels are flagged; on every other pixel the two agree."""
    spec = scenes.resolve("above", {"width": 16, "height": 16, "fov": 20})
    layers, _ = read_exr(R.render(spec, spp=4, passes=2, seed=0, out=tmp_path, partial_dir=tmp_path / "p",
                                  stream=io.StringIO()))
    geom = compute_geometry(spec)
    seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    sky = np.asarray(spec.params["sky_radiance"])
    bare = np.all(layers["var"] == 0, -1) & np.all(np.isclose(layers[""], sky, rtol=1e-6), -1)
    cut = box_clipped(spec, geom)
    assert np.any(cut & bare), "the test scene must contain rays that miss the box"
    keep = ~cut & ~geom.mixed
    assert not np.any(keep & seg.entered & bare)
    assert np.all(bare[keep & ~seg.entered & geom.sky])  # sky the model sees bare is bare in the render


def test_profile_shape_verdicts_are_tests_not_comparisons():
    """Both shapes rejected is 'neither fits', not 'the smaller chi^2 is better'."""
    depth = np.array([2.0, 5, 10, 20, 40, 80])
    curved = 1.0 - (depth / 100.0) ** 2  # neither exponential nor linear
    out = fit_profile(depth, curved, np.full(6, 1e-4))
    assert out["better"] == "neither fits" and not out["exp_fits"] and not out["lin_fits"]
    exp = np.exp(-0.02 * depth)
    assert fit_profile(depth, exp, np.zeros(6))["better"] in ("exponential", "both fit")
    assert fit_profile(depth, exp, np.zeros(6))["exp_fits"]
    lin = 1.0 - 0.009 * depth
    assert fit_profile(depth, lin, np.zeros(6))["better"] == "linear"
    rng = np.random.default_rng(0)
    noisy = exp * (1 + 0.01 * rng.standard_normal(6))
    assert fit_profile(depth, noisy, 0.01 * exp)["exp_fits"]


def test_atlas_counts_each_render_once():
    """``sweep/sun_azimuth/0`` renders the same image as ``scene/inside``: the atlas keeps
    one of them, detected by the render (its digest-named file), not by the job's name."""
    from hazestudy.stages.atlas import unique_images

    rows = [{"method": m, "image": img, "job": job} for m in ("paper", "table")
            for job, img in (("scene/inside", "inside-abc.exr"), ("sweep/sun_azimuth/0", "inside-abc.exr"),
                             ("sweep/sun_azimuth/90", "inside-def.exr"))]
    keep, jobs = unique_images(rows)
    assert [(r["method"], r["job"]) for r in keep] == [("paper", "scene/inside"), ("paper", "sweep/sun_azimuth/90"),
                                                       ("table", "scene/inside"), ("table", "sweep/sun_azimuth/90")]
    assert jobs["inside-abc.exr"] == ["scene/inside", "sweep/sun_azimuth/0"]


def test_scattering_angle_is_not_the_azimuth_from_the_sun():
    """A horizontal view toward the sun's azimuth, sun at 30 deg: azimuth 0, scattering
    angle 30 deg at the image centre; the sun behind: azimuth 180, angle 150."""
    from types import SimpleNamespace

    from hazestudy.stages.pixels import scattering_angle, view_azimuth

    for az, want_az, want_theta in ((0.0, 0.0, 30.0), (180.0, 180.0, 150.0)):
        spec = scenes.resolve("inside", {"width": 9, "height": 9, "sun_elevation": 30, "sun_azimuth": az})
        geom = SimpleNamespace(sin_phi=np.zeros((9, 9)))
        assert abs(view_azimuth(spec, geom)[4, 4] - want_az) < 1e-9
        assert abs(scattering_angle(spec, geom)[4, 4] - want_theta) < 1e-9


def _soft_top_sweeps(study):
    """(sweep name, its base scene's job, its jobs) of every sweep that renders a soft top."""
    out = []
    for name, sw in study.sweeps.items():
        jobs = [j for j in study.jobs if j.sweep == name and j.overrides.get("profile") == "soft_top"]
        if jobs:
            out.append((name, study.job(f"scene/{sw['base']}"), jobs))
    return out


def test_the_soft_top_sweep_tests_the_profile(tmp_path):
    """The old soft_top sweep (eye 20 m, 8 lambda below a 5 m edge) rendered its base scene
    to 1e-7: an image of a plane-parallel layer depends on the profile only through the
    optical depths of the eye and of what each ray ends on, and a soft top conserves them
    below its edge. Each preset's soft-top sweep must contain a setting whose image
    differs from its base's by more than 1 %, and the invariance is shown on the old
    setting. Rendered small (discrete ordinates, 6 x 6)."""
    from hazestudy.engines import disort as disort_render
    from hazestudy.study.plan import load_study

    def image(kind, over):
        spec = scenes.resolve(kind, {**over, "width": 6, "height": 6})
        return read_exr(disort_render.render(spec, out=tmp_path, stream=io.StringIO()))[0][""]

    base = image("inside", {})
    assert np.nanmax(np.abs(image("inside", {"profile": "soft_top"}) / base - 1)) < 1e-5  # the old sweep: invariant
    for preset in ("quick", "full"):
        sweeps = _soft_top_sweeps(load_study(preset))
        assert sweeps, f"{preset}: no sweep renders the soft top"
        for name, base_job, jobs in sweeps:
            ref = image(base_job.kind, {k: v for k, v in base_job.overrides.items() if k not in ("width", "height")})
            diffs = [np.nanmax(np.abs(image(j.kind, {k: v for k, v in j.overrides.items()
                                                     if k not in ("width", "height")}) / ref - 1)) for j in jobs]
            assert max(diffs) > 0.01, f"{preset}: sweep {name} renders its base scene ({diffs})"


def test_maps_vary_thickness_and_eye_depth_separately():
    """The old thickness map kept the eye at 20 m, so at h = 1000 m it sat 980 m (98
    lambda) below the top and saw a black image: thickness and eye depth varied together.
    In each preset the thickness map now holds the eye's depth below the top fixed, and
    a map varies the eye depth on its own axis (cells deeper than the layer left out)."""
    from hazestudy.study.plan import job_spec, load_study, with_eye_depth

    assert with_eye_depth({"h": 300, "mfp": 10, "eye_depth_mfp": 2}) == {"h": 300, "mfp": 10, "eye_z": 280.0}
    assert with_eye_depth({"h": 30, "eye_depth_mfp": 5}) is None
    # a haze given by its visibility: the depth in mean free paths at the reference wavelength
    assert with_eye_depth({"h": 100, "visibility": 39.12, "eye_depth_mfp": 2})["eye_z"] == pytest.approx(80.0)
    assert with_eye_depth({"h": 30}) == {"h": 30}
    for preset in ("quick", "full"):
        study = load_study(preset)
        depth = {}
        for j in (j for j in study.jobs if j.group == "map"):
            p = job_spec(j).params
            depth.setdefault(j.value[0], {}).setdefault(p["h"], set()).add(
                round((p["h"] - p["eye_z"]) / float(np.mean(p["mfp"])), 9))
        h_maps = [m for m, mp in study.maps.items() if "h" in (mp["x"]["param"], mp["y"]["param"])]
        assert h_maps
        for m in h_maps:
            if "eye_depth_mfp" in (study.maps[m]["x"]["param"], study.maps[m]["y"]["param"]):
                assert max(len(d) for d in depth[m].values()) > 1, (preset, m)  # eye depth varied at one h
            else:
                assert len(set().union(*depth[m].values())) == 1, (preset, m, depth[m])  # one eye depth for all h
        assert any("eye_depth_mfp" in (mp["x"]["param"], mp["y"]["param"]) for mp in study.maps.values())


def _slip_rows(scenes, fixed, printed, lnl_fixed, lnl_printed):
    return [{"scene": sc, "form": f, "variant": f, "rel_median_haze": 0.1, "refit": {"log_like": x}}
            for sc in scenes for f, x in ((fixed, lnl_fixed), (printed, lnl_printed))]


def test_slip_verdicts_follow_the_sign_test():
    """Worse in every one of 4 scenes is a one-sided sign test p = 1/16 = 0.0625: 4 scenes
    can never reach 0.05, so the test cannot decide (the old code called it confirmed);
    5 of 5 (p = 1/32) is significant."""
    sign = "sign of dz along the ray (section 4)"
    four = {x["slip"]: x for x in slip_verdicts(_slip_rows("abcd", "paper", "paper, printed sign", 0.0, -5.0), {})}
    assert four[sign]["verdict"].startswith("undecided: too few scenes")
    assert abs(four[sign]["sign_test"]["p_worse"] - 0.0625) < 1e-12
    assert "p = 0.0625" in four[sign]["evidence"] and "one-sided" in four[sign]["evidence"]
    five = {x["slip"]: x for x in slip_verdicts(_slip_rows("abcde", "paper", "paper, printed sign", 0.0, -5.0), {})}
    assert five[sign]["verdict"] == "confirmed" and abs(five[sign]["sign_test"]["p_worse"] - 1 / 32) < 1e-12
    better = {x["slip"]: x for x in slip_verdicts(_slip_rows("abcde", "paper", "paper, printed sign", -5.0, 0.0), {})}
    assert better[sign]["verdict"] == "refuted"


def test_slip_absorbed_by_the_refit_when_no_scene_tells_the_forms_apart():
    w = "1/lambda weight of (7)"
    v = {x["slip"]: x for x in slip_verdicts(_slip_rows("abcd", "exact", "exact, no 1/lambda weight", 10.0, 10.2), {})}
    assert v[w]["verdict"] == "absorbed by the refit"


def test_profile_verdict_uses_the_asymptotic_diffuse_fit():
    asym = {"better": "linear", "field": "diffuse N", "depth_min_m": 20, "depth_max_m": 80, "n_depths": 13,
            "regime": "r", "lin_max_rel_resid": 0.005, "exp_max_rel_resid": 0.04, "fit_test": "t"}
    prof = {"p": {"albedo": [1.0] * 3, "better": "neither fits", "asymptotic": asym}}
    v = [x for x in slip_verdicts([], prof) if x["slip"].startswith("(5)")]
    assert v[0]["verdict"] == "confirmed"


def test_diffuse_profile_is_linear_at_albedo_1_and_exponential_below_in_the_asymptotic_regime():
    """(5) in 1-D: the diffuse field away from the top and the ground (albedo 0.3) is linear
    in depth at albedo 1 and exponential at albedo 0.8 (the old test, on N with the direct
    sun at depths 2-80 m, fitted neither)."""
    from analysis.profile import asymptotic_depths, fit_asymptotic
    from hazestudy.stages.profiles import diffuse_profile

    verdicts = {}
    for albedo in (1.0, 0.8):
        p = dict(scenes.resolve("probe", {"albedo": albedo}).params)
        depth = asymptotic_depths(float(p["h"]), float(np.mean(p["mfp"])))
        assert depth.min() >= 2 * np.mean(p["mfp"]) and depth.max() <= p["h"] - 2 * np.mean(p["mfp"])
        verdicts[albedo] = fit_asymptotic(depth, diffuse_profile(p, depth))["better"]
    assert verdicts == {1.0: "linear", 0.8: "exponential"}


def _cal_numbers(n0, white, a=0.1):
    shipped = {"mfp": [30.0] * 3, "delta": 0.01, "n0": list(n0), "a": a}
    fit = {CAL_SHIPPED_SET: shipped, "map": shipped, "white": list(white)}
    return {"calibration": {"scenes": {"inside": fit}, "joint": fit}}


def test_parameter_sets_are_applied_in_the_scene_light():
    """Old behaviour: the joint fit's N0 was used as an absolute radiance in every sweep
    image (0.2745 at every sun elevation, while the scene white runs 0.078-0.364), 3.5 x
    too bright at 5 deg. A set ships N0 as a fraction of the scene white: each scene gets
    that fraction of its own white, per channel."""
    from types import SimpleNamespace

    from hazestudy.stages.parameters import SET_RULES, parameter_sets, sets_used

    base = model.physical_params({"sun_elevation": 45.0})
    ratio = np.array([0.998, 0.95, 1.02])
    ctx = SimpleNamespace(numbers=_cal_numbers(ratio * base.n0, base.n0))
    for elev in (5.0, 45.0, 80.0):
        phys = model.physical_params({"sun_elevation": elev})
        sets = parameter_sets(ctx, "inside", phys)
        assert set(sets) == {"physical", "calibrated", "joint"}
        for w in ("calibrated", "joint"):
            np.testing.assert_allclose(sets[w].n0, ratio * phys.n0, rtol=1e-12)
            np.testing.assert_allclose(sets[w].mfp, 30.0)  # the haze's parameters are not light: as fitted
        np.testing.assert_allclose(sets["physical"].n0, phys.n0)
        rec = sets_used(sets, phys.n0)
        np.testing.assert_allclose(rec["joint"]["n0_over_white"], ratio, rtol=1e-12)
        assert rec["joint"]["rule"] == SET_RULES["joint"] and rec["joint"]["n0"] == sets["joint"].n0.tolist()
    low, high = (model.physical_params({"sun_elevation": e}).n0 for e in (5.0, 80.0))
    assert np.all(high / low > 3)  # the light the old absolute N0 ignored


def test_equal_radiance_scores_zero_in_the_one_display_model():
    """Old behaviour: the display was decoded as L* = 100 v with the transmitted direct term
    inside, so a pixel with relative error 0 (clear sky, `above`) scored CIEDE2000 25.6. A
    model whose pixels are the reference's radiance scores 0, for every method; the paper's
    display differs from its radiance only at the clamp's floor."""
    from analysis.calibration.synthetic import synthetic_geometry, true_params

    from hazestudy.stages.evaluation import evaluate_image

    white = model.physical_params({}).n0
    for kind in ("inside", "above"):
        geo = synthetic_geometry(kind, (10, 10))
        p = true_params(a=0.1)
        for method in model.METHODS:
            ref = model.radiance(geo, p, method)
            ev = evaluate_image(ref, np.zeros(geo.sin_phi.shape), geo, p, white, method)
            np.testing.assert_allclose(ev["de00_linear"], 0.0, atol=1e-9)
            assert np.all(ev["de00"][~ev["floor"]] < 1e-6), (kind, method)
            if kind == "above":  # the eye above the haze sees bare sky and the panels' tops unchanged
                sky = np.asarray(geo.sky)
                assert np.any(sky) and np.all(ev["de00"][sky] < 1e-9)


def test_calibration_file_n0_follows_the_scene_light(tmp_path):
    """`hazestudy model --calibration` and `hazestudy shader --params` apply a fit's N0 in
    the scene's light as the evaluation does (old: the fitted N0 as an absolute radiance)."""
    import json

    from analysis.calibration.calfile import read_calibration_file, resolve_params

    base = model.physical_params({"sun_elevation": 45.0}).n0
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(_cal_numbers(0.9 * base, base)["calibration"]))
    cal = read_calibration_file(path)
    for elev in (5.0, 45.0):
        scene = {"sun_elevation": elev}
        for key in ("inside", "joint"):
            p, sources = resolve_params(scene, None, cal, key)
            assert sources["n0"] == f"calibration:{key}"
            np.testing.assert_allclose(p.n0, 0.9 * model.physical_params(scene).n0, rtol=1e-12)
    p, _ = resolve_params({"sun_elevation": 5.0}, {"n0": [0.5] * 3}, cal, "joint")
    np.testing.assert_allclose(p.n0, 0.5)  # an explicit N0 is used as given
