"""The package as a wheel: built from the tracked files, installed into a clean virtual
environment, and run from there (doctor, a tiny render, a tiny study) without the source
tree. This is what a cluster's workers or a user of ``pip install`` get."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: A study small enough for a test: one path-traced scene, its probe, a tiny calibration.
TINY_PRESET = {
    "name": "wheel", "description": "installed-package smoke study", "seed": 3,
    "render": {"spp": 2, "passes": 2, "width": 8, "height": 8},
    "truth": {"width": 8, "height": 8},
    "validation": {"spp": 64, "seeds": 2, "cases": [[0.9, 1.0, 0.0]]},
    "calibration": {"method": "paper", "max_pixels": 50, "max_steps": 100},
    "scenes": {"inside": {"kind": "inside"}, "probe": {"kind": "probe"}},
}


def _source_copy(dest: Path) -> Path:
    """The tracked files of the checkout (what a clean clone holds), or the tree itself."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False)
    names = [n for n in files.stdout.decode().split("\0") if n] if files.returncode == 0 else []
    if not names:
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(".venv", ".git", "results", "__pycache__"))
        return dest
    for name in names:
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv python, environment) of a clean venv holding only the built wheel; the
    project's dependencies are seen through a path entry to this interpreter's
    site-packages (whose .pth hooks, the editable install among them, never run)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = _source_copy(tmp / "src")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(tmp / "dist"), str(src)], check=True, capture_output=True)
    wheel = next((tmp / "dist").glob("hazestudy-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_hazestudy_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True,
                   capture_output=True)
    work = tmp / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "HAZESTUDY_RESULTS")}
    return py, env, work, wheel


def _run(installed, *args, timeout=600):
    py, env, work, _ = installed
    return subprocess.run([str(py), str(py.parent / "hazestudy"), *args], cwd=work, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_the_wheel_holds_every_package_and_its_data(installed):
    names = zipfile.ZipFile(installed[3]).namelist()
    for pkg in ("analysis/calibration", "analysis/disort", "analysis/corrected", "analysis/glsl", "hazestudy/scenes",
                "hazestudy/stages", "hazestudy/commands", "hazestudy/engines", "hazestudy/infra", "plugins"):
        assert f"{pkg}/__init__.py" in names, pkg
    assert "analysis/glsl/paper.glsl" in names
    data = [n for n in names if ".data/data/share/hazestudy/" in n]
    assert any(n.endswith("scenes/inside.xml") for n in data) and any(n.endswith("configs/quick.yaml") for n in data)


def test_the_installed_package_runs_outside_the_source_tree(installed):
    py, env, work, _ = installed
    where = subprocess.run([str(py), "-c", "import hazestudy, hazestudy.infra.paths as p; "
                            "print(hazestudy.__file__); print(p.SCENES_DIR); print(p.RESULTS_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout.split("\n")
    assert str(py.parents[1]) in where[0] and str(ROOT) not in where[0]
    assert (Path(where[1]) / "inside.xml").is_file() and str(py.parents[1]) in where[1]
    assert Path(where[2]) == work / "results"

    doctor = _run(installed, "doctor")
    assert doctor.returncode == 0, doctor.stdout + doctor.stderr
    assert "rendering: OK" in doctor.stdout

    image = work / "inside.exr"
    render = _run(installed, "render", "inside", "--set", "width=8", "--set", "height=8", "--spp", "2",
                  "--passes", "2", "--out", str(image))
    assert render.returncode == 0, render.stderr
    assert image.is_file()

    bad = _run(installed, "run", "--preset", "no-such-preset")
    assert bad.returncode == 2 and "quick" in bad.stderr and "full" in bad.stderr  # installed presets are found


@pytest.mark.slow
def test_the_installed_package_runs_a_study(installed):
    py, env, work, _ = installed
    preset = work / "wheel.yaml"
    preset.write_text(json.dumps(TINY_PRESET))  # JSON is YAML
    study = _run(installed, "run", "--preset", str(preset), "--skip-validation", timeout=1200)
    assert study.returncode == 0, study.stderr[-3000:]
    report = work / "results" / "report" / "index.html"
    assert report.is_file()
    numbers = json.loads((work / "results" / "report" / "numbers.json").read_text())
    assert numbers["environment"]["commit"].startswith("installed hazestudy")
    assert not list(py.parents[1].rglob("results")), "results written into the install folder"
