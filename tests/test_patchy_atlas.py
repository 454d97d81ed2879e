"""The patchy-haze atlas as a stage (:func:`hazestudy.stages.patchy_atlas.patchy_atlas`): skipped
without a block; with a tiny one (three fields, 8 x 8 px) its numbers have the shape the report
reads, a rerun reuses them and renders nothing, and the report's tables render with every
number in them read from the numbers; the noise-net verdicts on synthetic images."""

from __future__ import annotations

import io
import json
import re

import numpy as np
import pytest

from analysis import patchy_score as PS
from analysis.report import fmt
from hazestudy.infra import paths
from hazestudy.infra.progress import Progress
from hazestudy.stages import Context
from hazestudy.stages.patchy_atlas import REALISTIC, patchy_atlas
from hazestudy.stages.report_patchy import patchy_html, patchy_sentence
from hazestudy.study.plan import load_study, study_from_dict


def _ctx(out, block=None):
    raw = {"name": "t", "seed": 3, "render": {"spp": 1, "passes": 2, "width": 4, "height": 4},
           "scenes": {"a": {"kind": "inside"}}, **({"patchy_atlas": block} if block else {})}
    return Context(study=study_from_dict(raw), out=out, progress=Progress(io.StringIO()))


def test_without_a_block_the_stage_is_skipped(tmp_path):
    ctx = _ctx(tmp_path)
    patchy_atlas(ctx)
    assert "patchy_atlas" not in ctx.numbers and "skipped" in ctx.progress.stream.getvalue()
    assert patchy_html(None, {}) == ""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, mi):
    ctx = _ctx(tmp_path_factory.mktemp("results"), load_study("quick").patchy_atlas)  # the quick preset's block
    patchy_atlas(ctx)
    return ctx


@pytest.mark.slow
def test_tiny_block_numbers_reuse_and_report(tiny):
    n = tiny.numbers["patchy_atlas"]
    st = n["settings"]
    assert [r["kind"] for r in n["rows"]] == ["uniform", "lognormal", REALISTIC]
    uniform, logn, real = n["rows"]
    assert uniform["cv"] == 0 and logn["cv"] == pytest.approx(st["cvs"][0], rel=0.2)
    assert logn["length_in"]["transport_mfp"] == pytest.approx(1.0, rel=0.4)  # the target, up to sampling
    for r in n["rows"]:
        assert set(r["net"]["pixel"]) == set(PS.SCORED) and 0 < r["noise_median"] < 1
        assert r["cpu_s"] > 0 and r["converged_cpu_s"] > r["cpu_s"]
        for v in r["net"]["pixel"].values():
            assert v["verdict"] in (PS.HOLDS, PS.BREAKS, PS.UNDECIDED) and v["rms_excess"] >= 0
    # CV 0: the mean-fed twostream and the patchy methods are one and the same image
    u = uniform["net"]["pixel"]
    assert u["effective"]["e2"] == pytest.approx(u["twostream"]["e2"], rel=1e-6, abs=1e-9)
    assert u["column"]["e2"] == pytest.approx(u["twostream"]["e2"], rel=1e-3, abs=1e-6)
    assert set(n["summary"]["inside"]["pixel"]["table"]) == {"transport", REALISTIC}
    # the quick block's estimator renders the uniform field (max_cv 0), the path tracer checks it
    assert [r["reference_engine"] for r in n["rows"]] == ["perturbation", "mitsuba", "mitsuba"]
    assert n["reference_engine"] == "mixed" and n["check"]["n"] == 1 and "pathtraced" not in logn
    assert uniform["pathtraced"]["agreement"]["verdict"] != "DISAGREE" and uniform["pathtraced"]["passes"] == 6
    assert {"patchy_inside", "patchy_strip_inside"} <= set(tiny.figures)

    # a rerun reuses the numbers on disk and renders nothing
    again = Context(study=tiny.study, out=tiny.out, progress=Progress(io.StringIO()))
    patchy_atlas(again)
    said = again.progress.stream.getvalue()
    assert again.numbers["patchy_atlas"]["digest"] == n["digest"] and "reusing" in said and "render" not in \
        said.replace("reusing the patchy", "")
    assert (paths.cache_dir(tiny.out) / "patchy_atlas.json").is_file()

    # without the stage's numbers the renders are reused, and their measured cost kept
    (paths.cache_dir(tiny.out) / "patchy_atlas.json").unlink()
    third = Context(study=tiny.study, out=tiny.out, progress=Progress(io.StringIO()))
    patchy_atlas(third)
    assert [r["cpu_s"] for r in third.numbers["patchy_atlas"]["rows"]] == [r["cpu_s"] for r in n["rows"]]
    assert {r["cost_source"] for r in n["rows"]} == {"process"} and "wrote" not in third.progress.stream.getvalue()

    # the report: a table per scope, the sentence, every number in a cell from the numbers
    html = patchy_html(tiny, n)
    assert html.count("<table>") == 2 and "CPU-s" in html
    assert "Patchy haze" in patchy_sentence(n)
    values = []
    json.loads(json.dumps(n), parse_float=lambda t: values.append(float(t)), parse_int=lambda t: values.append(int(t)))
    known = {fmt(v) for v in values}
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", html)
    numeric = [c for c in cells if re.fullmatch(r"[−-]?[0-9][0-9.e+−-]*", c)]
    assert numeric and not sorted({c for c in numeric if c not in known})


def test_noise_net_verdicts():
    """A method off by 10 % holds within 20 % and breaks at 5 % when the reference's noise is
    small; with noise of 30 % per pixel the same error is undecided at 5 %; an exact method's
    excess is the noise's scatter about zero."""
    rng = np.random.default_rng(1)
    truth = np.ones((32, 32, 3))
    mask = np.ones((32, 32), bool)
    for sd, tol, want in ((0.01, 0.2, PS.HOLDS), (0.01, 0.05, PS.BREAKS), (0.3, 0.05, PS.UNDECIDED)):
        ref = truth + sd * rng.standard_normal((32, 32, 1))
        var = np.full_like(truth, sd * sd)
        out = PS.noise_net({"m": 1.1 * truth, "exact": truth}, ref, var, mask, 8, tol)
        assert out["pixel"]["m"]["verdict"] == want, (sd, tol, out["pixel"]["m"])
        if sd == 0.01:
            assert out["pixel"]["m"]["rms_excess"] == pytest.approx(0.1, rel=0.05)
            assert out["pixel"]["exact"]["rms_excess"] < 0.01 and out["area"]["m"]["n"] == 16


def test_the_paper_takes_the_laws_parameters_at_the_mean_state():
    """With laws, the paper's parameters are the laws' at the view's mean state (what
    ``hazestudy params`` prints for it); without, its physical set, said so."""
    from analysis.laws.evaluate import evaluate
    from hazestudy.scenes import resolve
    from hazestudy.study.patchy_atlas import paper_params
    from laws_fixture import laws_document

    p = resolve("inside", {"target_rows": 0, "h": 100, "mfp": 20, "albedo": 0.9, "g": 0.7, "sun_elevation": 45,
                           "eye_z": 20}).params
    doc = laws_document()
    params, rec = paper_params(doc, p)
    want = evaluate(doc, p).haze_params()
    assert rec["source"] == "laws" and rec["regime"] == "inside"
    assert params.as_dict()["mfp"] == pytest.approx(want["mfp"]) and params.delta == pytest.approx(want["delta"])
    none, rec = paper_params(None, p)
    assert none is None and rec["source"] == "physical" and "no laws" in rec["why"]
