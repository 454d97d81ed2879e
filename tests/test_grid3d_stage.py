"""The 3-D check as a stage of the study (:func:`hazestudy.stages.references.grid3d_validation`):
skipped without a ``grid3d`` block; with a tiny one its numbers have the shape the report
reads, they are reused on a rerun, and the report's tables render from them with every
number in them read from the numbers."""

from __future__ import annotations

import io
import json
import re

import pytest

from analysis.report import fmt
from hazestudy.checks import grid3d, suite3d
from hazestudy.infra import paths
from hazestudy.infra.progress import Progress
from hazestudy.stages import Context
from hazestudy.stages.references import grid3d_validation
from hazestudy.stages.report_grid3d import flux_sum, grid3d_html, grid3d_sentence
from hazestudy.study.plan import study_from_dict

#: The smallest block that exercises every part: one kind, one file case (a cheap grid),
#: the cheapest perturbation (re-renders the haze side), a flux balance with its control.
TINY = {"spp": 4, "passes": 6, "film": 8, "kinds": ["inside"], "cases": ["step"], "perturbations": ["haze_albedo"],
        "flux": {"spp": 16, "passes": 2, "control_albedo": 0.5}}


def _ctx(tmp_path, block=None):
    raw = {"name": "t", "seed": 3, "render": {"spp": 1, "passes": 2, "width": 4, "height": 4},
           "scenes": {"a": {"kind": "inside"}}, **({"grid3d": block} if block else {})}
    return Context(study=study_from_dict(raw), out=tmp_path, progress=Progress(io.StringIO()))


def test_without_a_block_the_stage_is_skipped(tmp_path):
    ctx = _ctx(tmp_path)
    grid3d_validation(ctx)
    assert "grid3d" not in ctx.numbers and "skipped" in ctx.progress.stream.getvalue()
    assert grid3d_html({}) == ""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, mi):
    ctx = _ctx(tmp_path_factory.mktemp("results"), TINY)
    grid3d_validation(ctx)
    return ctx


@pytest.mark.slow
def test_tiny_block_numbers_reuse_and_report(tiny):
    g = tiny.numbers["grid3d"]
    assert [(r["kind"], r["case"], r["perturb"]) for r in g["rows"]] == [("inside", "step", None)]
    assert [(r["kind"], r["case"], r["perturb"]) for r in g["power"]] == [("inside", "step", "haze_albedo")]
    row = g["rows"][0]
    assert row["passes"] == TINY["passes"] and row["pixels"] <= TINY["film"] ** 2
    assert set(row["seconds"]) == {"haze", "cpp"} and "sampling_error" not in row  # a file case: none
    assert g["seeds"]["cpp"] == g["seeds"]["haze"] + grid3d.CPP_SEED_OFFSET
    assert set(g["flux"]) == {"haze", "cpp", "control"} and g["flux"]["control"]["albedo"] == 0.5
    for b in g["flux"].values():
        assert b["sum"] == pytest.approx(b["R"] + b["T"] + b["S"]) and b["sum_se"] > 0
    progress = tiny.progress.stream.getvalue()
    assert "[1/1] inside / step:" in progress and "power: haze_albedo" in progress

    # a rerun reuses the numbers on disk
    again = Context(study=tiny.study, out=tiny.out, progress=Progress(io.StringIO()))
    grid3d_validation(again)
    assert again.numbers["grid3d"]["digest"] == g["digest"] and "reusing" in again.progress.stream.getvalue()
    assert (paths.cache_dir(tiny.out) / "grid3d.json").is_file()

    # the report: three tables (agreement, power, flux) and the sentence, every number from g
    html = grid3d_html(g)
    assert html.count("<table>") == 3 and grid3d_sentence(g) in html
    values = []  # every number in g, collected by the JSON parser
    json.loads(json.dumps(g), parse_float=lambda t: values.append(float(t)), parse_int=lambda t: values.append(int(t)))
    known = {fmt(v) for v in values} | {flux_sum(v) for v in values}
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", html)
    numeric = [c for c in cells if re.fullmatch(r"[−-]?[0-9][0-9.e+−-]*", c)]
    assert numeric and not sorted({c for c in numeric if c not in known})


def test_resolution_shares_are_the_tests_criterion():
    """The grid's error over what the test resolves: its mean optical-depth error over the
    bias the test rejects, the chi^2 excess of its rms in standard errors of R."""
    s = suite3d.resolution_shares({"tau_rel_mean": -2e-4, "tau_rel_rms": 1e-3},
                                  {"bias_limit": 3.5, "mean_rel_diff_se": 0.01, "pixel_rel_var_median": 0.01,
                                   "chi2_se": 0.1})
    assert s["bias"] == pytest.approx(2e-4 / 0.035) and s["chi2"] == pytest.approx(1e-6 / 0.01 / 0.1)
