#!/usr/bin/env python3
"""Try well over 100 bad inputs against the ``hazestudy`` CLI and tabulate the answers.

Each case runs ``python -m hazestudy.cli ...`` in a fresh folder of its own (its own
results folder, ``HAZESTUDY_RESULTS``) with a short timeout. A refusal is answered well
when it exits non-zero with exactly one line on stderr, no traceback and no file or
folder left behind; a damaged cache entry is answered well when the command succeeds
and prints exactly one line naming the entry as damaged. Usage::

    python scripts/bad_inputs.py [--tree DIR] [--jobs 2] [--only WORD] [--timeout 90]

``--tree`` is the source tree to test (default: this one), so the count before a
change can be taken from an export of the older commit.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import hashlib
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

SCENE = ["inside", "--set", "width=8", "--set", "height=8", "--set", "h=30", "--set", "eye_z=10"]
RENDER = ["render", *SCENE, "--spp", "4", "--passes", "2"]
MODEL = ["model", *SCENE]
PRESET = "name: t\nrender: {spp: 4, passes: 2, width: 8, height: 8}\nscenes:\n"
FAKE_LLVM15 = b"\x7fELF" + b"\0" * 64 + b"LLVM version 15.0.6\0"
REAL_LLVM15 = "/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1"
GOOD_CAL = '{"scenes": {"inside": {"map": {"delta": 0.1}}}}'


@dataclass
class Case:
    label: str
    argv: list
    files: dict = field(default_factory=dict)  #: relative path -> bytes/str written before (None: a folder)
    env: dict = field(default_factory=dict)  #: extra environment ({dir} is the case's folder)
    expect: str = "refuse"  #: "refuse", "recompute" (damaged cache) or "doctor" (report, exit 1)
    damage: str = ""  #: for "recompute": a glob (in the case folder) of the product to truncate after a first run
    setup: list = field(default_factory=list)  #: a command run first (must succeed), e.g. a render to calibrate


def _numbers() -> list[Case]:
    cases = [Case(f"render --spp {v}", RENDER + ["--spp", v]) for v in
             ("0", "-1", "1e12", "4294967295", "abc", "", str(2**24 + 1))]
    cases += [Case(f"render --passes {v}", RENDER + ["--passes", v]) for v in ("0", "1", "-3", "1e3", "99999999")]
    cases += [Case(f"render --seed {v}", RENDER + ["--seed", v]) for v in ("-1", str(2**32), "1.5", "x")]
    calibrate = ["calibrate", "--scenes", "k=r.exr", "--no-plots", "--no-joint"]
    cases += [Case(f"calibrate --max-steps {v}", calibrate + ["--max-steps", v], setup=RENDER + ["--out", "r.exr"])
              for v in ("0", "-5", "1e3", "abc")]
    cases += [Case("calibrate --max-pixels -1", calibrate + ["--max-pixels", "-1"], setup=RENDER + ["--out", "r.exr"]),
              Case("calibrate --seed -1", calibrate + ["--seed", "-1"], setup=RENDER + ["--out", "r.exr"])]
    cases += [Case(f"bench {' '.join(a)}", ["bench", *a]) for a in (
        ["nosuch"], ["medium", "--width", "0"], ["medium", "--width", "1e9"], ["medium", "--spp", "0"],
        ["medium", "--passes", "1"], ["medium", "--repeats", "0"], ["medium", "--taus", "-1"],
        ["medium", "--taus", "nan"], ["medium", "--json", "x.txt"], ["medium", "--json", "/proc/hz/x.json"])]
    return cases


def _scene_parameters() -> list[Case]:
    sets = ("width", "=3", "width=0", "width=-8", "width=abc", "albedo=1.5", "albedo=-0.1", "mfp=0", "g=1",
            "g=-1.5", "h=abc", "sun_elevation=200", "bogus=1", "noise_amplitude=x", "profile=nosuch", "fov=0",
            "fov=180")
    cases = [Case(f"render --set {s}", RENDER + ["--set", s]) for s in sets]
    cases += [Case("render nosuch", ["render", "nosuch"]), Case("render (no scene)", ["render"]),
              Case("render ''", ["render", ""]), Case("render --engine nosuch", RENDER + ["--engine", "nosuch"]),
              Case("render --engine disort, noisy scene", RENDER + ["--engine", "disort", "--set",
                                                                     "noise_amplitude=0.5"])]
    cases += [Case(f"model {' '.join(a)}", ["model", *a]) for a in (
        ["probe"], ["nosuch"], [*SCENE[:3], "--param", "bogus=1"], [*SCENE[:3], "--param", "delta=1,2"],
        [*SCENE[:3], "--param", "lambda=-1"], [*SCENE[:3], "--param", "lambda=abc"],
        [*SCENE[:3], "--param", "n0=1,2"], [*SCENE[:3], "--method", "nosuch"])]
    return cases


def _output_paths() -> list[Case]:
    outs = {"image.png": {}, "": {}, "notes.txt": {"notes.txt": "x"}, "notes.txt/sub/x.exr": {"notes.txt": "x"},
            "folder.exr": {"folder.exr": None}, "/proc/hz/x.exr": {}, "/sys/hz": {}, "a" * 300 + ".exr": {},
            "deep/" + "b" * 256 + "/x.exr": {}, "renders.v2.txt": {}}
    cases = [Case(f"render --out {o[:40]!r}", RENDER + ["--out", o], files=f) for o, f in outs.items()]
    cases += [Case(f"render --engine disort --out {o!r}", RENDER + ["--engine", "disort", "--out", o], files=f)
              for o, f in list(outs.items())[:4]]
    cases += [Case(f"model --out {o[:40]!r}", MODEL + ["--out", o], files=f) for o, f in list(outs.items())[:6]]
    cases += [Case(f"run --out {o!r}", ["run", "--out", o], files={"notes.txt": "x"})
              for o in ("notes.txt", "", "/proc/hz")]
    return cases


def _named_files() -> list[Case]:
    bad = {"a list": b"[1, 2]", "binary": b"\x00\xff\xfe\x01" * 8, "a parse error": b'{"scenes": {', "empty": b""}
    cases = [Case(f"model --calibration ({k})", MODEL + ["--calibration", "cal.json"], files={"cal.json": v})
             for k, v in bad.items()]
    cases += [Case("model --calibration typo.json", MODEL + ["--calibration", "typo.json"]),
              Case("model --calibration ''", MODEL + ["--calibration", ""]),
              Case("model --calibration (a folder)", MODEL + ["--calibration", "d"], files={"d": None}),
              Case("model --calibration-key nosuch", MODEL + ["--calibration", "c.json", "--calibration-key", "nosuch"],
                   files={"c.json": GOOD_CAL}),
              Case("model --calibration-key nosuch (no calibration)", MODEL + ["--calibration-key", "nosuch"]),
              Case("model, damaged default calibration", MODEL, files={"results/calibration.json": b"{"})]
    yaml = {"a list": b"- 1\n- 2\n", "binary": b"\x00\xff\xfe" * 20, "a parse error": b"name: [unclosed\n",
            "scenes a list": (PRESET + "  - 1\n").encode(), "no render": b"name: t\nscenes: {a: {kind: inside}}\n",
            "unknown kind": (PRESET + "  a: {kind: bogus}\n").encode(),
            "albedo 1.5": (PRESET + "  a: {kind: inside, set: {albedo: 1.5}}\n").encode(),
            "passes 1": PRESET.replace("passes: 2", "passes: 1").encode() + b"  a: {kind: inside}\n",
            "stability case albedo 1.5": (PRESET + "  a: {kind: inside}\nstability:\n  render:\n"
                                          "    - {name: x, kind: inside, set: {albedo: 1.5}}\n").encode(),
            "validation spp x": (PRESET + "  a: {kind: inside}\nvalidation: {spp: x}\n").encode()}
    cases += [Case(f"run --preset ({k})", ["run", "--preset", "bad.yaml", "--out", "out"], files={"bad.yaml": v})
              for k, v in yaml.items()]
    cases += [Case("run --preset nosuch", ["run", "--preset", "nosuch"]),
              Case("run --preset ''", ["run", "--preset", ""]),
              Case("run --preset (a folder)", ["run", "--preset", "d.yaml"], files={"d.yaml": None})]
    cases += [Case(f"calibrate --scenes {s}", ["calibrate", "--scenes", s, "--no-plots"], files={"bad.exr": b"v/1\x01"})
              for s in ("k=missing.exr", "k=bad.exr", "nokey", "k=")]
    cases += [Case("calibrate (no renders)", ["calibrate"]),
              Case("calibrate --method nosuch", ["calibrate", "--method", "nosuch"])]
    return cases


def _damaged_caches() -> list[Case]:
    out = ["--out", "o.exr"]
    return [Case("render: truncated EXR in the cache", RENDER, expect="recompute", damage="results/renders/*.exr"),
            Case("render: truncated EXR at --out", RENDER + out, expect="recompute", damage="o.exr"),
            Case("render --engine disort: truncated EXR in the cache", RENDER + ["--engine", "disort"],
                 expect="recompute", damage="results/renders/*.exr"),
            Case("render: truncated partial .npz", RENDER, expect="recompute", damage="partial"),
            Case("model: truncated geometry .npz", MODEL, expect="recompute", damage="results/cache/geometry-*.npz")]


def _llvm() -> list[Case]:
    env = {"DRJIT_LIBLLVM_PATH": "{dir}/libLLVM.so"}
    libs = {"missing": None, "garbage": b"not a library", "empty": b"", "fake libLLVM 15, no version in the name":
            FAKE_LLVM15}
    cases = [Case(f"render, DRJIT_LIBLLVM_PATH {k}", RENDER + ["--out", "x.exr"], env=env,
                  files={} if v is None else {"libLLVM.so": v}) for k, v in libs.items()]
    cases += [Case(f"doctor, DRJIT_LIBLLVM_PATH {k}", ["doctor"], env=env,
                   files={} if v is None else {"libLLVM.so": v}, expect="doctor") for k, v in libs.items()]
    if os.path.exists(REAL_LLVM15):
        real = (("render", RENDER + ["--out", "x.exr"], "refuse"), ("doctor", ["doctor"], "doctor"))
        cases += [Case(f"{c}, the real libLLVM 15 as libLLVM.so", argv, env=env,
                       files={"libLLVM.so": Path(REAL_LLVM15)}, expect=expect) for c, argv, expect in real]
    return cases


def _cli() -> list[Case]:
    return [Case("(no command)", []), Case("nosuch", ["nosuch"]), Case("render --bogus", RENDER + ["--bogus"])]


# ------------------------------------------------------------------ issue 19 and beyond (helper "inputs")
SCENE_XML = Path(__file__).resolve().parent.parent / "scenes" / "inside.xml"  # this checkout's scene file
CAL_MAPS = {"mfp 'ten'": '{"mfp": "ten"}', "mfp negative": '{"mfp": -1}', "mfp NaN": '{"mfp": NaN}',
            "mfp null": '{"mfp": null}', "a 2": '{"a": 2}', "mfp a list of 2": '{"mfp": [1, 2]}'}
SHADER = ["shader", "--method", "paper"]


def _cal_file(map_text: str) -> str:
    return '{"scenes": {"inside": {"map": %s}}}' % map_text


def _preset_cases() -> list[Case]:
    a = "  a: {kind: inside}\n"
    bad = {"render.sp typo": PRESET.replace("spp", "sp") + a, "unknown top-level key": PRESET + a + "bogus: 1\n",
           "spp 4.5": PRESET.replace("spp: 4", "spp: 4.5") + a, "values []": PRESET + a +
           "sweeps: {s: {base: a, param: g, values: []}}\n", "values null": PRESET + a +
           "sweeps: {s: {base: a, param: g, values: null}}\n", "agreement case with noise": PRESET + a +
           "agreement: {cases: [{name: n, kind: inside, set: {noise_amplitude: 0.5}}]}\n",
           "seed twenty": PRESET + a + "seed: twenty\n", "seed -5": PRESET + a + "seed: -5\n",
           "calibration.max_steps 0": PRESET + a + "calibration: {max_steps: 0}\n",
           "calibration.method magic": PRESET + a + "calibration: {method: magic}\n",
           "calibration.max_stps typo": PRESET + a + "calibration: {max_stps: 10}\n",
           "width true": PRESET.replace("width: 8", "width: true") + a, "threads 0": PRESET.replace(
               "height: 8", "height: 8, threads: 0") + a, "integrator nosuch": PRESET.replace(
               "height: 8", "height: 8, integrator: nosuch") + a, "truth width 0": PRESET + a + "truth: {width: 0}\n",
           "scene kind insde": PRESET + "  a: {kind: insde}\n", "set a list": PRESET + "  a: {kind: inside, set: [1]}\n",
           "map axis values []": PRESET + a + "maps: {maps: {m: {base: a, x: {param: g, values: []}, y: {param: h, "
           "values: [30]}}}}\n", "map base unknown": PRESET + a + "maps: {maps: {m: {base: b, x: {param: g, "
           "values: [0]}, y: {param: h, values: [30]}}}}\n", "sweep values duplicate": PRESET + a +
           "sweeps: {s: {base: a, param: g, values: [0.1, 0.1]}}\n", "stability case without name": PRESET + a +
           "stability: {render: [{kind: inside}]}\n", "shader_cost px 8": PRESET + a + "shader_cost: {px: 8}\n",
           "validation cases of two": PRESET + a + "validation: {cases: [[0.9, 1]]}\n",
           "name a list": PRESET.replace("name: t", "name: [t]") + a,
           "description a mapping": PRESET + a + "description: {x: 1}\n"}
    cases = [Case(f"run --preset ({k})", ["run", "--preset", "bad.yaml", "--out", "out"], files={"bad.yaml": v})
             for k, v in bad.items()]
    cases += [Case("run --preset (a folder, no suffix)", ["run", "--preset", "d"], files={"d": None}),
              Case("run --preset sub/missing.yaml", ["run", "--preset", "sub/missing.yaml"]),
              Case("run --preset quik (typo)", ["run", "--preset", "quik"]),
              Case("run --scheduler garbage", ["run", "--scheduler", "garbage", "--preset", "bad.yaml", "--out", "out"],
                   files={"bad.yaml": PRESET + a})]
    return cases


def _scene_file_cases() -> list[Case]:
    text = SCENE_XML.read_bytes()
    files = {"binary": b"\x00\xff\xfe\x01" * 64, "truncated": text[: len(text) // 2], "empty": b"",
             "malformed (kind declared)": b'<scene version="3.0.0"><default name="hazestudy_kind" value="inside"/>'
             b"<shape type=", "unknown kind": text.replace(b'value="inside"', b'value="nosuch"')}
    cases = [Case(f"render scene.xml ({k})", ["render", "scene.xml", "--spp", "4", "--passes", "2"],
                  files={"scene.xml": v}) for k, v in files.items()]
    cases += [Case("render missing.xml", ["render", "missing.xml"])]
    return cases


def _calibration_json_cases() -> list[Case]:
    cases = [Case(f"shader --params ({k})", SHADER + ["--params", "c.json", "--out", "exp"],
                  files={"c.json": _cal_file(v)}) for k, v in CAL_MAPS.items()]
    cases += [Case(f"model --calibration ({k})", MODEL + ["--calibration", "c.json"], files={"c.json": _cal_file(v)})
              for k, v in CAL_MAPS.items()]
    lists = {"scenes a list": '{"scenes": [1, 2]}', "scene a list": '{"scenes": {"inside": [1]}}',
             "map a list": '{"scenes": {"inside": {"map": [1]}}}', "joint a list": '{"joint": [1]}'}
    cases += [Case(f"shader --params ({k})", SHADER + ["--params", "c.json", "--out", "exp"], files={"c.json": v})
              for k, v in lists.items()]
    joint = '{"scenes": {"inside": {"map": {"delta": 0.1}}}, "joint": {"map": {"delta": 0.05}}}'
    cases += [Case("model --calibration-key joint (valid)", MODEL + ["--calibration", "c.json", "--calibration-key",
                                                                      "joint", "--out", "m.exr"],
                   files={"c.json": joint}, expect="ok"),
              Case("shader --key joint (valid)", SHADER + ["--params", "c.json", "--key", "joint", "--out", "exp"],
                   files={"c.json": joint}, expect="ok"),
              Case("shader --key nosuch", SHADER + ["--params", "c.json", "--key", "nosuch", "--out", "exp"],
                   files={"c.json": joint})]
    return cases


def _overwrite_cases() -> list[Case]:
    mine = {"README.md": "the user's own README\n"}
    small4 = [a.replace("=8", "=4") for a in SCENE]  # the same scene at 4 x 4 px
    render4, model4 = ["render", *small4, "--spp", "4", "--passes", "2"], ["model", *small4]
    cases = [Case("shader --out '' (README.md in the folder)", SHADER + ["--out", ""], files=mine),
              Case("shader --out . (README.md in it)", SHADER + ["--out", "."], files=mine),
              Case("shader --out d (a folder of other files)", SHADER + ["--out", "d"], files={"d/README.md": "x"}),
              Case("shader --out notes.txt (an existing file)", SHADER + ["--out", "notes.txt"],
                   files={"notes.txt": "x"}),
              Case("render --out o.exr (a text file)", RENDER + ["--out", "o.exr"], files={"o.exr": "text"}),
              Case("render --out o.exr (a render of another size)", RENDER + ["--out", "o.exr"],
                   setup=render4 + ["--out", "o.exr"]),
              Case("render --out o.exr (a model image)", RENDER + ["--out", "o.exr"], setup=MODEL + ["--out", "o.exr"]),
              Case("render --engine disort --out o.exr (a text file)", RENDER + ["--engine", "disort", "--out",
                                                                                  "o.exr"], files={"o.exr": "text"}),
              Case("model --out o.exr (a text file)", MODEL + ["--out", "o.exr"], files={"o.exr": "text"}),
              Case("model --out o.exr (a render)", MODEL + ["--out", "o.exr"], setup=RENDER + ["--out", "o.exr"]),
              Case("model --out o.exr (a model of another size)", MODEL + ["--out", "o.exr"],
                   setup=model4 + ["--out", "o.exr"])]
    return cases


def _command_line_cases() -> list[Case]:
    env = {"DRJIT_LIBLLVM_PATH": "{dir}/libLLVM.so"}
    cases = [Case("render --engine disort, DRJIT_LIBLLVM_PATH garbage", RENDER + ["--engine", "disort", "--out",
                                                                                  "x.exr"],
                  env=env, files={"libLLVM.so": b"not a library"}),
             Case("model, DRJIT_LIBLLVM_PATH garbage", MODEL + ["--out", "x.exr"], env=env,
                  files={"libLLVM.so": b"not a library"})]
    cases += [Case(f"bench integrator {' '.join(a)}", ["bench", "integrator", *a]) for a in (
        ["--kinds", "outside"], ["--cases", "gaussian"], ["--kinds", ""], ["--cases", ""], ["--kinds", "inside,,x"])]
    cases += [Case(f"bench shader {' '.join(a)}", ["bench", "shader", *a]) for a in (
        ["--shader-px", "0"], ["--frames", "0"], ["--shader-px", "-4"], ["--frames", "x"])]
    setup = RENDER + ["--out", "r.exr"]
    cases += [Case("calibrate --scenes =r.exr", ["calibrate", "--scenes", "=r.exr", "--no-plots"], setup=setup),
              Case("calibrate --scenes k=r.exr k=r.exr (duplicate key)", ["calibrate", "--scenes", "k=r.exr",
                                                                           "k=r.exr", "--no-plots"], setup=setup),
              Case("calibrate --scenes k=r.exr,,r.exr", ["calibrate", "--scenes", "k=r.exr,,r.exr", "--no-plots"],
                   setup=setup),
              Case("calibrate --scenes inside=<model EXR>", ["calibrate", "--scenes", "inside=m.exr", "--no-plots"],
                   setup=MODEL + ["--out", "m.exr"]),
              Case("calibrate --out notes.txt", ["calibrate", "--scenes", "k=r.exr", "--out", "notes.txt"],
                   files={"notes.txt": "x"}, setup=setup)]
    cases += [Case(f"render --set {a} --set {b} (duplicate)", RENDER + ["--set", a, "--set", b])
              for a, b in (("albedo=0.9", "albedo=0.8"), ("width=8", "width=4"))]
    cases += [Case("shader --set g=0.1 --set g=0.2 (duplicate)", SHADER + ["--set", "g=0.1", "--set", "g=0.2",
                                                                          "--out", "exp"])]
    cases += [Case(f"model --param {v}", MODEL + ["--param", v]) for v in (
        "a=2", "a=-0.1", "delta=nan", "delta=0", "lambda=inf", "delta=-1", "a=0.5 (twice)")]
    cases[-1] = Case("model --param a=0.5 --param a=0.6 (duplicate)", MODEL + ["--param", "a=0.5", "--param", "a=0.6"])
    cases += [Case(f"render --set {v}", RENDER + ["--set", v]) for v in ("h=nan", "h=inf", "albedo=nan", "g=0.7,0.7")]
    cases += [Case(f"render --threads {v}", RENDER + ["--threads", v]) for v in ("0", "99999")]
    cases += [Case("shader --method nosuch", ["shader", "--method", "nosuch", "--out", "exp"]),
              Case("shader --scene nosuch", SHADER + ["--scene", "nosuch", "--out", "exp"]),
              Case("shader --params missing.json", SHADER + ["--params", "missing.json", "--out", "exp"]),
              Case("shader --set albedo=2", SHADER + ["--set", "albedo=2", "--out", "exp"])]
    return cases


def new_cases() -> list[Case]:
    return _preset_cases() + _scene_file_cases() + _calibration_json_cases() + _overwrite_cases() + \
        _command_line_cases()


def all_cases() -> list[Case]:
    return _numbers() + _scene_parameters() + _output_paths() + _named_files() + _damaged_caches() + _llvm() + \
        _cli() + new_cases()


# ------------------------------------------------------------------ running one case
@dataclass
class Answer:
    rc: object  #: exit status, or "timeout"
    stdout: str
    stderr: str
    leftovers: list


def prepare(case: Case, folder: Path) -> None:
    for rel, content in case.files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if content is None:
            p.mkdir()
        elif isinstance(content, Path):
            p.symlink_to(content)
        else:
            p.write_bytes(content.encode() if isinstance(content, str) else content)


def snapshot(folder: Path) -> set:
    """Every folder and file under ``folder``, files with a hash of their content (so a file
    overwritten counts as left behind: ``~name``)."""
    found = set()
    for root, dirs, files in os.walk(folder):
        found.update(os.path.relpath(os.path.join(root, n), folder) + "/" for n in dirs)
        for n in files:
            p = os.path.join(root, n)
            try:
                digest = hashlib.sha256(Path(p).read_bytes()).hexdigest()[:12] if not os.path.islink(p) else "link"
            except OSError:
                digest = "?"
            found.add(f"{os.path.relpath(p, folder)}@{digest}")
    return found


def run_cli(tree: Path, folder: Path, case: Case, timeout: float) -> Answer:
    env = {**os.environ, "PYTHONPATH": str(tree), "HAZESTUDY_RESULTS": str(folder / "results"),
           **{k: v.format(dir=folder) for k, v in case.env.items()}}
    try:
        done = subprocess.run([sys.executable, "-m", "hazestudy.cli", *case.argv], cwd=folder, env=env,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return Answer("timeout", str(exc.stdout or ""), str(exc.stderr or ""), [])
    return Answer(done.returncode, done.stdout, done.stderr, [])


def damage(tree: Path, folder: Path, case: Case, timeout: float) -> bool:
    """Make the product ``case.damage`` by a first run, then truncate it; False if that failed."""
    if run_cli(tree, folder, case, timeout).rc != 0:
        return False
    if not case.damage:
        return True
    if case.damage == "partial":  # a garbage partial file where the render looks for it
        (exr_file,) = (folder / "results" / "renders").glob("*.exr")
        code = f"from analysis import exr; print(exr.read_meta({str(exr_file)!r})['digest'])"
        digest = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(tree)},
                                capture_output=True, text=True, timeout=timeout).stdout.strip()
        exr_file.unlink()
        partial = folder / "results" / "cache" / "partial" / f"inside-{digest}.npz"
        partial.parent.mkdir(parents=True, exist_ok=True)
        partial.write_bytes(b"PK\x03\x04 truncated")
        return True
    targets = list(folder.glob(case.damage))
    for p in targets:
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return bool(targets)


def try_case(tree: Path, root: Path, index: int, case: Case, timeout: float) -> tuple[Case, Answer, str]:
    folder = Path(tempfile.mkdtemp(prefix=f"case{index:03d}-", dir=root))
    prepare(case, folder)
    first = Case(case.label, case.setup, env=case.env, damage=case.damage) if case.setup else case
    if (case.setup or case.damage) and not damage(tree, folder, first, timeout):
        return case, Answer("setup", "", "", []), "setup failed"
    before = snapshot(folder)
    answer = run_cli(tree, folder, case, timeout)
    after = snapshot(folder)
    changed = {x.split("@")[0] for x in before - after} & {x.split("@")[0] for x in after - before}
    answer.leftovers = sorted({x.split("@")[0] for x in after - before} - changed) + sorted("~" + c for c in changed)
    return case, answer, verdict(case, answer)


def verdict(case: Case, a: Answer) -> str:
    lines = a.stderr.strip().splitlines()
    traceback = "Traceback" in a.stderr or "Traceback" in a.stdout
    if a.rc == "timeout":
        return "BAD: timed out"
    if traceback:
        return "BAD: traceback"
    if case.expect == "recompute":
        damaged = [line for line in lines if "damaged" in line.lower()]
        return "good" if a.rc == 0 and len(damaged) == 1 else "BAD: not reported in one line and recomputed"
    if case.expect == "ok":
        return "good" if a.rc == 0 and not [x for x in a.leftovers if x.startswith("~")] else f"BAD: exit {a.rc}"
    if case.expect == "doctor":
        return "good" if a.rc == 1 and "NOT POSSIBLE" in a.stdout else f"BAD: doctor exit {a.rc}"
    if a.rc == 0:
        return "BAD: accepted (exit 0)"
    if not isinstance(a.rc, int) or a.rc < 0:
        return f"BAD: crashed ({a.rc})"
    if len(lines) != 1:
        return f"BAD: {len(lines)} lines on stderr"
    return "BAD: left files behind" if a.leftovers else "good"


# ------------------------------------------------------------------ table
def print_row(i: int, case: Case, a: Answer, v: str, width: int = 58) -> None:
    label = case.label if len(case.label) <= width else case.label[: width - 3] + "..."
    tb = "yes" if "Traceback" in a.stderr + a.stdout else "no"
    left = ",".join(a.leftovers)[:24] or "-"
    print(f"{i:>3}  {label:<{width}}  {str(a.rc):>7}  {len(a.stderr.strip().splitlines()):>5}  {tb:>9}  "
          f"{left:<24}  {v}", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, default=Path(__file__).resolve().parent.parent,
                        help="source tree to test (PYTHONPATH of the runs)")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once")
    parser.add_argument("--timeout", type=float, default=90.0, help="seconds per run")
    parser.add_argument("--only", default="", help="run only cases whose label contains this")
    parser.add_argument("--new", action="store_true", help="only the cases added for issue 19")
    parser.add_argument("--verbose", action="store_true", help="print the stderr of every case not answered well")
    args = parser.parse_args(argv)
    cases = [c for c in (new_cases() if args.new else all_cases()) if args.only in c.label]
    print(f"{'#':>3}  {'input':<58}  {'exit':>7}  {'lines':>5}  traceback  {'leftovers':<24}  verdict")
    good = 0
    with tempfile.TemporaryDirectory(prefix="hz-bad-inputs-") as tmp, \
            concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(try_case, args.tree.resolve(), Path(tmp), i, c, args.timeout)
                   for i, c in enumerate(cases, 1)]
        for i, future in enumerate(futures, 1):
            case, answer, v = future.result()
            print_row(i, case, answer, v)
            good += v == "good"
            if args.verbose and v != "good":
                tail = (answer.stderr.strip() or answer.stdout.strip()).splitlines()[-3:]
                print("       | " + "\n       | ".join(tail))
    print(f"\n{good} of {len(cases)} answered well")
    return 0


if __name__ == "__main__":
    sys.exit(main())
