"""The laws at one haze state (analysis/laws/evaluate.py) and ``hazestudy params``.

A hand-made laws document (tests/laws_fixture.py: both forms, two regimes, designed states
with errors) whose values follow by hand: loglinear sums, tables that are bilinear in their
axes (so interpolation between nodes is exact) and clamped beyond them, the expected error
at a designed state and halfway (in the interpolation's coordinates) between two.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from analysis.laws.evaluate import LawsError, check_document, evaluate, expected_error
from analysis.model import HazeParams
from analysis.perception import scene_white
from hazestudy import cli
from hazestudy.commands.params import JSON_KEYS, state_names
from hazestudy.infra import paths
from hazestudy.scenes import PARAMS
from laws_fixture import ABOVE_STATES, INSIDE_STATES, bilinear, laws_document
from tolerances import EXACT


def _state(**kw):
    s = copy.deepcopy(INSIDE_STATES[0][0])
    s.update(kw)
    return s


def close(a, b):
    np.testing.assert_allclose(a, b, rtol=EXACT, atol=EXACT)


# --- evaluate -----------------------------------------------------------------------------


def test_inside_state_gives_the_hand_values():
    s = _state()  # h 100, mfp 20, albedo 0.9, sun 45 deg, eye 20 m: tau 5, depth 4 mfp
    lp = evaluate(laws_document(), s)
    assert lp.regime == "inside" and lp.in_domain
    mu = math.sin(math.radians(45.0))
    close(lp.mfp_m, 20.0 * math.exp(0.2 - 0.1 * math.log(5.0) + 0.05 * math.log(0.1)))
    close(lp.delta_per_m, math.exp(bilinear(math.log(5.0), mu)) / 20.0)
    close(lp.n0_over_white, math.exp(-0.3 + 0.4 * mu - 0.2 * math.log(4.0)))
    close(lp.white, scene_white(s))
    close(lp.n0, lp.n0_over_white * scene_white(s))
    assert lp.a == 0.1
    assert set(lp.haze_params()) == {"mfp", "delta", "n0", "a"}


def test_tables_clamp_and_the_state_is_flagged_outside():
    s = _state(mfp=[10.0] * 3, sun_elevation=5.0, eye_z=60.0)  # tau 10 (beyond the axis' e^2), mu 0.087 < 0.2
    lp = evaluate(laws_document(), s)
    close(lp.targets["log_delta_lambda"], bilinear(2.0, 0.2))
    assert set(lp.outside) == {"mu_sun"}  # tau_h = 10 is the domain's edge: inside
    assert lp.outside["mu_sun"]["domain"] == [0.2, 1.0]


def test_above_state_uses_the_above_laws_and_a_one_node_axis():
    s = _state(eye_z=150.0)  # eye height 0.5 h
    lp = evaluate(laws_document(), s)
    assert lp.regime == "above"
    close(lp.targets["log_mfp_ratio"], 0.5 + 0.1 * math.log(0.5))
    close(lp.targets["log_delta_lambda"], 0.1 + 0.9 * 0.5 * math.log(3 * 0.1 * (1 - 0.9 * 0.7)))
    close(lp.targets["log_n0_over_white"], 0.05 + 0.3 * math.log(math.sin(math.radians(45.0))))


def test_chromatic_state_per_channel_and_one_delta():
    mfp = np.array([10.0, 20.0, 40.0])
    lp = evaluate(laws_document(), _state(mfp=mfp.tolist()))
    tau = 100.0 / mfp
    close(lp.mfp_m, mfp * np.exp(0.2 - 0.1 * np.log(tau) + 0.05 * math.log(0.1)))
    delta_c = np.exp(lp.targets["log_delta_lambda"]) / mfp
    close(lp.delta_channels_per_m, delta_c)
    close(lp.delta_per_m, np.mean(delta_c))
    assert len(set(lp.mfp_m.tolist())) == 3


def test_expected_error_at_a_designed_state_and_between_two():
    doc = laws_document()
    lp = evaluate(doc, INSIDE_STATES[1][0])
    e = expected_error(doc, "inside", lp.variables)
    assert e["nearest_distance"] == 0.0 and e["states"] == 3
    assert e["methods"]["paper_law_heldout"] == {"median": 3.0, "p90": 6.0} and e["methods"]["twostream"]["median"] == 7.0
    # above: states at eye heights 0.5 h and 0.9 h; their geometric mean is equidistant on the log scale
    mid = 100.0 + 100.0 * math.sqrt(0.5 * 0.9)
    lp = evaluate(doc, _state(eye_z=mid))
    e = expected_error(doc, "above", lp.variables)
    (s0, b0), (s1, b1) = ABOVE_STATES
    close(e["methods"]["paper_law_heldout"]["median"], 0.5 * (b0 + b1))
    close(e["methods"]["table"]["p90"], b0 + b1 + 2 * 3.0)
    close(e["nearest_distance"], abs(math.log(0.5) - math.log(math.sqrt(0.45))) / (0 - math.log(0.01)))


def _set(doc, keys, value):
    d = doc
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value
    return doc


INS = ("regimes", "inside")
BAD_DOCUMENTS = {
    "schema": (("schema",), 2, "schema: is 2"),
    "form": (INS + ("targets", "log_mfp_ratio", "form"), "spline", "unknown form 'spline'"),
    "feature": (INS + ("targets", "log_n0_over_white", "features"), ["one", "nope", "mu_sun"], "unknown feature 'nope'"),
    "coef": (INS + ("targets", "log_mfp_ratio", "coef"), [1.0, 2.0], "must be 3 numbers"),
    "table shape": (INS + ("targets", "log_delta_lambda", "values"), [[0.0, 1.0]], "must have shape (4, 3)"),
    "axis order": (INS + ("targets", "log_delta_lambda", "axes", 1, "values"), [0.2, 0.1, 1.0], "increasing"),
    "axis feature": (INS + ("targets", "log_delta_lambda", "axes", 0, "feature"), "tau", "unknown feature 'tau'"),
    "regime": (("regimes", "underneath"), {}, "unknown regime"),
    "domain": (INS + ("domain", "visibility_km"), [0, 1], "unknown variable"),
    "target": (INS + ("targets", "log_a"), {"form": "loglinear", "features": ["one"], "coef": [0.1]}, "unknown target"),
    "nan": (INS + ("targets", "log_mfp_ratio", "coef"), [0.2, float("nan"), 0.0], "finite"),
}


@pytest.mark.parametrize("case", sorted(BAD_DOCUMENTS))
def test_a_bad_document_gets_one_clear_error(case):
    keys, value, message = BAD_DOCUMENTS[case]
    with pytest.raises(LawsError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_document(_set(laws_document(), keys, value))


def test_a_document_lacking_a_target_is_refused():
    doc = laws_document()
    del doc["regimes"]["above"]["targets"]["log_delta_lambda"]
    with pytest.raises(LawsError, match="lacks 'log_delta_lambda'"):
        check_document(doc)


# --- the command --------------------------------------------------------------------------


@pytest.fixture()
def laws_file(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "RESULTS_DIR", tmp_path / "results")
    path = tmp_path / "laws.json"
    path.write_text(json.dumps(laws_document()))
    return path


STATE_SETS = ["--set", "h=100", "--set", "mfp=20", "--set", "albedo=0.9", "--set", "g=0.7", "--set",
              "sun_elevation=45", "--set", "eye_z=20"]


def run(capsys, *argv):
    rc = cli.main(["params", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_command_prints_the_parameters_and_the_errors(capsys, laws_file):
    rc, out, err = run(capsys, *STATE_SETS, "--laws", str(laws_file))
    assert rc == 0, err
    assert "lambda [m]" in out and "delta [1/m]" in out and "N0 / W" in out
    assert "paper, laws (held out)" in out and "twostream" in out and "warning" not in out
    lam = evaluate(laws_document(), _state()).mfp_m[0]
    assert f"{lam:.4g}" in out


def test_command_json_parses_with_its_keys(capsys, laws_file):
    rc, out, err = run(capsys, *STATE_SETS, "--laws", str(laws_file), "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert tuple(sorted(d)) == tuple(sorted(JSON_KEYS))
    lp = evaluate(laws_document(), d["state"])
    close(d["params"]["mfp_m"], lp.mfp_m)
    close(d["params"]["delta_per_m"], lp.delta_per_m)
    hp = HazeParams.from_dict(d["params"]["haze_params"])
    close(hp.mfp, lp.mfp_m)
    close(hp.n0, lp.n0)
    assert d["regime"] == "inside" and d["in_domain"] and d["warnings"] == []
    assert d["expected_error_de00"]["methods"]["paper_law_heldout"] == {"median": 1.0, "p90": 2.0}
    assert set(d["state"]) <= set(state_names()) and "width" not in d["state"]


def test_command_warns_outside_the_calibrated_range(capsys, laws_file):
    rc, out, _ = run(capsys, *STATE_SETS[:-4], "--set", "sun_elevation=5", "--set", "eye_z=20", "--laws",
                     str(laws_file))
    assert rc == 0
    assert any(line.startswith("warning: mu_sun") and "outside the calibrated range" in line
               for line in out.splitlines())
    rc, out, _ = run(capsys, *STATE_SETS, "--set", "profile=exponential", "--laws", str(laws_file), "--json")
    d = json.loads(out)
    assert d["in_domain"] and any("profile=exponential" in w for w in d["warnings"])


def test_command_above_the_layer(capsys, laws_file):
    rc, out, err = run(capsys, *STATE_SETS[:-2], "--set", "eye_z=150", "--laws", str(laws_file), "--json")
    assert rc == 0, err
    assert json.loads(out)["regime"] == "above"


REFUSALS = {
    "camera parameter": (["--set", "width=16"], "width: is not part of the haze state"),
    "unknown name": (["--set", "fog=1"], "fog: unknown parameter"),
    "bad value": (["--set", "mfp=-1"], "mfp="),
    "not a number": (["--set", "g=lots"], "g="),
    "out of range": (["--set", "albedo=1.5"], "albedo="),
    "no equals": (["--set", "mfp"], "expected NAME=VALUE"),
    "twice": (["--set", "h=10", "--set", "h=20"], "given twice"),
    "eye in ground": (["--set", "eye_z=0"], "eye_z="),
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_command_refuses_bad_input_in_one_line(capsys, laws_file, case):
    argv, message = REFUSALS[case]
    rc, out, err = run(capsys, *argv, "--laws", str(laws_file))
    assert rc == 2 and not out
    assert len(err.strip().splitlines()) == 1 and err.startswith("hazestudy params: error:") and message in err


def test_command_refuses_missing_wrong_or_damaged_laws(capsys, laws_file, tmp_path):
    rc, _, err = run(capsys, *STATE_SETS)  # the default, results/laws.json, does not exist
    assert rc == 2 and "no such file" in err and "hazestudy run" in err and len(err.strip().splitlines()) == 1
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(_set(laws_document(), ("schema",), 7)))
    rc, _, err = run(capsys, *STATE_SETS, "--laws", str(wrong))
    assert rc == 2 and "schema: is 7" in err and len(err.strip().splitlines()) == 1
    damaged = tmp_path / "damaged.json"
    damaged.write_text("{not json")
    rc, _, err = run(capsys, *STATE_SETS, "--laws", str(damaged))
    assert rc == 2 and "damaged" in err and len(err.strip().splitlines()) == 1
    one = tmp_path / "one.json"
    doc = laws_document()
    del doc["regimes"]["above"]
    one.write_text(json.dumps(doc))
    rc, _, err = run(capsys, *STATE_SETS[:-2], "--set", "eye_z=150", "--laws", str(one))
    assert rc == 2 and "no 'above' regime" in err


def test_command_exports_glsl_atomically_into_its_own_folder(capsys, laws_file, tmp_path):
    out_dir = tmp_path / "glsl"
    rc, out, err = run(capsys, "--laws", str(laws_file), "--glsl", str(out_dir))
    assert rc == 0, err
    assert sorted(p.name for p in out_dir.iterdir()) == [".hazestudy-export", "README.md", "haze_laws.glsl"]
    rc, _, _ = run(capsys, "--laws", str(laws_file), "--glsl", str(out_dir))  # its own earlier export: replaced
    assert rc == 0
    (out_dir / "mine.txt").write_text("a user's file")
    rc, _, err = run(capsys, "--laws", str(laws_file), "--glsl", str(out_dir))
    assert rc == 2 and "mine.txt" in err
    rc, _, err = run(capsys, *STATE_SETS, "--laws", str(laws_file), "--glsl", str(tmp_path / "g2"))
    assert rc == 2 and "--set is not used" in err


@pytest.mark.skipif("angstrom" not in PARAMS, reason="the scene has no 'angstrom' parameter (chromatic haze is "
                                                      "not on this branch yet)")
def test_command_takes_the_angstrom_exponent(capsys, laws_file):
    rc, out, err = run(capsys, *STATE_SETS[:-2], "--set", "eye_z=150", "--set", "angstrom=1.2", "--laws",
                       str(laws_file), "--json")
    assert rc == 0, err
    d = json.loads(out)
    close(d["variables"]["angstrom"], [1.2] * 3)
    close(d["params"]["n0_over_white"], evaluate(laws_document(), d["state"]).n0_over_white)


@pytest.mark.skipif("visibility" not in PARAMS, reason="the scene has no 'visibility' parameter (chromatic haze "
                                                       "is not on this branch yet)")
def test_command_takes_the_visibility(capsys, laws_file):
    i = STATE_SETS.index("mfp=20")
    sets = STATE_SETS[:i - 1] + STATE_SETS[i + 1:]
    rc, out, err = run(capsys, *sets, "--set", "visibility=78.24", "--laws", str(laws_file), "--json")
    assert rc == 0, err
    d = json.loads(out)  # grey (no Angstrom exponent): every channel's mfp is V / 3.912
    close(d["params"]["mfp_true_m"], [78.24 / 3.912] * 3)


def test_a_target_without_a_law_takes_its_physical_value(capsys, tmp_path):
    doc = laws_document()
    doc["regimes"]["inside"]["targets"]["log_delta_lambda"] = {"form": "none", "note": "identified at 2 state(s)"}
    lp = evaluate(doc, _state(mfp=[10.0, 20.0, 40.0]))
    close(lp.delta_channels_per_m, [0.1, 0.05, 0.025])
    assert lp.no_law == {"log_delta_lambda": "identified at 2 state(s)"}
    path = tmp_path / "none.json"
    path.write_text(json.dumps(doc))
    rc, out, err = run(capsys, *STATE_SETS, "--laws", str(path), "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["no_law"] == ["log_delta_lambda"] and any("no law" in w for w in d["warnings"])


def test_unscored_states_are_skipped_by_the_error_interpolation():
    doc = laws_document()
    doc["regimes"]["inside"]["states"][0]["error_de00"]["table"] = {"median": float("nan"), "p90": None}
    lp = evaluate(doc, INSIDE_STATES[0][0])
    e = expected_error(doc, "inside", lp.variables)
    assert e["methods"]["paper_law_heldout"]["median"] == 1.0  # its own, at distance 0
    assert 1.0 + 3 < e["methods"]["table"]["median"] < 5.0 + 3  # from the other two states


def test_a_setting_the_states_do_not_record_is_compared_with_the_default(capsys, laws_file):
    rc, out, _ = run(capsys, *STATE_SETS, "--set", "ground_albedo=0.5", "--laws", str(laws_file))
    assert rc == 0
    assert "warning: ground_albedo=0.5,0.5,0.5: the laws were calibrated at ground_albedo=" in out


def test_a_density_field_is_named_outside_what_the_laws_cover(capsys, laws_file, tmp_path):
    field = tmp_path / "field.npy"
    np.save(field, np.ones((2, 3, 4), np.float32))
    rc, out, _ = run(capsys, *STATE_SETS, "--set", f"density_file={field}", "--laws", str(laws_file))
    assert rc == 0
    assert "calibrated on horizontally uniform haze" in out
    rc, out, _ = run(capsys, *STATE_SETS, "--laws", str(laws_file))
    assert "horizontally uniform" not in out
