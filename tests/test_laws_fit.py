"""The laws' fitting (analysis/laws/fit.py) on synthetic per-state values with a known law,
the table fallback, the design of the states (hazestudy/study/plan.py) and the stage on a
tiny preset."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.laws import features as F
from analysis.laws import fit as LF

TRUE = {"log_mfp_ratio": {"one": 0.2, "log_tau_h": 0.5},
        "log_delta_lambda": {"one": -1.0, "log_sigma_tr_lambda": 0.8},
        "log_n0_over_white": {"one": 0.1, "log_mu_sun": -0.3}}


def _states(n, rng, noise=0.02, truth=TRUE, degenerate_every=0):
    out = []
    for i in range(n):
        st = {"h": 100.0, "mfp": float(100.0 / math.exp(rng.uniform(math.log(3), math.log(100)))),
              "albedo": float(1 - math.exp(rng.uniform(math.log(1e-3), math.log(0.2)))),
              "g": float(rng.uniform(0, 0.85)), "sun_elevation": float(rng.uniform(5, 80))}
        st["eye_z"] = 100.0 * (1.0 + float(rng.uniform(0.05, 2.0)))  # the regime above: laws fit as given
        v = F.variables(st)
        y = np.array([sum(c * F.FEATURES[f].numpy(v)[0] for f, c in truth[t].items()) if isinstance(truth[t], dict)
                      else truth[t](v) for t in LF.TARGETS]) + rng.normal(0, noise, 3)
        cov = np.diag([1e-6] * 3)
        ident = {t: True for t in LF.TARGETS}
        if degenerate_every and i % degenerate_every == 0:
            # lambda and delta degenerate: only log delta + log lambda_fit (y_l + y_d) is measured
            u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
            cov = cov + 1e6 * np.outer(u, u)
            y = y + 3.0 * u  # far along the unmeasured direction
            ident = {"log_mfp_ratio": False, "log_delta_lambda": False, "log_n0_over_white": True}
        out.append({"state": st, "fit": {"channels": [0], "targets": {t: [float(y[k])] for k, t in enumerate(LF.TARGETS)},
                                         "covariance": cov.tolist(), "identified": ident}})
    return out


def test_joint_fit_recovers_a_known_law():
    states = _states(40, np.random.default_rng(1))
    res = LF.fit_regime(states, "above", 4, 3)
    for t, truth in TRUE.items():
        law = res["laws"][t]
        assert law["form"] == "loglinear"
        assert set(truth) <= set(law["features"]), (t, law["features"])
        coef = dict(zip(law["features"], law["coef"]))
        for f, c in truth.items():
            assert coef[f] == pytest.approx(c, abs=0.05), (t, f)
        assert law["heldout_rms"] < 0.05 and law["holds"]
    assert res["scatter_sd"] == pytest.approx(0.02, rel=0.5)


def test_degenerate_states_contribute_their_combination():
    """States that measure only y_lambda + y_delta... are moved far along the unmeasured
    direction: the law must not follow them there, and still recovers the truth."""
    states = _states(40, np.random.default_rng(2), degenerate_every=3)
    res = LF.fit_regime(states, "above", 4, 5)
    for t in ("log_mfp_ratio", "log_delta_lambda"):
        coef = dict(zip(res["laws"][t]["features"], res["laws"][t]["coef"]))
        assert coef["one"] == pytest.approx(TRUE[t]["one"], abs=0.1), t
        assert res["laws"][t]["left_out"] == list(range(0, 40, 3))
    # treating the shifted values as measured would bias the intercepts by about 3 / sqrt(2) / 3
    naive = [s for s in states]
    for s in naive:
        s["fit"]["covariance"] = np.diag([1e-6] * 3).tolist()
        s["fit"]["identified"] = {t: True for t in LF.TARGETS}
    bad = LF.fit_regime(naive, "above", 4, 5)["laws"]["log_mfp_ratio"]
    good = res["laws"]["log_mfp_ratio"]
    v = F.variables(states[1]["state"])
    want = sum(c * F.FEATURES[f].numpy(v)[0] for f, c in TRUE["log_mfp_ratio"].items())
    assert abs(LF.law_value(good, v)[0] - want) < 0.1
    assert abs(LF.law_value(bad, v)[0] - want) > 0.3


def test_table_fallback_where_no_loglinear_law_holds():
    truth = dict(TRUE)
    truth["log_n0_over_white"] = lambda v: float(np.where(np.log(v["tau_h"])[0] > math.log(20), 1.0, -1.0))
    states = _states(60, np.random.default_rng(3), truth=truth)
    law = LF.fit_regime(states, "above", 4, 7)["laws"]["log_n0_over_white"]
    assert law["form"] == "table"
    assert [a["feature"] for a in law["axes"]][0] == "log_tau_h"
    assert law["heldout_rms"] < law["alternative"]["heldout_rms"]
    # the table evaluates to the step on either side of it
    for tau, want in ((5.0, -1.0), (80.0, 1.0)):
        st = {"h": 100.0, "mfp": 100 / tau, "albedo": 0.99, "g": 0.5, "sun_elevation": 30.0, "eye_z": 99.0}
        assert LF.law_value(law, F.variables(st))[0] == pytest.approx(want, abs=0.35)


def test_inside_fits_the_light_at_the_eye():
    """Inside, the law is fitted for log(N(z_eye)/W) = log(N0/W) - delta lambda D; log(N0/W)
    is derived from it and the delta law, and reproduces the states' N0."""
    rng = np.random.default_rng(4)
    states = _states(40, rng)
    for s in states:  # put the eyes inside and make log(N(z_eye)/W) the simple law
        st = s["state"]
        st["eye_z"] = st["h"] - float(rng.uniform(0.3, 3.0)) * st["mfp"]
        v = F.variables(st)
        y = s["fit"]["targets"]
        y["log_n0_over_white"] = [0.1 - 0.3 * float(F.FEATURES["log_mu_sun"].numpy(v)[0])
                                  + float(v["eye_depth_mfp"][0]) * math.exp(y["log_delta_lambda"][0])]
    res = LF.fit_regime(states, "inside", 4, 3)
    assert res["laws"]["log_n0_over_white"]["form"] == "derived"
    eye = res["laws"][LF.EYE_TARGET]
    assert dict(zip(eye["features"], eye["coef"]))["log_mu_sun"] == pytest.approx(-0.3, abs=0.05)
    for s in states[:5]:
        got = LF.targets_at(res["laws"], F.variables(s["state"]))["log_n0_over_white"][0]
        assert got == pytest.approx(s["fit"]["targets"]["log_n0_over_white"][0], abs=0.15)


