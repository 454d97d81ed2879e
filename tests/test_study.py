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
