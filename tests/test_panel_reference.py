"""The converged references near the panels as a stage
(:func:`hazestudy.stages.panel_reference.panel_reference`): skipped without a block; bad blocks
get one line; on a tiny study (inside, 16 x 16 reference) its numbers have the shape the
report reads, the estimator agrees with the path tracer, the plane-parallel reference's
error sits next to the panels, a rerun renders nothing, and the section and the glance
sentence render from the numbers."""

from __future__ import annotations

import io

import numpy as np
import pytest

from analysis.report import fmt
from hazestudy.infra import paths
from hazestudy.infra.progress import Progress
from hazestudy.stages import Context, references
from hazestudy.stages.panel_reference import _dilate, panel_reference
from hazestudy.stages.report_panel import changed, panel_reference_html, panel_sentence
from hazestudy.study.plan import StudyError, study_from_dict

BLOCK = {"scenes": ["inside"], "spp": 32, "passes": 6, "check": {"spp": 256, "passes": 8}, "near_px": 2}


def _raw(block=None):
    return {"name": "t", "seed": 3, "render": {"spp": 4, "passes": 2, "width": 16, "height": 16},
            "truth": {"width": 16, "height": 16},
            "scenes": {"inside": {"kind": "inside"}, "inside_up": {"kind": "inside_up"}, "above": {"kind": "above"},
                       "noisy": {"kind": "inside", "set": {"noise_amplitude": 0.3}}},
            **({"panel_reference": block} if block else {})}


def _ctx(out, block=None):
    return Context(study=study_from_dict(_raw(block)), out=out, progress=Progress(io.StringIO()))


def test_without_a_block_the_stage_is_skipped(tmp_path):
    ctx = _ctx(tmp_path)
    panel_reference(ctx)
    assert "panel_reference" not in ctx.numbers and "skipped" in ctx.progress.stream.getvalue()
    assert "No panel_reference block" in panel_reference_html(None, {})


@pytest.mark.parametrize("scenes, words", [
    (["inside_up"], "has no panels or targets"),
    (["above"], "does not render with its panels"),
    (["noisy"], "not plane-parallel"),
    (["nope"], "is not a scene of this preset"),
    (["inside", "inside"], "listed twice"),
])
def test_a_bad_block_gets_one_line(scenes, words):
    with pytest.raises(StudyError, match=words):
        study_from_dict(_raw({**BLOCK, "scenes": scenes}))


def test_dilate_grows_by_whole_pixels():
    m = np.zeros((7, 7), bool)
    m[3, 3] = True
    assert _dilate(m, 1).sum() == 9 and _dilate(m, 2).sum() == 25 and _dilate(m, 0).sum() == 1


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, mi):
    ctx = _ctx(tmp_path_factory.mktemp("results"), BLOCK)
    ctx.study.jobs[:] = [j for j in ctx.study.jobs if j.id in ("scene/inside", "mitsuba/inside")]
    references.references(ctx)
    references.geometry(ctx)
    panel_reference(ctx)
    return ctx


@pytest.mark.slow
def test_tiny_block_numbers_check_and_report(tiny):
    n = tiny.numbers["panel_reference"]
    (row,) = n["rows"]
    assert row["scene"] == "inside" and row["film"] == [16, 16] and row["panel_pixels"] > 0
    # the estimator against the path tracer, panels included: the same image within the noise
    chk = row["check"]
    assert chk["verdict"] == "agree", chk
    pp = row["plane_parallel"]
    assert pp["panels"]["pixels"] + pp["near"]["pixels"] + pp["far"]["pixels"] <= 16 * 16
    assert 0 < row["noise_median"] < 0.1
    for m, v in row["methods"].items():
        for ref in ("plane_parallel", "converged"):
            assert v[ref]["haze"]["verdict"] in ("holds", "fails", "undecided"), (m, ref)
    assert tiny.figures["panel_reference"][0].is_file()
    html = panel_reference_html(tiny, n)
    assert "<table" in html and fmt(chk["chi2_dof"]) in html and fmt(row["noise_median"]) in html
    assert "3-D references near the panels" in panel_sentence(n)
    assert all(a != b for _, _, a, b in changed(n))


@pytest.mark.slow
def test_a_rerun_renders_nothing(tiny):
    files = sorted((paths.renders_dir(tiny.out) / "panel_reference").glob("*.exr"))
    assert len(files) == 3  # the reference, the estimator's and the path tracer's check
    stamps = [f.stat().st_mtime_ns for f in files]
    again = Context(study=tiny.study, out=tiny.out, progress=Progress(io.StringIO()))
    references.references(again)
    references.geometry(again)
    panel_reference(again)
    assert [f.stat().st_mtime_ns for f in files] == stamps
    assert again.numbers["panel_reference"]["rows"][0]["check"] == tiny.numbers["panel_reference"]["rows"][0]["check"]


@pytest.mark.slow
def test_the_evaluation_scores_the_scene_against_its_converged_reference(tiny):
    """The atlas's scene image with panels stands on the converged reference, not the
    plane-parallel one (the scene figure and its numbers name it)."""
    from hazestudy.stages import evaluation

    evaluation.evaluation(tiny)
    e = tiny.numbers["evaluation"]["scene/inside"]
    assert e["reference"] == "perturbation" and e["reference_noise"]["rel_std"]["median"] > 0
    assert "perturbation estimator" in tiny.figures["scene_inside"][1]