def test_law_params_per_channel():
    law = {"form": "loglinear", "features": ["one", "log_tau_h"], "coef": [0.1, 0.5]}
    st = {"h": 100.0, "mfp": [5.0, 10.0, 20.0], "albedo": 0.99, "g": 0.7, "sun_elevation": 45.0, "eye_z": 90.0}
    p = LF.law_params({"log_mfp_ratio": law}, st, fallback={"delta": 0.1, "n0": [1, 1, 1]})
    tau = 100.0 / np.array([5.0, 10.0, 20.0])
    assert np.allclose(p["mfp"], np.array([5.0, 10.0, 20.0]) * np.exp(0.1 + 0.5 * np.log(tau)))
    assert p["delta"] == 0.1 and p["a"] == 0.1


def test_design_is_seeded_and_physical():
    from hazestudy.study.plan import LAWS_DESIGN, laws_design

    a, b = laws_design(8, 5), laws_design(8, 5)
    assert a == b and laws_design(8, 6) != a
    for st in a["inside"]:
        assert 0 < st["eye_z"] < st["h"]
        lo, hi, _ = LAWS_DESIGN["inside"]["tau_h"]
        assert lo <= st["h"] / st["mfp"] <= hi * (1 + 1e-6)
    assert all(st["eye_z"] > st["h"] for st in a["above"])


