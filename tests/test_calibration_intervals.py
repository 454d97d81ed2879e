"""What the calibration's intervals mean: the correlated-misfit model (effective sample
size, analysis/calibration/correlation.py), the coverage check (coverage.py), the held-out
splits and regime fits (validation.py), and the report section that shows them."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from analysis.calibration import correlation, coverage, validation
from analysis.calibration.datasets import Dataset
from analysis.calibration.errors import CalibrationInputError
from analysis.calibration import calibrate
from analysis.calibration.synthetic import scene_params, synthetic_geometry, synthetic_probe, true_params
from analysis.model import radiance

pytestmark = pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")


@pytest.mark.parametrize("kernel", ["gaussian", "exponential"])
@pytest.mark.parametrize("length", [1.5, 4.0])
def test_correlation_length_of_a_field_of_known_correlation(kernel, length):
    """Both kernels have correlation area 2 pi l^2: the reported length is l (mean of 6
    fields; the window truncates the tails, so within 20 %)."""
    rng = np.random.default_rng(3)
    mask = np.ones((96, 96), bool)
    est = [correlation.effective_size(correlation.gaussian_field((96, 96), length, rng, kernel), mask, mask.sum())
           ["correlation_length_px"] for _ in range(6)]
    assert np.mean(est) == pytest.approx(length, rel=0.2)


def test_white_noise_is_independent_and_subsampling_counts_the_density():
    rng = np.random.default_rng(0)
    mask = np.ones((64, 64), bool)
    white = correlation.effective_size(rng.standard_normal((64, 64)), mask, 4096)
    assert white["weight"] > 0.9
    field = correlation.gaussian_field((64, 64), 4.0, rng)
    full = correlation.effective_size(field, mask, 4096)
    sub = correlation.effective_size(field, mask, 400)
    assert full["n_eff"] == pytest.approx(4096 / full["area_px"])
    # a sparse subsample of a correlated field: fewer pixels, but each carries more of its own
    assert sub["weight"] > full["weight"] and sub["n_eff"] < full["n_eff"]


def test_masked_autocorrelation_ignores_pixels_outside_the_mask():
    rng = np.random.default_rng(1)
    field = correlation.gaussian_field((80, 80), 3.0, rng)
    mask = np.ones((80, 80), bool)
    mask[:, 40:] = False
    spoiled = field.copy()
    spoiled[~mask] = 1e6  # outside the mask: must not matter
    a = correlation.effective_size(field, mask, int(mask.sum()))
    b = correlation.effective_size(spoiled, mask, int(mask.sum()))
    assert a == b
    assert a["correlation_length_px"] == pytest.approx(3.0, rel=0.35)


def test_coverage_improves_over_independent_pixels():
    """On a tiny problem with an exponential-kernel misfit the independent-pixel intervals
    under-cover badly; the tempered ones are wider and their errors over sd near 1."""
    res = coverage.coverage(20, seed=5, mechanism="exponential")
    ind, tem = res["coverage"]["independent"], res["coverage"]["tempered"]
    for name in coverage.COVERAGE_PARAMS:
        assert tem[name]["95"]["p"] >= ind[name]["95"]["p"]
        assert res["sd_log_ratio"][name] > 1.5
    dev = {m: np.mean([abs(res["rms_error_over_sd"][m][n] - 1) for n in coverage.COVERAGE_PARAMS])
           for m in ("independent", "tempered")}
    assert dev["tempered"] < 0.5 < dev["independent"]
    assert res["nominal"]["68"] == pytest.approx(0.6827, abs=1e-4)
    json.dumps(res)


def test_coverage_with_study_fields_and_bad_input():
    rng = np.random.default_rng(2)
    fields = [correlation.gaussian_field((60, 60), 6.0, rng) * 0.3]
    fields[0][:5] = np.nan  # invalid pixels of a real field
    res = coverage.coverage(4, seed=1, mechanism="study", study_fields=fields)
    assert res["amplitude"] == pytest.approx(np.sqrt(np.nanmean((fields[0] - np.nanmean(fields[0])) ** 2)))
    assert res["per_source"] is None  # a list names no sources
    assert res["emcee_coverage"] is None  # no replicate fitted in full
    # named fields: the coverage split by the field each replicate came from, which adds up
    named = {"smooth": fields[0], "rough": correlation.gaussian_field((60, 60), 1.0, rng) * 0.3}
    res = coverage.coverage(6, seed=1, mechanism="study", study_fields=named)
    per = res["per_source"]
    assert set(per) == {"smooth", "rough"} and sum(e["replicates"] for e in per.values()) == 6
    for level in ("68", "95"):
        pooled = res["coverage"]["tempered"]["mfp"][level]["p"] * 6
        assert sum(e["coverage"]["tempered"]["mfp"][level]["p"] * e["replicates"] for e in per.values()
                   if e["replicates"]) == pytest.approx(pooled)
    with pytest.raises(CalibrationInputError, match="needs residual fields"):
        coverage.coverage(4, seed=1, mechanism="study", study_fields=[])
    with pytest.raises(CalibrationInputError, match="choose"):
        coverage.coverage(4, seed=1, mechanism="sinc")


@pytest.mark.parametrize("shape", [(16, 16), (13, 7), (6, 1)])
def test_holdout_folds_are_disjoint_and_complete(shape):
    mask = np.random.default_rng(0).random(shape) > 0.2
    folds = validation.fold_masks(mask, 4)
    assert len(folds) >= 2
    total = np.zeros(shape, int)
    for f in folds:
        assert not np.any(f & ~mask)
        total += f
    assert np.array_equal(total, mask.astype(int))


def _problem(size=12, amp=0.15):
    rng = np.random.default_rng(4)
    truth = true_params()
    sets = []
    for kind in ("inside", "above_down"):
        geo = synthetic_geometry(kind, (size, size))
        clean = radiance(geo, truth, "paper")
        f = correlation.gaussian_field((size, size), 2.0, rng)[..., None]
        sets.append(Dataset(kind, kind, scene_params(truth), clean * (1 + amp * f), (0.01 * clean) ** 2,
                            geometry=geo))
    sets.append(synthetic_probe(truth, rng))
    return sets


def test_point_fit_tempering_widens_the_laplace_intervals():
    ds = _problem()[:1]
    kw = dict(method="paper", seed=0, max_pixels=None, model=None)
    from analysis import model
    kw["model"] = model
    ind = validation.point_fit(ds, misfit="independent", **kw)
    tem = validation.point_fit(ds, misfit="neff", **kw)
    w = tem["weights"]["inside"]
    assert 0 < w["linear"] < 1 and 0 < w["perceptual"] < 1
    for name in ("mfp_g", "delta"):
        assert tem["sd_log"][name] > ind["sd_log"][name]


@pytest.mark.slow
def test_calibrate_records_the_misfit_holdout_regimes_and_coverage():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(_problem(), seed=3, max_pixels=60, burn=20, max_steps=60, check_every=30,
                        holdout_blocks=2, coverage_replicates=3, coverage_mechanism="study")
    json.dumps(res)  # JSON-ready: the residual fields were taken out
    inside = res["scenes"]["inside"]
    assert inside["misfit"]["model"] == "neff"
    rec = inside["misfit"]["per_dataset"]["inside"]["linear"]
    assert rec["n_used"] == 60 and rec["n_valid"] == 144 and 0 < rec["weight"] <= 1
    assert set(res["joint"]["misfit"]["per_dataset"]) == {"inside", "above_down", "probe"}
    val = res["validation"]
    assert set(val["per_scene"]) == {"inside", "above_down", "probe"}
    assert val["per_scene"]["inside"]["folds"] == 2
    for part in ("held_out", "in_sample"):
        assert np.isfinite(val["per_scene"]["inside"][part]["de2000"])
    assert set(val["joint"]) == {"inside", "above_down", "probe"}
    assert set(val["regimes"]) == {"eye_inside", "eye_above"}
    above = val["regimes"]["eye_above"]
    assert above["scenes"] == ["above_down"]
    # a regime's scores are over its own scenes, under its own set and under the all-scene set
    assert above["summary"]["all_in_sample"]["de2000"] == val["joint"]["above_down"]["in_sample"]["de2000"]
    assert above["summary"]["own_in_sample"]["de2000"] == above["own"]["above_down"]["in_sample"]["de2000"]
    assert res["coverage"]["fields_from"] == ["above_down", "inside"]


def test_the_study_refuses_a_bad_calibration_setting():
    from hazestudy.study.plan import StudyError, check_preset
    base = {"name": "x", "render": {"spp": 1, "passes": 2, "width": 8, "height": 8},
            "scenes": {"inside": {"kind": "inside"}}}
    check_preset(base | {"calibration": {"coverage_replicates": 10, "misfit": "independent", "holdout_blocks": 4}},
                 "t")
    with pytest.raises(StudyError, match="coverage_mechanism"):
        check_preset(base | {"calibration": {"coverage_mechanism": "sinc"}}, "t")


def test_report_section_shows_pathtraced_fits_and_flags_them():
    from hazestudy.stages.report_intervals import intervals_section

    def fit(median, n_tau, converged, bound):
        p = {"mfp": {"median": median, "p2.5": median / 2, "p16": median / 1.5, "p84": median * 1.5,
                     "p97.5": median * 2, "fixed": False, "at_prior_bound": bound},
             "delta": {"median": 0.02, "p2.5": 0.01, "p16": 0.015, "p84": 0.03, "p97.5": 0.04, "fixed": False}}
        return {"params": p, "convergence": {"n_tau": n_tau, "converged": converged},
                "correlation": {"names": ["mfp", "delta"], "matrix": [[1, -0.9998], [-0.9998, 1]]}}

    n = {"calibration": {"scenes": {"above_down": fit(39.0, 60.0, True, False)}},
         "calibration_pathtraced": {"scenes": {"above_down": fit(1.59, 38.0, False, True)}}}
    anchor, title, body = intervals_section(None, n)
    assert anchor == "intervals"
    assert "path-traced renders beside discrete ordinates" in body
    assert "<td>NO</td>" in body or "NO</td>" in body
    assert "−0.9998" in body or "-1" in body or "-0.9998" in body.replace("−", "-")
    assert "No coverage check" in body


def test_kernel_coverage_section_reads_each_check():
    """The report's kernel-misfit coverage tables come from the checks' own numbers: one
    table per correlation length, and the parameters within two binomial errors named."""
    from analysis.calibration.coverage import coverage
    from hazestudy.stages.report_intervals import kernel_coverage_html

    checks = [coverage(3, 11, mechanism="exponential", length_px=length) for length in (2.0, 4.0)]
    html = kernel_coverage_html(checks)
    assert html.count("<table") == 2
    for cov in checks:
        assert f"length {cov['length_px']:g} px" in html
    assert kernel_coverage_html(None) == "" and kernel_coverage_html([]) == ""


def test_emcee_coverage_counts_a_fixed_parameter_as_its_one_value():
    checks = [{"covered": {n: {"68": hit, "95": True} for n in coverage.COVERAGE_PARAMS}, "fixed": fixed,
               "converged": True} for hit, fixed in ((True, []), (False, ["n0"]), (True, []), (False, []))]
    emc = coverage.emcee_coverage(checks)
    assert emc["n"] == 4 and emc["fixed"] == {"mfp": 0, "delta": 0, "n0": 1}
    assert emc["coverage"]["mfp"]["68"]["p"] == 0.5 and emc["coverage"]["mfp"]["95"]["p"] == 1.0
    assert emc["coverage"]["mfp"]["68"]["se"] == pytest.approx(0.25)
    assert coverage.emcee_coverage([]) is None


def test_emcee_coverage_verdict_and_per_source():
    """The verdict is a rule on the numbers (nominal within two binomial errors of it), and the
    shipped intervals split by the field each replicate came from add up."""
    assert coverage.verdict(0.95, 0.95, 10) == "pass"
    assert coverage.verdict(0.5, 0.95, 40) == "under-covers"
    assert coverage.verdict(1.0, 0.6827, 100) == "over-covers"
    checks = [{"covered": {n: {"68": i % 2 == 0, "95": True} for n in coverage.COVERAGE_PARAMS}, "fixed": [],
               "not_identified": ["delta"] * (i == 1), "converged": True, "n_tau": 60.0, "source": i % 2}
              for i in range(6)]
    emc = coverage.emcee_coverage(checks, ["inside", "above"])
    assert emc["not_identified"] == {"mfp": 0, "delta": 1, "n0": 0}
    assert emc["per_source"]["inside"]["n"] == 3 and emc["per_source"]["inside"]["coverage"]["mfp"]["68"]["p"] == 1.0
    assert emc["per_source"]["above"]["coverage"]["mfp"]["68"]["p"] == 0.0
    assert emc["coverage"]["mfp"]["95"]["verdict"] == "pass"
    # the fits where delta was identified: every one but the second
    assert emc["identified_only"]["delta"]["68"]["n"] == 5 and emc["identified_only"]["mfp"]["68"]["n"] == 6
    assert emc["identified_only"]["delta"]["68"]["p"] == pytest.approx(3 / 5)
    assert emc["ridge_light"] is None  # no fit had a ridge


def test_ridge_light_coverage_counts_only_fits_with_a_ridge():
    checks = [{"covered": {n: {"68": False, "95": True} for n in coverage.COVERAGE_PARAMS}, "fixed": [],
               "converged": True, "ridge": None if i == 0 else {"depth_m": 10.0 * i, "covered": {"68": i > 1, "95": True}}}
              for i in range(4)]
    r = coverage.emcee_coverage(checks)["ridge_light"]
    assert r["68"]["n"] == 3 and r["68"]["p"] == pytest.approx(2 / 3) and r["95"]["p"] == 1.0
    assert r["median_depth_m"] == 20.0


def test_ridge_light_is_the_combination_the_chain_fixes():
    """Along the ridge log N0 = c + D delta the light at depth D is one value though N0 and
    delta each spread over a decade; without a free delta there is no ridge."""
    from analysis.calibration.summary import ridge_light

    class Space:
        names = ["delta", "n0"]
        index = {"delta": 0, "n0": 1}

        @staticmethod
        def natural(theta):
            return np.exp(theta)

    class Post:
        free = [0, 1]

        @staticmethod
        def full(chain):
            return np.atleast_2d(chain)

    rng = np.random.default_rng(3)
    delta = np.exp(rng.uniform(np.log(0.005), np.log(0.05), 2000))
    depth, light = 40.0, 0.3
    chain = np.log(np.column_stack([delta, light * np.exp(delta * depth)]))
    r = ridge_light(Space, Post, chain, chain[:1], [depth])["n0"]
    assert r["depth_m"] == depth and r["p2.5"] == pytest.approx(light) and r["p97.5"] == pytest.approx(light)
    assert r["map"] == pytest.approx(light)
    assert ridge_light(Space, Post, chain, chain[:1], [0.0]) == {}  # no positive slope: no ridge
    Post.free = [1]
    assert ridge_light(Space, Post, chain, chain[:1], [depth]) == {}


@pytest.mark.slow
def test_shipped_intervals_cover_at_nominal_under_independent_noise():
    """With no correlated misfit (amplitude 0: only independent noise) the intervals the
    calibration ships (full emcee fits) cover within two binomial errors of nominal, every
    chain converged to its stated number of autocorrelation times, nothing not identified."""
    res = coverage.coverage(6, 21, mechanism="exponential", amplitude=0.0, emcee_checks=6)
    emc = res["emcee_coverage"]
    assert emc["converged"] == 6 and emc["median_n_tau"] >= 50
    for name in coverage.COVERAGE_PARAMS:
        for level in ("68", "95"):
            assert emc["coverage"][name][level]["verdict"] == "pass", (name, level, emc["coverage"][name][level])
    assert res["pseudo_true_offset"] < 1e-6  # the known answer is the pseudo-true parameter
