"""What to ship (hazestudy/stages/ship.py, report_ship.py, analysis/corrected/sun_grid.py):
the table blended between suns, the shaders' memory, and the recommendation's rule."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest

from analysis import model as M
from analysis.corrected import sun_grid
from analysis.corrected.physics import ScenePhysics
from analysis.corrected.table import TableResolution, build_table
from analysis.glsl.export import export_shader
from hazestudy.engines.geometry import compute_geometry
from hazestudy.infra.progress import Progress
from hazestudy.scenes import resolve
from hazestudy.stages import STAGES, report, report_ship, ship
from hazestudy.study.plan import StudyError, load_study

#: A coarse table: seconds for every solve here.
COARSE = TableResolution(n_x=9, n_mu=5, n_phi=7, n_xe=5, n_theta=5, n_az=3)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    spec = resolve("inside", {"width": "8", "height": "6"})
    return spec, compute_geometry(spec, cache_dir=tmp_path_factory.mktemp("cache")), \
        ScenePhysics.from_scene_params(spec.params)


def test_weights_are_linear_in_their_variable():
    for v in sun_grid.VARIABLES:
        assert sun_grid.weight(20.0, 20.0, 30.0, v) == 0.0 and sun_grid.weight(30.0, 20.0, 30.0, v) == 1.0
    assert sun_grid.weight(25.0, 20.0, 30.0, "elevation") == 0.5
    assert 0.5 < sun_grid.weight(25.0, 20.0, 30.0, "mu0") < 0.52  # sin is concave: the midpoint weighs more
    with pytest.raises(ValueError, match="choose from"):
        sun_grid.weight(25.0, 20.0, 30.0, "zenith")


def test_the_blend_is_exact_at_the_grid_nodes(scene):
    _, g, physics = scene
    lo, hi = (build_table(sun_grid.at_sun(physics, e), COARSE) for e in (40.0, 50.0))
    white = M.physical_params(resolve("inside", {"sun_elevation": "40"}).params).n0
    for e, exact, v in ((40.0, lo, "elevation"), (50.0, hi, "mu0")):
        de = sun_grid.interpolation_error(g, sun_grid.at_sun(physics, e), white, exact, lo, hi,
                                          sun_grid.weight(e, 40.0, 50.0, v))
        assert de.size == g.sky.size and np.all(de == 0)
    # between the nodes it is not
    mid = sun_grid.at_sun(physics, 45.0)
    de = sun_grid.interpolation_error(g, mid, white, build_table(mid, COARSE), lo, hi, 0.5)
    assert np.max(de) > 0
    other = build_table(ScenePhysics.from_scene_params({**resolve("inside").params, "mfp": 20.0}), COARSE)
    with pytest.raises(ValueError, match="only the sun"):
        sun_grid.blend(lo, other, 0.5)


def _ctx(scene, centres, spacings):
    spec, g, _ = scene
    job = SimpleNamespace(id="scene/inside", label="inside")
    study = SimpleNamespace(ship={"centres_deg": centres, "spacings_deg": spacings, "scenes": ["inside"],
                                  "repeats": 3, "resolution": vars(COARSE)}, scene_jobs=lambda: [job])
    return SimpleNamespace(study=study, geometry={job.id: g}, specs={job.id: spec}, progress=Progress(None),
                           numbers={})


def test_the_stage_measures_the_blend_its_cost_and_the_memory(scene, monkeypatch):
    """The blend's error grows with the grid spacing (interpolation error, not noise: each
    table is noise-free); every table is solved afresh and timed; the memory is the
    exported shader's own."""
    monkeypatch.setattr(M.CORRECTED_METHODS["table"], "resolution", COARSE)
    ctx = _ctx(scene, [45.0], [10.0, 20.0, 40.0])
    ship.ship(ctx)
    out = ctx.numbers["ship"]
    grid = out["sun_grid"]
    assert grid["rebuild_s"]["n"] == 7 and grid["rebuild_s"]["median"] > 0  # the centre and six nodes
    for v in sun_grid.VARIABLES:
        rows = grid["pooled"][v]
        assert [r["spacing_deg"] for r in rows] == [10.0, 20.0, 40.0]
        for key in ("median", "p90"):
            assert 0 < rows[0][key] < rows[1][key] < rows[2][key]
        assert [r["tables_for_sun_range"] for r in rows] == [10, 6, 4]
    physics = scene[2]
    for method, mem in out["memory"].items():
        export = export_shader(method, physics, M.physical_params(scene[0].params))
        assert mem["texture_bytes"] == sum(a.nbytes for a in export.textures.values())
        assert mem["uniforms"] == len(re.findall(r"^uniform (?:float|vec3) ", export.library, re.MULTILINE))
    assert out["memory"]["table"]["texture_bytes"] > 0 and out["memory"]["table"]["samplers"] == 2
    assert out["memory"]["paper"]["texture_bytes"] == 0 and out["memory"]["paper"]["uniform_bytes"] > 0
    assert out["per_frame"]["twostream"]["host_s"] > 0
    assert out["per_frame"]["table"]["host_s"] == grid["rebuild_s"]["median"]
    json.dumps(out, allow_nan=False)


