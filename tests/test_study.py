"""Study presets parse, expand into uniquely named render jobs, and bad files are refused."""

import pytest

from hazestudy.study.plan import StudyError, load_study, study_from_dict


@pytest.mark.parametrize("preset", ["quick", "full"])
def test_presets_expand(preset):
    study = load_study(preset)
    ids = [j.id for j in study.jobs]
    assert len(ids) == len(set(ids))
    assert {j.kind for j in study.scene_jobs()} >= {"inside", "inside_up", "above_down", "above", "probe"}
    for job in study.jobs:
        if job.group == "sweep":
            sweep = study.sweeps[job.sweep]
            assert job.overrides[sweep["param"]] == job.value


def test_full_is_larger_than_quick():
    quick, full = load_study("quick"), load_study("full")
    assert len(full.jobs) > len(quick.jobs)
    assert full.settings.spp * full.settings.passes > quick.settings.spp * quick.settings.passes


def _minimal(**extra):
    d = {"name": "t", "render": {"spp": 1, "passes": 2, "width": 4, "height": 4}, "scenes": {"a": {"kind": "inside"}}}
    d.update(extra)
    return d


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"render": {"spp": 1, "passes": 1, "width": 4, "height": 4}}, "render.passes: 1 is out of range: expected an integer >= 2"),
        ({"render": {"spp": "x", "passes": 2, "width": 4, "height": 4}}, "integer"),
        ({"scenes": {"a": {}}}, "scenes.a: needs 'kind'"),
        ({"sweeps": {"s": {"base": "nope", "param": "g", "values": [0]}}}, "not a scene"),
        ({"sweeps": {"s": {"base": "a", "param": "g"}}}, "needs 'values'"),
    ],
)
def test_bad_study_is_refused(bad, match):
    with pytest.raises(StudyError, match=match):
        study_from_dict(_minimal(**bad))


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(StudyError, match="quick"):
        load_study("no-such-preset")


#: A 3-D check block as the full preset has it, small.
GRID3D = {"spp": 4, "passes": 6, "kinds": ["inside"], "cases": ["noise", "step"]}


def test_grid3d_block_is_optional_and_takes_defaults():
    assert study_from_dict(_minimal()).grid3d == {}
    g = study_from_dict(_minimal(grid3d={**GRID3D, "perturbations": ["cpp_sun"]})).grid3d
    assert g["perturb_kinds"] == ["inside"] and g["perturb_cases"] == ["noise", "step"] and g["flux"] == {}
    assert load_study("full").grid3d["cases"] and load_study("full").grid3d["flux"]


@pytest.mark.parametrize(
    "change, match",
    [
        ({"cases": ["nosie"]}, r"grid3d.cases\[0\]: 'nosie' is not one of .* \(did you mean 'noise'\?\)"),
        ({"kinds": ["inside", "inside"]}, r"grid3d.kinds: duplicate entries \['inside'\]"),
        ({"passes": 4}, r"grid3d.passes: 4 is out of range: expected an integer >= 6"),
        ({"perturbations": ["cpp_albedo"]}, r"grid3d.perturbations\[0\]: 'cpp_albedo' is not one of"),
        ({"perturb_kinds": ["above"]}, r"grid3d.perturb_kinds: 'above' is not one of grid3d.kinds \(inside\)"),
        ({"flux": {"spp": 16}}, r"grid3d.flux: needs 'passes'"),
        ({"flux": {"spp": 16, "passes": 2, "control_albedo": 1.0}}, r"grid3d.flux.control_albedo: 1.0 must be in"),
        ({"spp": None}, r"grid3d.spp: expected an integer >= 1 and <= \d+, got null"),
        ({"kind": ["inside"]}, r"grid3d.kind: unknown key \(did you mean 'kinds'\?\)"),
    ],
)
def test_bad_grid3d_block_is_one_clear_line(change, match):
    with pytest.raises(StudyError, match=match) as err:
        study_from_dict(_minimal(grid3d={**GRID3D, **change}), source="t.yaml")
    assert "\n" not in str(err.value) and str(err.value).startswith("t.yaml: ")
