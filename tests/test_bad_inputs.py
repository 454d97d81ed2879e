"""Every bad input or damaged file is answered with one clear line (issue 11).

Each refusal: a non-zero exit, exactly one line on stderr naming the flag or file and
what is wrong, no traceback, no file left behind, and (for output paths) no render
started. Each damaged cache entry: one line naming it, then it is recomputed.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis import exr
from hazestudy import cli
from hazestudy.infra import paths
from hazestudy.engines import pathtracer as R
from laws_fixture import laws_document

SCENE = ["--set", "width=8", "--set", "height=8", "--set", "h=30", "--set", "eye_z=10"]
RENDER = ["render", "inside", *SCENE, "--spp", "4", "--passes", "2"]
MODEL = ["model", "inside", *SCENE]
TINY_PRESET = "name: t\nrender: {spp: 4, passes: 2, width: 8, height: 8}\nscenes:\n"


@pytest.fixture()
def results(tmp_path, monkeypatch):
    """A results folder of its own, the current folder beside it."""
    monkeypatch.setattr(paths, "RESULTS_DIR", tmp_path / "results")
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture()
def no_work(monkeypatch):
    """Any render, model image or study stage that starts fails the test."""
    from hazestudy.commands import model as modelimage, render as render_cmd, run as run_cmd

    def started(*args, **kwargs):
        raise AssertionError("work started before the bad input was refused")

    monkeypatch.setattr(R, "render", started)
    monkeypatch.setattr(render_cmd, "render", started)
    monkeypatch.setattr(render_cmd.disort_render, "render", started)
    monkeypatch.setattr(modelimage, "model_image", started)
    monkeypatch.setattr(run_cmd, "run_study", started)


def files_under(root: Path) -> set:
    return {p.relative_to(root) for p in root.rglob("*") if p.is_file()}


def run_cli(argv) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:  # argparse
        return exc.code


def assert_refused(capsys, root: Path, argv, *names) -> str:
    """``argv`` exits non-zero with one stderr line containing ``names``, leaving no file."""
    before = files_under(root)
    rc = run_cli(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc not in (0, None), err
    assert "Traceback" not in err
    assert len(lines) == 1, err
    for name in names:
        assert name in lines[0], lines[0]
    assert files_under(root) == before
    return lines[0]


# ------------------------------------------------------------------ numbers out of range
@pytest.mark.parametrize("argv, names", [
    (RENDER + ["--spp", "0"], ["--spp", "'0'"]),
    (RENDER + ["--spp", "-5"], ["--spp", ">= 1"]),
    (RENDER + ["--spp", "1e12"], ["--spp", "1e12"]),
    (RENDER + ["--spp", "4294967295"], ["--spp", "out of range"]),
    (RENDER + ["--spp", "many"], ["--spp", "many"]),
    (RENDER + ["--passes", "1"], ["--passes", ">= 2"]),
    (RENDER + ["--passes", "99999999"], ["--passes"]),
    (RENDER + ["--seed", "-1"], ["--seed"]),
    (RENDER + ["--seed", str(2**40)], ["--seed"]),
    (["bench", "medium", "--width", "0"], ["--width"]),
    (["bench", "medium", "--repeats", "1e3"], ["--repeats"]),
    (["bench", "medium", "--taus", "nan"], ["--taus"]),
    (["bench", "medium", "--json", "figures.txt"], ["--json", ".json"]),
])
def test_numbers_out_of_range_are_refused_before_work(capsys, results, no_work, argv, names):
    assert_refused(capsys, results, argv, *names)


def test_bounded_int_type_for_other_commands():
    """The helper the calibrate command adopts: ``--max-steps 0`` / ``-5`` refused in parsing."""
    from hazestudy.infra.argtypes import nonnegative_int, positive_int

    parser = cli.OneLineParser(prog="hazestudy calibrate")
    parser.add_argument("--max-steps", type=positive_int(10**7))
    parser.add_argument("--max-pixels", type=nonnegative_int())
    assert parser.parse_args(["--max-steps", "5", "--max-pixels", "0"]).max_steps == 5
    for bad in (["--max-steps", "0"], ["--max-steps", "-5"], ["--max-steps", "1e3"], ["--max-pixels", "-1"]):
        with pytest.raises(SystemExit):
            parser.parse_args(bad)


# ------------------------------------------------------------------ output paths
def _bad_outputs(root: Path) -> list:
    (root / "notes.txt").write_text("not an image")
    (root / "folder.exr").mkdir()
    return [
        ("image.png", ".exr"),
        ("", "empty"),
        ("notes.txt", "not a folder"),
        ("notes.txt/sub/x.exr", "is a file"),
        ("folder.exr", "is a folder"),
        ("/proc/hazestudy/x.exr", "cannot write"),
        ("a" * 300 + ".exr", "304 bytes"),
        ("deep/" + "b" * 256 + "/x.exr", "256 bytes"),
    ]


@pytest.mark.parametrize("command", [RENDER, RENDER + ["--engine", "disort"], MODEL])
def test_bad_output_paths_are_refused_before_work(capsys, results, no_work, command):
    for out, reason in _bad_outputs(results):
        line = assert_refused(capsys, results, command + ["--out", out], "--out", reason)
        assert line.startswith(f"hazestudy {command[0]}: error:")


def test_bad_results_folder_of_run_is_refused(capsys, results, no_work):
    (results / "notes.txt").write_text("x")
    for out, reason in [("notes.txt", "is a file"), ("/proc/hazestudy", "cannot write"), ("", "empty")]:
        assert_refused(capsys, results, ["run", "--out", out], "--out", reason)


# ------------------------------------------------------------------ files the user names
BAD_JSON = {"a list": b"[1, 2]", "binary": b"\x00\xff\xfe\x01" * 8, "a parse error": b'{"scenes": {'}


@pytest.mark.parametrize("content", list(BAD_JSON.values()), ids=list(BAD_JSON))
def test_damaged_calibration_named_by_the_user_is_refused(capsys, results, no_work, content):
    (results / "cal.json").write_bytes(content)
    assert_refused(capsys, results, MODEL + ["--calibration", "cal.json"], "cal.json", "damaged calibration")


def test_damaged_default_calibration_is_refused(capsys, results, no_work):
    paths.calibration_file().parent.mkdir(parents=True)
    paths.calibration_file().write_bytes(BAD_JSON["a parse error"])
    assert_refused(capsys, results, MODEL, "calibration.json", "damaged")


@pytest.mark.parametrize("argv, names", [
    (MODEL + ["--calibration", "typo.json"], ["--calibration", "typo.json", "no such file"]),
    (MODEL + ["--calibration", ""], ["--calibration", "empty"]),
    (MODEL + ["--calibration", "cal.json", "--calibration-key", "nosuch"], ["--calibration-key", "nosuch", "inside"]),
    (MODEL + ["--calibration-key", "nosuch"], ["--calibration-key", "nosuch"]),
])
def test_named_calibration_and_key_must_exist(capsys, results, no_work, argv, names):
    (results / "cal.json").write_text('{"scenes": {"inside": {"map": {"delta": 0.1}}}}')
    assert_refused(capsys, results, argv, *names)


@pytest.mark.parametrize("content, reason", [
    (b"- 1\n- 2\n", "not a YAML list"), (b"\x00\xff\xfe" * 20, "not a readable YAML"),
    (b"name: [unclosed\n", "not a readable YAML"), (TINY_PRESET.encode() + b"  - 1\n", "scenes: must be a mapping"),
], ids=["a list", "binary", "a parse error", "scenes a list"])
def test_damaged_preset_is_refused(capsys, results, no_work, content, reason):
    (results / "bad.yaml").write_bytes(content)
    assert_refused(capsys, results, ["run", "--preset", "bad.yaml"], "bad.yaml", reason)


def test_damaged_render_given_to_calibrate_is_refused(capsys, results):
    (results / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + b"\x00" * 40)
    assert_refused(capsys, results, ["calibrate", "--scenes", "k=bad.exr", "--no-plots"], "bad.exr", "damaged")


# ------------------------------------------------------------------ a study with a refused part
@pytest.mark.parametrize("scene, names", [
    ("a: {kind: bogus}", ["scenes.a.kind", "bogus"]),  # the schema: before the scene layer is asked
    ("a: {kind: inside, set: {albedo: 1.5}}", ["scene/a", "albedo"]),
])
def test_study_with_a_refused_part_fails_before_any_stage(capsys, results, monkeypatch, scene, names):
    from hazestudy import stages

    monkeypatch.setattr(stages, "references", lambda ctx: pytest.fail("a stage ran"))
    (results / "bad.yaml").write_text(TINY_PRESET + f"  {scene}\n  good: {{kind: inside}}\n")
    line = assert_refused(capsys, results, ["run", "--preset", "bad.yaml", "--out", "out"], "bad.yaml", *names)
    assert "scene/good" not in line  # only the refused part is named
    assert not (results / "out").exists()


# ------------------------------------------------------------------ damaged caches are recomputed
def _damage(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _one_damage_line(err: str, name: str) -> None:
    lines = [line for line in err.splitlines() if ": damaged " in line]
    assert len(lines) == 1 and name in lines[0] and "recomputing" in lines[0], err
    assert "Traceback" not in err


def test_damaged_render_in_the_cache_is_rerendered(capsys, results):
    assert cli.main(RENDER) == 0
    (path,) = paths.renders_dir().glob("*.exr")
    capsys.readouterr()
    _damage(path)
    assert cli.main(RENDER) == 0
    _one_damage_line(capsys.readouterr().err, path.name)
    assert exr.read_meta(path)["passes"] == 2


def test_damaged_partial_render_is_rerendered(capsys, results):
    from hazestudy.scenes import resolve

    spec = resolve("inside", dict(s.split("=") for s in SCENE[1::2]))
    digest = spec.digest(R.render_settings(4, 2, 0))
    partial = paths.cache_dir() / "partial" / f"inside-{digest}.npz"
    partial.parent.mkdir(parents=True)
    partial.write_bytes(b"PK\x03\x04 truncated")
    assert cli.main(RENDER + ["--seed", "0"]) == 0
    _one_damage_line(capsys.readouterr().err, partial.name)
    assert not partial.exists() and len(list(paths.renders_dir().glob("*.exr"))) == 1


def test_damaged_geometry_cache_is_recomputed(capsys, results):
    assert cli.main(MODEL) == 0
    (geometry,) = paths.cache_dir().glob("geometry-*.npz")
    _damage(geometry)
    capsys.readouterr()
    assert cli.main(MODEL) == 0
    _one_damage_line(capsys.readouterr().err, geometry.name)
    from hazestudy.engines.geometry import load_geometry

    assert load_geometry(geometry).sin_phi.shape == (8, 8)


def test_damaged_run_caches_are_found_before_the_run(results):
    from analysis.jsonio import write_json
    from hazestudy.study.cachecheck import discard_damaged

    out = results / "out"
    cache = paths.cache_dir(out)
    damaged = [cache / "validation.json", paths.calibration_file(out), paths.calibration_file(out, "pathtraced"),
               cache / "geometry-x.npz", cache / "partial" / "inside-x.npz", paths.renders_dir(out) / "inside-x.exr"]
    for i, path in enumerate(damaged):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes([b"[1, 2]", b"\x00\xff", b"{", b"PK", b"", b"v/1\x01"][i])
    good = write_json(cache / "other.json", {"digest": "x"})
    stream = io.StringIO()
    assert sorted(discard_damaged(out, stream)) == sorted(damaged)
    lines = stream.getvalue().splitlines()
    assert len(lines) == len(damaged) and all("damaged" in line for line in lines)
    assert good.exists() and not any(p.exists() for p in damaged)


# ------------------------------------------------------------------ an unusable libLLVM
def _cli_subprocess(tmp_path, env: dict, *argv) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(paths.ROOT), "HAZESTUDY_RESULTS": str(tmp_path / "results"), **env}
    return subprocess.run([sys.executable, "-m", "hazestudy.cli", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("content, reason", [
    (b"\x7fELF" + b"\0" * 64 + b"LLVM version 15.0.6\0", "libLLVM 15"),  # an old one under a versionless name
    (b"not a library", "not a shared library"),
], ids=["libLLVM 15 without a version in its name", "not a library"])
def test_unusable_libllvm_is_one_line(tmp_path, content, reason):
    lib = tmp_path / "libLLVM.so"
    lib.write_bytes(content)
    done = _cli_subprocess(tmp_path, {"DRJIT_LIBLLVM_PATH": str(lib)}, *RENDER, "--out", "x.exr")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert "cannot render here" in line and reason in line and str(lib) in line
    assert not (tmp_path / "x.exr").exists()
    doctor = _cli_subprocess(tmp_path, {"DRJIT_LIBLLVM_PATH": str(lib)}, "doctor")
    assert doctor.returncode == 1 and reason in doctor.stdout and "Traceback" not in doctor.stderr


def test_run_reports_damaged_caches_before_its_first_stage(results, monkeypatch, capsys):
    from hazestudy import stages
    from hazestudy.stages import pipeline
    from hazestudy.study.plan import study_from_dict

    class FirstStage(Exception):
        pass

    def references(ctx):
        raise FirstStage

    monkeypatch.setattr(stages, "STAGES", (("references", "references", (references,)),))
    target = paths.cache_dir(results / "out") / "validation.json"
    target.parent.mkdir(parents=True)
    target.write_bytes(b"\x00 not json")
    study = study_from_dict({"name": "t", "render": {"spp": 4, "passes": 2, "width": 8, "height": 8},
                             "scenes": {"a": {"kind": "inside"}}})
    with pytest.raises(FirstStage):
        pipeline.run_study(study, out=results / "out")
    _one_damage_line(capsys.readouterr().err, "validation.json")
    assert not target.exists()


# ================================================================== issue 19
# ------------------------------------------------------------------ a preset validated whole, before any work
_A = "  a: {kind: inside}\n"
BAD_PRESETS = {
    "render.sp typo": (TINY_PRESET.replace("spp", "sp") + _A, ["render.sp", "did you mean 'spp'"]),
    "unknown top-level key": (TINY_PRESET + _A + "bogus: 1\n", ["bogus", "unknown key"]),
    "spp 4.5": (TINY_PRESET.replace("spp: 4", "spp: 4.5") + _A, ["render.spp", "4.5"]),
    "values []": (TINY_PRESET + _A + "sweeps: {s: {base: a, param: g, values: []}}\n", ["sweeps.s.values"]),
    "values null": (TINY_PRESET + _A + "sweeps: {s: {base: a, param: g, values: null}}\n",
                    ["sweeps.s.values", "null"]),
    "agreement case with density noise": (
        TINY_PRESET + _A + "agreement: {cases: [{name: n, kind: inside, set: {noise_amplitude: 0.5}}]}\n",
        ["agreement.cases[0]", "discrete-ordinates"]),
    "seed twenty": (TINY_PRESET + _A + "seed: twenty\n", ["seed", "twenty"]),
    "seed -5": (TINY_PRESET + _A + "seed: -5\n", ["seed", "-5"]),
    "calibration.max_steps 0": (TINY_PRESET + _A + "calibration: {max_steps: 0}\n", ["calibration.max_steps"]),
    "calibration.method magic": (TINY_PRESET + _A + "calibration: {method: magic}\n",
                                 ["calibration.method", "magic"]),
    "map axis values []": (TINY_PRESET + _A + "maps: {maps: {m: {base: a, x: {param: g, values: []}, "
                                              "y: {param: h, values: [30]}}}}\n", ["maps.maps.m.x.values"]),
    "scene kind typo": (TINY_PRESET + "  a: {kind: insde}\n", ["scenes.a.kind", "did you mean 'inside'"]),
}


@pytest.mark.parametrize("text, names", list(BAD_PRESETS.values()), ids=list(BAD_PRESETS))
def test_preset_is_validated_whole_before_any_work(capsys, results, no_work, text, names):
    (results / "bad.yaml").write_text(text)
    line = assert_refused(capsys, results, ["run", "--preset", "bad.yaml", "--out", "out"], "bad.yaml", *names)
    assert "--seed" not in line  # run has no --seed flag
    assert not (results / "out").exists()


def test_shipped_presets_validate_against_the_schema():
    from hazestudy.study.plan import PRESET, read_preset, schema_problems

    for name in ("quick", "full"):
        raw = read_preset(paths.CONFIGS_DIR / f"{name}.yaml")
        assert list(schema_problems(PRESET, raw)) == [], name


def test_preset_that_is_a_folder_is_named_as_such(capsys, results, no_work):
    (results / "d").mkdir()
    assert_refused(capsys, results, ["run", "--preset", "d"], "d", "is a folder")


# ------------------------------------------------------------------ overwriting what the user did not give
SHADER = ["shader", "--method", "paper"]


def test_shader_export_never_writes_into_a_folder_of_other_files(capsys, results):
    readme = results / "README.md"
    readme.write_text("the user's own README\n")
    (results / "notes.txt").write_text("x")
    for out, reason in [("", "empty"), (".", "did not write"), ("notes.txt", "not a folder")]:
        assert_refused(capsys, results, SHADER + ["--out", out], "--out", reason)
    assert readme.read_text() == "the user's own README\n"
    # a new folder, then the same again (its own files replaced), then another method there
    assert run_cli(SHADER + ["--out", "exp"]) == 0
    assert run_cli(SHADER + ["--out", "exp"]) == 0
    assert run_cli(["shader", "--method", "exact", "--out", "exp"]) == 0
    names = {p.name for p in (results / "exp").iterdir()}
    assert "haze_exact.glsl" in names and "haze_paper.glsl" not in names
    capsys.readouterr()


def test_render_and_model_never_overwrite_a_file_they_did_not_write(capsys, results):
    (results / "t.exr").write_text("a text file, not a render")
    for command in (RENDER, RENDER + ["--engine", "disort"], MODEL):
        line = assert_refused(capsys, results, command + ["--out", "t.exr"], "t.exr", "not an EXR image", "--force")
        assert "recomputing" not in line
    assert (results / "t.exr").read_text() == "a text file, not a render"
    assert run_cli(RENDER + ["--out", "r.exr"]) == 0
    assert run_cli(MODEL + ["--out", "m.exr"]) == 0
    capsys.readouterr()
    other_size = [a.replace("width=8", "width=4") for a in RENDER]
    assert_refused(capsys, results, other_size + ["--out", "r.exr"], "r.exr", "another render", "--force")
    assert_refused(capsys, results, MODEL + ["--out", "r.exr"], "r.exr", "another render")
    assert_refused(capsys, results, RENDER + ["--out", "m.exr"], "m.exr", "another model image")
    assert run_cli(RENDER + ["--out", "r.exr"]) == 0  # the same product: reused
    assert "reusing" in capsys.readouterr().err
    assert run_cli(other_size + ["--out", "r.exr", "--force"]) == 0
    assert exr.read_meta(results / "r.exr")["params"]["width"] == 4


# ------------------------------------------------------------------ files that are not what they claim
def _scene_files() -> dict:
    text = (paths.SCENES_DIR / "inside.xml").read_bytes()
    return {"binary": (b"\x00\xff\xfe\x01" * 64, "not a text file"),
            "truncated": (text[: len(text) // 2], "not well-formed XML"),
            "malformed": (b'<scene version="3.0.0"><default name="hazestudy_kind" value="inside"/><shape type=',
                          "not well-formed XML"),
            "empty": (b"", "not well-formed XML")}


@pytest.mark.parametrize("name", ["binary", "truncated", "malformed", "empty"])
def test_scene_file_that_is_not_a_scene_is_one_line(capsys, results, no_work, name):
    content, reason = _scene_files()[name]
    (results / "scene.xml").write_bytes(content)
    assert_refused(capsys, results, ["render", "scene.xml", "--spp", "4", "--passes", "2"], "scene.xml", reason)


BAD_MAPS = {"mfp 'ten'": ('{"mfp": "ten"}', "mfp"), "mfp negative": ('{"mfp": -1}', "mfp"),
            "mfp NaN": ('{"mfp": NaN}', "mfp"), "mfp null": ('{"mfp": null}', "null"),
            "a list where an object is expected": ("[1, 2]", "must be an object")}


@pytest.mark.parametrize("flag", ["shader", "model"])
@pytest.mark.parametrize("text, reason", list(BAD_MAPS.values()), ids=list(BAD_MAPS))
def test_bad_calibration_json_is_one_line_naming_the_file(capsys, results, no_work, flag, text, reason):
    (results / "c.json").write_text('{"scenes": {"inside": {"map": %s}}}' % text)
    argv = SHADER + ["--params", "c.json", "--out", "exp"] if flag == "shader" else MODEL + ["--calibration", "c.json"]
    assert_refused(capsys, results, argv, "c.json", reason)


def test_model_calibration_key_joint_works(capsys, results):
    (results / "c.json").write_text('{"scenes": {"inside": {"map": {"delta": 0.1}}}, "joint": {"map": {"delta": 0.05}}}')
    assert run_cli(MODEL + ["--calibration", "c.json", "--calibration-key", "joint", "--out", "m.exr"]) == 0
    meta = exr.read_meta(results / "m.exr")
    assert meta["model_params"]["delta"] == 0.05 and meta["param_sources"]["delta"] == "calibration:joint"


# ------------------------------------------------------------------ the rest of the command line
@pytest.mark.parametrize("argv, names", [
    (["run", "--scheduler", "garbage"], ["--scheduler", "garbage"]),
    (["bench", "integrator", "--kinds", "outside"], ["--kinds", "outside"]),
    (["bench", "integrator", "--cases", "gaussian"], ["--cases", "gaussian"]),
    (["bench", "integrator", "--kinds", ""], ["--kinds"]),
    (["bench", "shader", "--shader-px", "0"], ["--shader-px"]),
    (["bench", "shader", "--frames", "0"], ["--frames"]),
    (RENDER + ["--set", "albedo=0.9", "--set", "albedo=0.8"], ["--set albedo", "twice"]),
    (MODEL + ["--param", "a=0.5", "--param", "a=0.6"], ["--param a", "twice"]),
    (MODEL + ["--param", "a=2"], ["--param a", "[0, 1]"]),
    (MODEL + ["--param", "delta=nan"], ["--param delta"]),
])
def test_command_line_is_checked_before_work(capsys, results, no_work, monkeypatch, argv, names):
    from hazestudy.benchmarks import registry

    for name in registry.BENCHMARKS:
        monkeypatch.setitem(registry.BENCHMARKS, name, (lambda args: pytest.fail("a benchmark ran"), ""))
    assert_refused(capsys, results, argv, *names)


def test_calibrate_keys_are_checked_before_any_geometry(capsys, results):
    assert run_cli(RENDER + ["--out", "r.exr"]) == 0
    assert run_cli(MODEL + ["--out", "m.exr"]) == 0
    import shutil

    shutil.rmtree(paths.cache_dir(), ignore_errors=True)
    capsys.readouterr()
    for scenes, names in [(["=r.exr"], ["=r.exr"]), (["k=r.exr", "k=r.exr"], ["'k'", "twice"]),
                          (["k=r.exr,,r.exr"], ["k=r.exr,,r.exr"]), (["inside=m.exr"], ["m.exr", "model image"])]:
        assert_refused(capsys, results, ["calibrate", "--scenes", *scenes, "--no-plots"], *names)
    assert not paths.cache_dir().exists()


def test_unusable_libllvm_with_the_disort_engine_is_one_line(tmp_path):
    lib = tmp_path / "libLLVM.so"
    lib.write_bytes(b"not a library")
    done = _cli_subprocess(tmp_path, {"DRJIT_LIBLLVM_PATH": str(lib)}, *RENDER, "--engine", "disort", "--out", "x.exr")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert "cannot render here" in line and str(lib) in line
    assert not (tmp_path / "x.exr").exists()


# ------------------------------------------------------------------ faults: a full disk
@pytest.fixture()
def full_disk(tmp_path, monkeypatch, pytestconfig):
    """A folder on a full disk: a 64 KiB tmpfs, filled but for 2 KiB, where this machine lets
    the test mount one (root); otherwise an ENOSPC injected at the rename that ends every
    write into it (analysis.atomic). The test's output says which ran."""
    import errno
    import shutil

    from analysis import atomic

    mount = tmp_path / "disk"
    mount.mkdir()
    mode = "tmpfs"
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
                                 capture_output=True).returncode == 0
    except OSError:  # no mount command
        mounted = False
    if mounted:
        free = shutil.disk_usage(mount).free
        (mount / "filler").write_bytes(b"\0" * max(0, free - 2048))
    else:
        mode = "injected ENOSPC"

        class FullOs:
            def __getattr__(self, name):
                return getattr(os, name)

            @staticmethod
            def replace(src, dst):
                if not str(Path(dst).resolve()).startswith(str(mount.resolve())):
                    return os.replace(src, dst)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

        monkeypatch.setattr(atomic, "os", FullOs())
    with pytestconfig.pluginmanager.getplugin("capturemanager").global_and_fixture_disabled():
        print(f"\n[full-disk test: {mode}]", flush=True)
    yield mount
    if mode == "tmpfs":
        subprocess.run(["umount", str(mount)], check=False)