def test_the_stage_runs_after_the_shader_cost_and_the_section_ends_the_report():
    steps = [s[1] if isinstance(s, tuple) else s for s in dict((n, st) for n, _, st in STAGES)["evaluation"]]
    assert steps.index(ship.ship) == len(steps) - 1
    assert report.SECTIONS[-1] is report_ship.ship_section


def test_a_grid_node_outside_the_sun_range_is_one_line():
    with pytest.raises(StudyError, match="outside"):
        load_study("quick", {"ship": {"centres_deg": [5], "spacings_deg": [20]}})


# ----------------------------------------------------------------- the recommendation
def _entry(p90, inside=None, above=None):
    e = {"median": p90 / 3, "p90": p90, "pixels": 10, "images": 2, "weighting": "every image equally"}
    if inside is not None:
        e["regimes"] = {"inside": {"median": inside / 3, "p90": inside}, "above": {"median": above / 3, "p90": above}}
    return e


def tiny_numbers(laws: bool) -> dict:
    n = {"atlas": {"overall": {"paper": _entry(9.0, 8.0, 10.0), "exact": _entry(8.0, 7.0, 9.0),
                               "simulator": _entry(9.5, 9.0, 10.0), "twostream": _entry(4.0, 1.5, 6.0),
                               "table": _entry(0.1, 0.1, 0.1)}},
         "shader_cost": {"gl_renderer": "llvmpipe", "methods": {
             m: {"shader_cost_vs_paper": c, "shader_px_per_s": 1e8 / c}
             for m, c in (("paper", 1.0), ("exact", 1.3), ("simulator", 1.1), ("twostream", 2.5), ("table", 3.0))}},
         "ship": {"scenes": ["inside"], "memory_scene": "inside",
                  "memory": {m: {"uniform_bytes": 44, "uniforms": 5, "samplers": 0, "texture_bytes": 0}
                             for m in ("paper", "exact", "simulator", "twostream")}
                  | {"table": {"uniform_bytes": 48, "uniforms": 8, "samplers": 2, "texture_bytes": 2_000_000}},
                  "per_frame": {m: {"what": f"{m} uniforms", "host_s": 1e-5} for m in ("paper", "exact", "simulator",
                                                                                     "twostream")}
                  | {"table": {"what": "the tables", "host_s": None}, "repeats": 3},
                  "sun_grid": {"pooled": {"elevation": [
                      {"spacing_deg": 10.0, "median": 0.2, "p90": 0.5, "max": 1.0, "pixels": 9, "images": 1,
                       "tables_for_sun_range": 10},
                      {"spacing_deg": 20.0, "median": 1.0, "p90": 3.0, "max": 5.0, "pixels": 9, "images": 1,
                       "tables_for_sun_range": 6}]},
                      "centres_deg": [30.0], "table_bytes": 1000, "resolution": {"n_x": 2},
                      "rebuild_s": {"median": 4.0, "min": 3.0, "max": 5.0, "n": 3}, "note": "blend"}}}
    if laws:
        nan = float("nan")
        n["laws"] = {"regimes": {"inside": {"states": [
            {"error_de00": {"paper_law": {"median": 0.5, "p90": 1.2},
                            "paper_law_heldout": {"median": 0.6, "p90": 1.3}}},  # the held-out one is read
            {"error_de00": {"paper_law": {"median": 0.7, "p90": 1.7}}},
            {"error_de00": {"paper_law": {"median": nan, "p90": nan}}}]},  # a state without pixels: left out
                                 "above": {"states": [{"error_de00": {"paper_law": 4.0}}, {"error_de00": {}}]}}}
    return n


