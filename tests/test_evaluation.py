"""The evaluation's verdicts: the finite box, the profile-shape test and the slips'
verdicts, each with the case that failed before."""

from __future__ import annotations

import io

import numpy as np

from analysis import model
from analysis.exr import read_exr
from hazestudy.engines.geometry import compute_geometry
from analysis.profile import fit_profile
from hazestudy.engines import pathtracer as R
from hazestudy import scenes
from hazestudy.stages.pixels import box_clipped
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


def test_slip_verdicts_follow_the_numbers():
    rows = [{"scene": s, "variant": v, "rel_median_haze": x}
            for s, a, b in (("a", 0.1, 0.2), ("b", 0.3, 0.5)) for v, x in (("paper (physical sign)", a),
                                                                          ("paper, printed sign", b))]
    rows += [{"scene": "a", "variant": "exact (with 1/lambda)", "rel_median_haze": 0.5},
             {"scene": "a", "variant": "exact, no 1/lambda weight", "rel_median_haze": 0.2}]
    v = {x["slip"]: x["verdict"] for x in slip_verdicts(rows, {"p": {"albedo": [1.0] * 3, "better": "linear",
                                                                     "fit_test": "t"}})}
    assert v["sign of dz along the ray (section 4)"] == "confirmed"
    assert v["1/lambda weight of (7)"] == "refuted"
    assert next(x for k, x in v.items() if k.startswith("(5)")) == "confirmed"
