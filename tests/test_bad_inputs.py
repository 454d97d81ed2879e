"""Every bad input or damaged file is answered with one clear line (issue 11).

Each refusal: a non-zero exit, exactly one line on stderr naming the flag or file and
what is wrong, no traceback, no file left behind, and (for output paths) no render
started. Each damaged cache entry: one line naming it, then it is recomputed.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from analysis import exr
from hazestudy import cli
from hazestudy.infra import paths
from hazestudy.engines import pathtracer as R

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
    (b"name: [unclosed\n", "not a readable YAML"), (TINY_PRESET.encode() + b"  - 1\n", "'scenes' must be"),
], ids=["a list", "binary", "a parse error", "scenes a list"])
def test_damaged_preset_is_refused(capsys, results, no_work, content, reason):
    (results / "bad.yaml").write_bytes(content)
    assert_refused(capsys, results, ["run", "--preset", "bad.yaml"], "bad.yaml", reason)


def test_damaged_render_given_to_calibrate_is_refused(capsys, results):
    (results / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + b"\x00" * 40)
    assert_refused(capsys, results, ["calibrate", "--scenes", "k=bad.exr", "--no-plots"], "bad.exr", "damaged")


# ------------------------------------------------------------------ a study with a refused part
@pytest.mark.parametrize("scene, names", [
    ("a: {kind: bogus}", ["scene/a", "bogus"]),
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