TINY_LAWS = {"name": "tiny-laws", "seed": 7, "render": {"spp": 4, "passes": 3, "width": 12, "height": 12},
             "scenes": {"inside": {"kind": "inside"}},
             "laws": {"states": 4, "seed": 3, "size": {"width": 12, "height": 12}, "max_pixels": 60, "folds": 2,
                      "corrected": ["twostream"]}}


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")
def test_stage_on_a_tiny_preset(tmp_path):
    from hazestudy.infra.progress import Progress
    from hazestudy.stages import Context, references
    from hazestudy.stages.laws import laws, laws_file
    from hazestudy.study.plan import study_from_dict

    study = study_from_dict(json.loads(json.dumps(TINY_LAWS)), source="tests/tiny-laws")
    assert sum(j.group == "laws" for j in study.jobs) == 8
    study.jobs[:] = [j for j in study.jobs if j.group == "laws"]
    ctx = Context(study=study, out=tmp_path, progress=Progress())
    references.references(ctx)
    references.geometry(ctx)
    laws(ctx)
    doc = json.loads(laws_file(tmp_path).read_text())
    assert doc == json.loads(json.dumps(ctx.numbers["laws"]))
    for regime in ("inside", "above"):
        r = doc["regimes"][regime]
        assert r["n_states"] == 4 and len(r["states"]) == 4
        for s in r["states"]:
            assert set(s["error_de00"]) >= {"paper_fit", "paper_law", "paper_law_heldout", "twostream"}
            assert set(s["variables"]) == set(F.VARIABLES)
        for t in LF.TARGETS:
            assert r["targets"][t]["form"] in ("loglinear", "table", "none", "derived")
        assert (r["targets"]["log_n0_over_white"]["form"] == "derived") == (regime == "inside")
    assert doc["cost"]["n_states"] == 8
    # the document is what `hazestudy params` reads, and it gives the parameters the stage scored
    from analysis.laws.evaluate import evaluate

    for regime in ("inside", "above"):
        for s in doc["regimes"][regime]["states"]:
            if s["law_params"].get("clipped_to_prior"):
                continue
            lp = evaluate(doc, s["state"])
            np.testing.assert_allclose(lp.mfp_m, s["law_params"]["mfp"], rtol=1e-9)
            np.testing.assert_allclose(lp.n0, s["law_params"]["n0"], rtol=1e-9)
    from hazestudy.stages.report_laws import laws_section

    anchor, title, html = laws_section(ctx, ctx.numbers)
    assert anchor == "laws" and "8 haze states (4 per regime)" in html
    assert f"{doc['regimes']['inside']['error_summary']['paper_fit']['median_of_medians']:.3g}" in html


def _derived_document():
    from laws_fixture import laws_document

    doc = laws_document()
    t = doc["regimes"]["inside"]["targets"]
    t[LF.EYE_TARGET] = t.pop("log_n0_over_white")
    t["log_n0_over_white"] = dict(LF.EYE_DERIVED)
    return doc


def test_the_derived_form_is_evaluated_as_the_fit_evaluates_it():
    from analysis.laws.evaluate import LawsError, evaluate

    doc = _derived_document()
    st = {"h": 100.0, "mfp": [20.0, 25.0, 30.0], "albedo": [0.9] * 3, "g": 0.7, "sun_elevation": 45.0, "eye_z": 40.0}
    lp = evaluate(doc, st)
    want = LF.targets_at(doc["regimes"]["inside"]["targets"], F.variables(st))["log_n0_over_white"]
    np.testing.assert_allclose(lp.targets["log_n0_over_white"], want, rtol=1e-12)
    p = LF.law_params(doc["regimes"]["inside"]["targets"], st)
    np.testing.assert_allclose(p["n0"], lp.n0, rtol=1e-12)
    np.testing.assert_allclose(p["mfp"], lp.mfp_m, rtol=1e-12)
    assert p["delta"] == pytest.approx(lp.delta_per_m, rel=1e-12)
    doc["regimes"]["inside"]["targets"]["log_n0_over_white"]["expression"] = "something else"
    with pytest.raises(LawsError, match="expression"):
        evaluate(doc, st)
    doc = _derived_document()
    del doc["regimes"]["inside"]["targets"][LF.EYE_TARGET]
    with pytest.raises(LawsError, match="log_n_eye_over_white"):
        evaluate(doc, st)


def test_the_derived_form_in_glsl_matches_numpy(ctx):
    from test_glsl_laws import _compare

    doc = _derived_document()
    # the random states reach 250 lambda deep: a modest delta law keeps exp(delta lambda depth) in float32
    doc["regimes"]["inside"]["targets"]["log_delta_lambda"] = {"form": "loglinear", "features": ["one", "g"],
                                                               "coef": [-2.5, 0.5]}
    _compare(ctx, doc)