def test_the_rule_without_laws():
    rec = report_ship.recommend(tiny_numbers(laws=False))
    uses = rec["uses"]
    assert uses["eye inside the layer"]["choice"] == "twostream"  # cheaper than table, within 2
    assert set(uses["eye inside the layer"]["qualifying"]) == {"twostream", "table"}
    assert uses["eye above the layer"]["choice"] == "table"
    moving = uses["a moving sun"]
    assert moving["choice"] == "table"  # twostream's 4 over all pixels fails; the table's 10-deg grid holds
    (t,) = [s for s in moving["scored"] if s["name"] == "table"]
    assert t["grid"]["spacing_deg"] == 10.0 and t["p90"] == pytest.approx(0.1 + 0.5)


def test_the_rule_with_laws_and_when_nothing_qualifies():
    n = tiny_numbers(laws=True)
    uses = report_ship.recommend(n)["uses"]
    assert uses["eye inside the layer"]["choice"] == "paper (laws)"  # p90 median(1.3, 1.7) at the paper's cost
    (law,) = [s for s in uses["eye inside the layer"]["scored"] if s["name"] == "paper (laws)"]
    assert law["p90"] == pytest.approx(1.5) and law["regime_used"] == "inside"
    assert uses["eye above the layer"]["choice"] == "table"  # the laws' 4 above fails
    for m in n["atlas"]["overall"].values():
        m["regimes"]["above"]["p90"] = 5.0
    n["laws"]["regimes"]["above"]["states"] = []
    above = report_ship.recommend(n)["uses"]["eye above the layer"]
    assert above["choice"] is None and above["closest"] is not None


@pytest.mark.parametrize("laws", [False, True])
def test_the_section_renders_from_the_numbers(laws):
    n = tiny_numbers(laws)
    anchor, heading, body = report_ship.ship_section(None, n)
    assert anchor == "ship" and "What to ship" in heading
    assert "recommendation" in n["ship"]
    assert "ship <b>twostream</b>" in body or "ship <b>paper (laws)</b>" in body
    assert ("not computed (no laws in these numbers)" in body) != laws
    assert "The table method under a moving sun" in body and "20 MB" in body  # 10 tables x 2 MB
    json.dumps(n["ship"]["recommendation"], allow_nan=False)


def test_the_section_says_not_computed_on_empty_numbers():
    _, _, body = report_ship.ship_section(None, {})
    assert "not computed" in body and "Traceback" not in body


def test_the_atlas_splits_its_overall_error_by_the_eye_regime():
    from hazestudy.stages.atlas import EYE_REGIMES, atlas_overall
    from hazestudy.stages.pixels import CASES

    def row(case, de, image):
        shape = (4, 5)
        z = np.zeros(shape)
        return {"method": "paper", "case": np.full(shape, case, dtype=object), "d_over_mfp": z, "phi_deg": z,
                "azimuth_deg": z, "scatter_deg": z, "sun_elevation_deg": z, "de00": np.full(shape, de),
                "abs_rel": z, "mask": np.ones(shape, bool), "noise": {"de00": z, "abs_rel": z}, "group": "scene",
                "job": image, "image": image, "source": f"scene {image}"}

    assert set(EYE_REGIMES["inside"]) | set(EYE_REGIMES["above"]) == set(CASES)
    out = atlas_overall([row("eye in, object in", 1.0, "a"), row("eye above, object in", 3.0, "b")])["paper"]
    assert out["regimes"]["inside"]["p90"] == pytest.approx(1.0) and out["regimes"]["above"]["p90"] == pytest.approx(3.0)
    assert out["regimes"]["inside"]["pixels"] == out["regimes"]["above"]["pixels"] == 20 and out["pixels"] == 40


def test_a_moving_sun_without_a_fine_enough_grid_recommends_nothing():
    n = tiny_numbers(laws=False)
    for r in n["ship"]["sun_grid"]["pooled"]["elevation"]:
        r["p90"] = 2.5
    moving = report_ship.recommend(n)["uses"]["a moving sun"]
    assert moving["choice"] is None and moving["qualifying"] == []
    (t,) = [s for s in moving["scored"] if s["name"] == "table"]
    assert not t["qualifies"] and t["p90"] == pytest.approx(0.1 + 2.5)  # its finest blend added
    assert "no method meets the rule" in report_ship.ship_html(n)
