"""The intervals the calibration ships, recalibrated on the coverage check
(analysis/calibration/recalibration.py): the split-conformal level, its held-out scores, the
intervals it puts into a fit, and where the report and recommended.json read them."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from analysis.calibration import calibrate, coverage, recalibration as RC
from analysis.calibration.coverage import verdict
from analysis.calibration.synthetic import synthetic_dataset, true_params
from hazestudy.stages.recommended import interval_basis, shipped
from hazestudy.stages.report_intervals import recalibrated_html

pytestmark = pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")


def _check(u: dict, source=None, ridge=None, m: float = 0.5) -> dict:
    """A check fit whose answer sits at posterior CDF ``u[name]`` and its MAP at ``m``."""
    return {"pit": {k: {"truth": v, "map": m} for k, v in u.items()},
            "ridge": None if ridge is None else {"pit": {"truth": ridge, "map": m}, "depth_m": 50.0},
            "source": source}


def test_the_score_is_the_probability_of_the_smallest_interval_about_the_map_holding_the_truth():
    assert RC.anchored_score(0.5, 0.5) == 0.0
    assert RC.anchored_score(0.1, 0.5) == pytest.approx(0.8)  # symmetric: |2u - 1|
    assert RC.anchored_score(0.9, 0.5) == pytest.approx(0.8)
    # a MAP at the posterior's 90 % point: below it the interval spends 0.9 c, above it 0.1 c
    assert RC.anchored_score(0.45, 0.9) == pytest.approx(0.5)
    assert RC.anchored_score(0.95, 0.9) == pytest.approx(0.5)
    assert RC.anchored_score(1.0, 1.0) == 0.0 and RC.anchored_score(0.0, 0.0) == 0.0
    assert RC.score({"pit": {"mfp": None}}, "mfp") is None and RC.score({"ridge": None}, "ridge") is None


def test_pit_counts_the_samples_below_and_half_the_ties():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert coverage.pit(x, 2.5) == 0.5
    assert coverage.pit(x, 2.0) == pytest.approx(1.5 / 4)
    assert coverage.pit(x, 0.0) == 0.0 and coverage.pit(x, 9.0) == 1.0


def test_conformal_level_is_the_order_statistic_and_says_when_too_few_fits():
    scores = [0.1 * k for k in range(1, 10)]  # 9 fits
    lv = RC.conformal_level(scores, 0.6827)
    assert lv["k"] == 7 and lv["c"] == pytest.approx(0.7) and lv["reachable"]
    lv = RC.conformal_level(scores, 0.95)  # ceil(0.95 * 10) = 10 > 9
    assert lv == {"c": 1.0, "k": 10, "n": 9, "reachable": False}
    assert RC.conformal_level([None, None], 0.5)["n"] == 0


def test_levels_widen_an_overconfident_posterior_and_narrow_an_underconfident_one():
    """PITs from posteriors half as wide as the truth's scatter pile up at 0 and 1: the level
    for 68 % rises above 0.68; from posteriors twice as wide they pile at 0.5: it falls."""
    from math import erf, sqrt
    rng = np.random.default_rng(0)
    z = rng.standard_normal(400)
    cdf = np.vectorize(lambda x: 0.5 * (1 + erf(x / sqrt(2))))
    over = [_check({"mfp": u}) for u in cdf(2.0 * z)]  # posterior sd half the error's
    under = [_check({"mfp": u}) for u in cdf(0.5 * z)]
    c_over = RC.levels(over)["mfp"]["68"]["c"]
    c_under = RC.levels(under)["mfp"]["68"]["c"]
    # |2 Phi(k z) - 1| <= c  <=>  |z| <= Phi^-1((1 + c) / 2) / k: the 68 % point of |z| is 1
    assert c_over == pytest.approx(erf(2.0 / sqrt(2)), abs=0.03)
    assert c_under == pytest.approx(erf(0.5 / sqrt(2)), abs=0.04)
    # in-sample the levels cover at least nominal, by construction
    for checks in (over, under):
        table = RC.levels(checks)
        cov = RC.coverage_at(checks, table)["mfp"]
        assert cov["68"]["p"] >= 0.6827 and cov["95"]["p"] >= 0.95


def test_minimum_passing_coverage_is_the_verdicts_edge():
    for lv, n in (("68", 18), ("95", 24), ("95", 50)):
        edge = RC.minimum_passing(lv, n)
        assert verdict(edge + 1e-9, RC.nominal(lv), n) == "pass" and verdict(edge - 1e-9, RC.nominal(lv), n) == "under-covers"


def test_held_out_scores_each_field_at_the_other_fields_levels():
    """Field 0's posteriors are calibrated, field 1's overconfident: levels set on field 1
    over-cover field 0 and levels set on field 0 under-cover field 1; pooled, the counts add."""
    from math import erf, sqrt
    rng = np.random.default_rng(1)
    cdf = np.vectorize(lambda x: 0.5 * (1 + erf(x / sqrt(2))))
    checks = ([_check({"delta": u}, 0) for u in cdf(rng.standard_normal(60))]
              + [_check({"delta": u}, 1) for u in cdf(3.0 * rng.standard_normal(60))])
    out = RC.held_out(checks, ["calm", "wild"])
    assert out["per_source"]["calm"]["delta"]["68"]["verdict"] == "over-covers"
    assert out["per_source"]["wild"]["delta"]["68"]["verdict"] == "under-covers"
    pooled = out["pooled"]["delta"]["68"]
    assert pooled["n"] == 120
    want = (out["per_source"]["calm"]["delta"]["68"]["p"] + out["per_source"]["wild"]["delta"]["68"]["p"]) / 2
    assert pooled["p"] == pytest.approx(want)
    assert RC.held_out(checks, None) is None  # unnamed fields: nothing to leave out
    assert RC.held_out([c for c in checks if c["source"] == 0], ["calm", "wild"]) is None


def test_apply_puts_the_recalibrated_interval_beside_the_posterior_quantiles():
    rng = np.random.default_rng(2)
    values = np.exp(rng.normal(np.log(0.02), 0.1, 200_000))
    n0 = np.exp(rng.normal(np.log(0.3), 0.2, 200_000))
    result = {"params": {"delta": {"map": 0.02, "fixed": False}, "mfp": {"map": 4.0, "fixed": True},
                         "a": {"map": 0.3, "fixed": True}, "n0": {"map": 0.3, "fixed": False}},
              "ridge_light": {"n0": {"depth_m": 20.0, "map": 0.3 * np.exp(-0.02 * 20.0)}}}
    table = {"delta": {"68": {"c": 0.9}, "95": {"c": 0.99}}, "mfp": {"68": {"c": 0.5}, "95": {"c": 0.9}},
             "ridge": {"68": {"c": 0.6827}, "95": {"c": 0.95}}}
    RC.apply(result, {"names": ["delta", "n0"], "values": np.stack([values, n0], axis=1)}, table)
    lo, hi = result["params"]["delta"]["calibrated"]["68"]
    assert np.mean(values < lo) == pytest.approx(0.05, abs=2e-3) and np.mean(values > hi) == pytest.approx(0.05, abs=2e-3)
    assert result["params"]["delta"]["calibrated_level"] == {"68": 0.9, "95": 0.99}
    assert result["params"]["mfp"]["calibrated"]["95"] == [4.0, 4.0]  # a fixed parameter: its one value
    assert "calibrated" not in result["params"]["a"] and "calibrated" not in result["params"]["n0"]  # no level
    light = n0 * np.exp(-values * 20.0)
    lo, hi = result["ridge_light"]["n0"]["calibrated"]["68"]
    assert np.mean((light >= lo) & (light <= hi)) == pytest.approx(0.6827, abs=3e-3)
    # a skewed posterior: the interval holds the MAP and spends its probability in proportion
    skew = rng.exponential(1.0, 400_000)
    res2 = {"params": {"delta": {"map": 0.05, "fixed": False}}}
    RC.apply(res2, {"names": ["delta"], "values": skew[:, None]}, {"delta": {"68": {"c": 0.5}, "95": {"c": 0.9}}})
    lo, hi = res2["params"]["delta"]["calibrated"]["68"]
    m = np.mean(skew < 0.05)
    assert lo < 0.05 < hi
    assert np.mean(skew < lo) == pytest.approx(0.5 * m, abs=2e-3)
    assert np.mean(skew > hi) == pytest.approx((1 - m) * 0.5, abs=2e-3)
    # a MAP beyond every sample (or a level of 0) still lies inside its own interval
    assert RC.interval(skew, 0.0, 0.05)[0] <= 0.05 <= RC.interval(skew, 0.0, 0.05)[1]
    assert RC.interval(skew, 0.5, -1.0)[0] == -1.0 and RC.interval(skew, 0.5, 99.0)[1] == 99.0
    entry = result["params"]["delta"] | {"median": 0.02, "p16": 0.0, "p84": 1.0}
    assert shipped(entry, "68") == tuple(entry["calibrated"]["68"])
    assert shipped({"p16": 1.0, "p84": 2.0}, "68") == (1.0, 2.0)  # no recalibration: the posterior's own
    assert "delta 0.9 (shipped as 68 %)" in interval_basis({"delta": entry}) and "own" in interval_basis({"x": {}})


def test_calibrate_ships_recalibrated_intervals_and_the_report_scores_them_held_out():
    """End to end on a tiny problem: two named fields, the check's emcee fits, the levels, the
    held-out table and every fit's recalibrated intervals; the report section reads them."""
    rng = np.random.default_rng(4)
    truth = true_params()
    sets = [synthetic_dataset(kind, truth, rng, shape=(12, 12), key=kind) for kind in ("inside", "above_down")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(sets, seed=3, max_pixels=60, burn=20, max_steps=60, check_every=30,
                        coverage_replicates=6, coverage_emcee_checks=6, coverage_mechanism="study")
    json.dumps(res)
    cov = res["coverage"]
    assert cov["source_names"] == ["inside", "above_down"]
    assert all(c["pit"]["delta"] is None or 0.0 <= c["pit"]["delta"]["truth"] <= 1.0 for c in cov["emcee_check"])
    rec = cov["emcee_coverage"]["recalibrated"]
    assert set(rec["levels"]) >= {"mfp", "delta", "n0"}
    assert rec["levels"]["delta"]["95"]["reachable"] is False  # 6 fits cannot set a 95 % level
    # the posterior's own interval about the MAP at the nominal probability, scored on the same fits
    own = rec["own_about_map"]["delta"]["68"]
    want = np.mean([RC.score(c, "delta") <= RC.nominal("68") for c in cov["emcee_check"]
                    if RC.score(c, "delta") is not None])
    assert own["p"] == pytest.approx(want)
    for fit in [*res["scenes"].values(), res["joint"]]:
        d = fit["params"]["delta"]
        assert d["calibrated"]["68"][0] <= d["map"] <= d["calibrated"]["68"][1] and d["calibrated_level"]["95"] == 1.0
    html = recalibrated_html(cov, None)
    assert "recalibrated on the check" in html and "held out by field" in html
    assert "posterior's own interval about the MAP at the nominal probability" in html
    assert "each field alone" in html and "Where the levels were set" in html and "What the test can see" in html
    assert "No recalibration" in recalibrated_html({"emcee_coverage": {}}, None)


def test_the_caveat_names_a_field_whose_held_out_intervals_under_cover():
    from hazestudy.stages.report_sections import coverage_caveat

    def table(p68, p95, n):
        return {lv: {"p": p, "n": n, "verdict": verdict(p, RC.nominal(lv), n)} for lv, p in (("68", p68), ("95", p95))}
    good = {"delta": table(0.70, 0.96, 50)}
    rec = {"held_out": {"pooled": good, "per_source": {"a": {"delta": table(0.7, 0.95, 20)},
                                                       "b": {"delta": table(0.7, 0.70, 20)}}}}
    n = {"calibration": {"coverage": {"nominal": {"68": RC.nominal("68"), "95": 0.95},
                                      "emcee_coverage": {"recalibrated": rec}}}}
    text = coverage_caveat(n)
    assert "none under-covers" in text  # pooled
    assert "1 of 4 cells under-cover" in text and "the b field's misfit held out" in text and "the a field" not in text
    rec["held_out"]["per_source"]["b"] = {"delta": table(0.7, 0.95, 20)}
    assert "none of 4 cells under-covers" in coverage_caveat(n)
    rec["held_out"]["pooled"] = {"delta": table(0.5, 0.96, 50)}
    assert "UNDER-COVERS" in coverage_caveat(n)


def test_a_fit_outside_the_checks_problem_is_named_with_why():
    from hazestudy.stages.coverage import outside_domain
    cov = {"kind": "inside", "emcee_check": [{"weight": 0.02, "not_identified": ["n0"]},
                                             {"weight": 0.2, "not_identified": []}]}
    fit = {"kind": "inside", "convergence": {"converged": True}, "not_identified": ["n0"],
           "params": {"delta": {}}, "misfit": {"per_dataset": {"inside": {"linear": {"weight": 0.05}}}}}
    assert outside_domain("inside", fit, cov) == []  # N0 unidentified in a check fit too
    fit |= {"kind": "above", "convergence": {"converged": False}, "not_identified": ["mfp"],
            "params": {"delta": {"at_prior_bound": True}, "mfp": {"map": 0.1, "fixed": False}},
            "misfit": {"per_dataset": {"x": {"linear": {"weight": 0.001}}}}}
    why = " ".join(outside_domain("above", fit, cov))
    for part in ("above geometry", "step cap", "lambda not identified", "interval of delta reaching a prior bound",
                 "MAP of mfp on a prior bound", "weight 0.001"):
        assert part in why, part
    assert "joint fit" in outside_domain("joint", {"kind": "a+b"}, cov)[0]
    assert outside_domain("inside", fit, {"kind": "inside"}) == []  # no check fits: nothing to compare


def test_the_chance_of_a_miss_is_the_binomial_tail_below_the_verdicts_edge():
    from hazestudy.stages.coverage import miss_chance
    from scipy.stats import binom
    for lv, n in (("95", 18), ("68", 24), ("95", 8)):
        edge = RC.minimum_passing(lv, n)
        want = sum(binom.pmf(x, n, RC.nominal(lv)) for x in range(n + 1) if x / n < edge)
        assert miss_chance(lv, n) == pytest.approx(want)
    assert 0.05 < miss_chance("95", 18) < 0.07  # the discrete tail, not the normal 0.023