FULL_DISK_COMMANDS = {
    "render": ["render", "inside", "--set", "width=32", "--set", "height=32", "--spp", "1", "--passes", "2"],
    "render --engine disort": ["render", "inside", "--set", "width=32", "--set", "height=32", "--engine", "disort"],
    "model": ["model", "inside", "--set", "width=32", "--set", "height=32"],
    "shader": ["shader", "--method", "table", "--out", "{disk}/exp"],
    "params --glsl": ["params", "--laws", "{tmp}/laws.json", "--glsl", "{disk}/laws"],
    "calibrate": ["calibrate", "--scenes", "k={tmp}/r.exr", "--max-steps", "50", "--no-joint", "--quiet",
                  "--out", "{disk}/res"],
}


@pytest.mark.parametrize("name", list(FULL_DISK_COMMANDS))
def test_full_disk_is_one_line_and_leaves_nothing_half_written(capsys, tmp_path, monkeypatch, full_disk, name):
    import re

    if name == "params --glsl":  # its input on another disk
        (tmp_path / "laws.json").write_text(json.dumps(laws_document()))
    if name == "calibrate":  # its input on another disk
        monkeypatch.setattr(paths, "RESULTS_DIR", tmp_path / "elsewhere")
        assert R.render(*_tiny_spec(), out=tmp_path / "r.exr", spp=2, passes=2, stream=io.StringIO())
    monkeypatch.setattr(paths, "RESULTS_DIR", full_disk / "res")
    before = files_under(full_disk)
    argv = [a.format(disk=full_disk, tmp=tmp_path) for a in FULL_DISK_COMMANDS[name]]
    capsys.readouterr()
    rc = run_cli(argv)
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err, err
    (line,) = [x for x in err.splitlines() if "error:" in x]
    assert line == err.strip().splitlines()[-1]
    assert "no space left" in line and "needed" in line and str(full_disk) in line, line
    left = files_under(full_disk) - before
    assert not [p for p in left if ".tmp" in p.name], left  # no temporary
    assert not any(p.suffix in (".exr", ".json", ".glsl", ".png") for p in left), left  # no product, no half export
    for p in left:  # only a partial render that lets a rerun resume, named in the line
        assert p.suffix == ".npz" and "partial" in p.parts and p.name in line, left
        assert len(np.load(full_disk / p)["pass_times"]) >= 1
    assert re.search(r"(about|more than) [\d.]+ (bytes|KiB|MiB)", line), line


