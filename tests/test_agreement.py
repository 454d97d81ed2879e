"""The agreement stage on a tiny study: the panels' effect measured with and without them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hazestudy import stages
from hazestudy.infra import paths
from hazestudy.infra.progress import Progress
from hazestudy.stages import agreement, references
from hazestudy.study.plan import study_from_dict

TINY_PANELS = {
    "name": "tiny-panels",
    "seed": 11,
    "render": {"spp": 4, "passes": 3, "width": 8, "height": 8},
    "scenes": {},
    "agreement": {"render_settings": {"spp": 8, "passes": 4, "width": 12, "height": 8},
                  "cases": [{"name": "with", "kind": "inside", "set": {"target_albedo": 0.0}},
                            {"name": "without", "kind": "inside", "set": {"target_albedo": 0.0, "target_rows": 0}}]},
}


@pytest.fixture(scope="module")
def panel_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    study = study_from_dict(json.loads(json.dumps(TINY_PANELS)), source="tests/tiny-panels")
    ctx = stages.Context(study=study, out=out, progress=Progress())
    references.references(ctx)
    references.geometry(ctx)
    agreement.agreement(ctx)
    return ctx


def test_the_pair_is_found_and_measured(panel_run):
    ctx = panel_run
    effects = ctx.numbers["agreement"]["panel_effect"]
    assert len(effects) == 1
    e = effects[0]
    assert (e["with"], e["without"]) == ("agreement/with", "agreement/without")
    assert e["passes"] == 4 and e["panel_pixels"] > 0 and e["pixels"] > 0
    # sky and ground off the panels, in both images: fewer than the film, as many as the bare image has off them
    assert e["pixels"] + e["panel_pixels"] <= 12 * 8
    for key in ("with_vs_disort", "without_vs_disort"):
        assert e[key]["pixels"] == e["pixels"]
        assert np.isfinite(e[key]["mean_rel_diff"])
    assert e["without_vs_disort_all_pixels"]["pixels"] >= e["pixels"]
    assert np.isfinite(e["with_minus_without_rel"]) and e["with_minus_without_rel_se"] > 0


def test_the_difference_uses_the_shared_seeds(panel_run):
    """The with-minus-without variance comes from the per-pass differences: the two renders
    share their seeds, so it is smaller than the sum of the two variances would say."""
    ctx = panel_run
    e = ctx.numbers["agreement"]["panel_effect"][0]
    (lw, mw), (lb, mb) = ctx.read(e["with"]), ctx.read(e["without"])
    _, var_w, p_w, _ = agreement._channel_mean(lw, mw)
    _, var_b, p_b, _ = agreement._channel_mean(lb, mb)
    d = p_w - p_b
    det = np.nanmean(ctx.read("disort:" + e["without"])[0][""], -1)
    sel = agreement.panel_effects(ctx)[1][0]["sel"]
    n = sel.sum()
    np.testing.assert_allclose(e["with_minus_without_rel"], np.mean(d.mean(0)[sel] / det[sel]), rtol=1e-12)
    shared = np.sqrt(np.sum(d.var(0, ddof=1)[sel] / len(d) / det[sel] ** 2)) / n
    np.testing.assert_allclose(e["with_minus_without_rel_se"], shared, rtol=1e-12)
    assert shared < np.sqrt(np.sum((var_w + var_b)[sel] / det[sel] ** 2)) / n


def test_the_figure_and_the_cause_quote_the_measurement(panel_run):
    ctx = panel_run
    path = ctx.figures["panel_effect"][0]
    assert path.exists() and path.parent == paths.report_dir(ctx.out)
    e = ctx.numbers["agreement"]["panel_effect"][0]
    text = agreement.cause(e["with_vs_disort"], True, ctx.specs[e["with"]].params, e)
    assert "likely" not in text and f"{e['with_minus_without_rel']:+.2%}" in text


def _passes(rng, K, shape, bias=0.0, skewed=False):
    """K passes per pixel: each the mean of 4 draws, lognormal (skewed, mean 1) or normal."""
    if skewed:
        s = 1.5
        draws = rng.lognormal(-s * s / 2, s, size=(K, 4) + shape)
    else:
        draws = rng.normal(1.0, 1.0, size=(K, 4) + shape)
    return draws.mean(1) + bias


def test_pass_diagnostics_tell_a_bias_from_skewed_passes():
    """A bias doubles the chi^2 excess when passes are merged; skewed passes (exact mean) give
    an excess that shrinks when they are merged; Gaussian unbiased passes give none."""
    rng = np.random.default_rng(3)
    shape, det = (40, 50), np.ones((40, 50))
    exact = np.ones(shape, bool)
    biased = agreement.pass_diagnostics(_passes(rng, 16, shape, bias=0.12), det, exact)
    skewed = agreement.pass_diagnostics(_passes(rng, 16, shape, skewed=True), det, exact)
    clean = agreement.pass_diagnostics(_passes(rng, 16, shape), det, exact)
    assert biased["signature"] == "bias" and biased["chi2_half_double_spp"] > biased["chi2_half"] > 1.1
    assert skewed["signature"] == "variance" and skewed["chi2_half"] > skewed["chi2_half_double_spp"]
    assert skewed["chi2_half"] > 1.1 and skewed["pass_skewness_median"] > 0.5
    assert abs(clean["chi2_half"] - 1) < 0.1 and abs(clean["pass_skewness_median"]) < 0.2
    assert agreement.pass_diagnostics(_passes(rng, 6, shape), det, exact) == {}  # 3 per half: no expectation


def test_cause_names_skewed_passes_only_without_a_bias():
    stat = {"no_bias": True, "mean_rel_diff": 0.001, "mean_rel_diff_se": 0.002, "median_z": -0.1, "robust_chi2": 1.0,
            "passes": 16, "passes_test": {"signature": "variance", "chi2_half": 1.4, "chi2_half_double_spp": 1.1,
                                          "half_passes": 8, "pass_skewness_median": 1.0}}
    assert agreement.cause(stat, False, {}).startswith("skewed per-pass estimates, not a bias")
    assert not agreement.cause({**stat, "no_bias": False}, False, {}).startswith("skewed")
    biased = {**stat, "passes_test": {**stat["passes_test"], "signature": "bias", "chi2_half_double_spp": 1.8}}
    assert agreement.cause(biased, False, {}).startswith("a bias's signature")