def _tiny_spec():
    from hazestudy.scenes import resolve

    return (resolve("inside", dict(s.split("=") for s in SCENE[1::2])),)


# ------------------------------------------------------------------ faults: Ctrl-C
def _interrupt_in(monkeypatch, module, attribute):
    """Make ``module.attribute`` fail as Dr.Jit does on Ctrl-C: a RuntimeError raised while
    handling the KeyboardInterrupt (three chained tracebacks before)."""
    def interrupted(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise RuntimeError("drjit: the callback raised KeyboardInterrupt") from exc

    monkeypatch.setattr(module, attribute, interrupted)


@pytest.mark.parametrize("argv, target", [
    (RENDER, ("hazestudy.commands.render", "render")),
    (RENDER + ["--engine", "disort"], ("hazestudy.engines.disort", "image")),
    (MODEL, ("hazestudy.commands.model", "model_image")),
    (["calibrate", "--scenes", "k=r.exr", "--no-plots"], ("hazestudy.commands.calibrate", "read_meta")),
    (["run", "--preset", "quick", "--out", "out"], ("hazestudy.commands.run", "run_study")),
    (["shader", "--method", "paper", "--out", "exp"], ("hazestudy.commands.shader", "export_shader")),
    (["bench", "model"], ("hazestudy.benchmarks.registry", "bench_model")),
    (["doctor"], ("hazestudy.commands.doctor", "report")),
])
def test_ctrl_c_on_every_command_is_one_line(capsys, results, monkeypatch, argv, target):
    import importlib

    (results / "r.exr").write_bytes(b"v/1\x01")
    _interrupt_in(monkeypatch, importlib.import_module(target[0]), target[1])
    rc = run_cli(argv)
    err = capsys.readouterr().err
    assert rc == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == f"hazestudy {argv[0]}: interrupted"


def test_ctrl_c_during_a_render_then_resume(tmp_path):
    """A real SIGINT in a pass: exit 130, one 'interrupted' line; the rerun resumes and its
    header's load_and_write_s is this run's own (not negative)."""
    import signal

    env = {**os.environ, "PYTHONPATH": str(paths.ROOT), "HAZESTUDY_RESULTS": str(tmp_path / "results")}
    argv = [sys.executable, "-m", "hazestudy.cli", "render", "inside", "--set", "width=16", "--set", "height=16",
            "--spp", "16", "--passes", "40", "--out", "x.exr"]
    # a suite run from a background job inherits SIGINT ignored (the shell's rule for background
    # jobs), and Python then installs no handler: give the child the default disposition
    p = subprocess.Popen(argv, cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    for line in p.stderr:
        if "pass 2/40" in line:
            p.send_signal(signal.SIGINT)
            break
    err = p.stderr.read()
    p.stderr.close()
    assert p.wait(timeout=120) == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "hazestudy render: interrupted"
    done = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and "resuming after" in done.stderr, done.stderr
    meta = exr.read_meta(tmp_path / "x.exr")
    assert meta["resumed_after_passes"] >= 2 and meta["load_and_write_s"] >= 0


# ------------------------------------------------------------------ faults: a kill in the calibration stage
def test_each_calibration_file_is_written_when_its_fit_finishes(tmp_path, monkeypatch):
    from hazestudy.stages import calibration as stage
    from hazestudy.study.cluster import InProcess, Task

    monkeypatch.setattr(stage, "calibration_task", lambda *args: {"scenes": {}, "joint": None, "fit": args[0]})

    def killed(*args):
        raise KeyboardInterrupt

    first = tmp_path / "calibration.json"
    tasks = [Task("calibration-a", stage.calibrate_and_write, (str(first), str(tmp_path), "a", {"x": "disort"}, "one"),
                  "the main calibration"),
             Task("calibration-b", killed, (), "the path-traced calibration")]
    with pytest.raises(KeyboardInterrupt):
        InProcess().run(tasks, type("P", (), {"step": lambda *a: None})())
    from analysis.jsonio import read_json

    written = read_json(first, "calibration")
    assert written["inputs_digest"] == "a" and written["fit"] == "one"  # the finished fit is on disk for the rerun


# ------------------------------------------------------------------ faults: two identical renders at once
def test_two_identical_renders_render_once(tmp_path):
    """The second of two identical renders waits on the first's lock (beside its partial file),
    then reuses the image the first wrote instead of rendering again."""
    import fcntl
    import shutil

    env = {**os.environ, "PYTHONPATH": str(paths.ROOT), "HAZESTUDY_RESULTS": str(tmp_path / "results")}
    args = ["render", "inside", *SCENE, "--spp", "4", "--passes", "2"]
    assert subprocess.run([sys.executable, "-m", "hazestudy.cli", *args, "--out", "first.exr"], cwd=tmp_path,
                          env=env, capture_output=True, timeout=300).returncode == 0
    digest = exr.read_meta(tmp_path / "first.exr")["digest"]
    lock_path = tmp_path / "results" / "cache" / "partial" / f"inside-{digest}.lock"
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a+b") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # "the first render", still running
        second = subprocess.Popen([sys.executable, "-m", "hazestudy.cli", *args, "--out", "x.exr"], cwd=tmp_path,
                                  env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        waiting = second.stderr.readline()
        assert "waiting for it" in waiting, waiting
        shutil.copy(tmp_path / "first.exr", tmp_path / "x.exr")  # "the first render" finishes
        fcntl.flock(lock, fcntl.LOCK_UN)
    rest = second.stderr.read()
    second.stderr.close()
    assert second.wait(timeout=300) == 0, rest
    assert "reusing" in rest and " pass " not in rest, rest  # it rendered nothing itself
    assert not lock_path.exists()
