"""The main job end to end on a tiny study: every report section, figure and number is
present and consistent with calibration.json; a restart re-renders nothing; the page
opens in headless Chromium with every image loaded."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from analysis.calibration.settings import CAL_SHIPPED_SET
from hazestudy.infra import paths
from hazestudy.stages.pipeline import run_study
from hazestudy.study.plan import study_from_dict

TINY = {
    "name": "tiny",
    "description": "test study",
    "seed": 7,
    "render": {"spp": 4, "passes": 3, "width": 12, "height": 12},
    "truth": {"width": 16, "height": 16},
    "maps": {"size": {"width": 8, "height": 8},
             "maps": {"sun": {"base": "inside", "x": {"param": "sun_azimuth", "values": [0, 180]},
                              "y": {"param": "sun_elevation", "values": [30]}}}},
    "agreement": {"render_settings": {"spp": 4, "passes": 4, "width": 8, "height": 8},
                  "cases": [{"name": "horizon", "kind": "inside_up", "set": {"view_elevation": 10}}]},
    "validation": {"spp": 256, "seeds": 2, "cases": [[0.9, 1.0, 0.0]]},
    "calibration": {"method": "paper", "max_pixels": 100, "max_steps": 400},
    "scenes": {"inside": {"kind": "inside"}, "above_down": {"kind": "above_down"}, "probe": {"kind": "probe"}},
    "sweeps": {"albedo": {"base": "inside", "param": "albedo", "values": [0.9]}},
    "stability": {"render": [{"name": "albedo exactly 1", "kind": "inside", "set": {"albedo": 1.0}}],
                  "render_settings": {"spp": 2, "passes": 2, "width": 8, "height": 8}},
}

# Calibration warnings (unconstrained parameters, short chains) are results on a tiny study.
pytestmark = pytest.mark.filterwarnings("ignore::analysis.calibration.errors.CalibrationWarning")

SECTIONS = ("glance", "recommended", "repro", "references", "calibration", "side", "atlas", "time", "stability",
            "slips", "corrected", "ship")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    study = study_from_dict(json.loads(json.dumps(TINY)), source="tests/tiny")
    page = run_study(study, out=out)
    return out, page


@pytest.mark.slow
def test_report_has_every_section_and_figure(tiny_run):
    out, page = tiny_run
    text = page.read_text()
    for anchor in SECTIONS:
        assert f'id="{anchor}"' in text
    # the figures are PNG files beside the page, linked by relative paths that resolve
    images = re.findall(r'<img [^>]*src="([^"]+)"', text)
    assert len(images) >= 5
    for src in images:
        assert not src.startswith(("/", "data:")) and (page.parent / src).is_file(), src
        assert (page.parent / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
    numbers = json.loads((paths.report_dir(out) / "numbers.json").read_text())
    for key in ("environment", "renders", "validation", "calibration", "calibration_pathtraced", "agreement",
                "evaluation", "atlas", "error_vs_time", "stability", "slips", "light_profile", "recommended", "maps",
                "corrected_vs_pathtraced"):
        assert numbers.get(key), key
    # the corrected method beside the paper's: in the atlas, against time, in the stability audit
    assert {"paper", "table"} <= set(numbers["atlas"]["overall"])
    assert all("table" in t["models"] for t in numbers["error_vs_time"].values())
    assert any(r["case"].endswith("[table]") for r in numbers["stability"])
    assert (paths.report_dir(out) / "stability.csv").exists()


@pytest.mark.slow
def test_report_numbers_match_calibration_json(tiny_run):
    out, page = tiny_run
    cal = json.loads(paths.calibration_file(out).read_text())
    numbers = json.loads((paths.report_dir(out) / "numbers.json").read_text())
    assert numbers["calibration"] == cal
    ev = numbers["evaluation"]["scene/inside"]
    assert ev["calibrated"] == {k: cal["scenes"]["inside"][CAL_SHIPPED_SET][k] for k in ("mfp", "delta", "n0", "a")}


def _leaves(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _leaves(v)
    elif isinstance(x, list):
        for v in x:
            yield from _leaves(v)
    else:
        yield x


@pytest.mark.slow
def test_every_number_in_the_tables_is_in_numbers_json(tiny_run):
    """No number is typed into the report: every numeric table cell is the formatted value
    of a number the pipeline wrote to numbers.json."""
    from analysis.report import fmt

    out, page = tiny_run
    numbers = json.loads((paths.report_dir(out) / "numbers.json").read_text())
    values = [v for v in _leaves(numbers) if isinstance(v, (int, float)) and not isinstance(v, bool)]
    known = {fmt(v, digits) for v in values for digits in (3, 5)}  # 5 where differences of ln L matter
    known |= {fmt(float(np.mean(v))) for v in _walk_lists(numbers)}
    known |= {v for v in _leaves(numbers) if isinstance(v, str)}  # versions such as 3.9.1
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", page.read_text())
    numeric = [c for c in cells if re.fullmatch(r"[−-]?[0-9][0-9.e+−-]*", c)]
    assert numeric
    missing = sorted({c for c in numeric if c not in known})
    assert not missing, missing[:20]


def _walk_lists(x):
    """Numeric lists (per-channel values are shown as their mean)."""
    if isinstance(x, dict):
        for v in x.values():
            yield from _walk_lists(v)
    elif isinstance(x, list):
        if x and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
            yield x
        else:
            for v in x:
                yield from _walk_lists(v)


@pytest.mark.slow
def test_report_prints_no_machine_path(tiny_run):
    out, page = tiny_run
    assert str(paths.ROOT) not in page.read_text()
    for f in (paths.calibration_file(out), paths.calibration_file(out, "pathtraced")):
        assert str(out) not in f.read_text(), f  # inputs and corner plots relative to the results folder


@pytest.mark.slow
def test_restart_renders_nothing_again(tiny_run, capfd):
    out, _ = tiny_run
    renders = sorted(paths.renders_dir(out).glob("*.exr"))
    mtimes = {p: p.stat().st_mtime_ns for p in renders}
    study = study_from_dict(json.loads(json.dumps(TINY)), source="tests/tiny")
    run_study(study, out=out, until="calibration")  # every reference render, geometry and fit is made before
    assert sorted(paths.renders_dir(out).glob("*.exr")) == renders
    assert all(p.stat().st_mtime_ns == t for p, t in mtimes.items())
    assert "reusing" in capfd.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium is installed by scripts/setup.sh")
def test_report_opens_in_headless_chromium(tiny_run, tmp_path):
    out, page = tiny_run
    shot = tmp_path / "shot.png"
    # --dump-dom after load: broken images have naturalWidth 0, which a script records in the title.
    html = page.read_text().replace(
        "</body>", "<script>window.onload=()=>{const b=[...document.images].filter(i=>!i.complete||"
                   "i.naturalWidth===0).length;document.title='broken='+b+' images='+document.images.length}"
                   "</script></body>")
    probe = page.parent / "probe.html"  # beside the page: its figures are linked by relative paths
    probe.write_text(html)
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000"]
    try:
        dom = subprocess.run(["chromium", *flags, "--dump-dom", probe.as_uri()], capture_output=True, text=True,
                             timeout=120).stdout
    finally:
        probe.unlink()
    m = re.search(r"<title>broken=(\d+) images=(\d+)</title>", dom)
    assert m, dom[:500]
    assert int(m.group(1)) == 0 and int(m.group(2)) >= 5
    subprocess.run(["chromium", *flags, f"--screenshot={shot}", "--window-size=1200,2000", page.as_uri()],
                   capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 20_000  # a blank page compresses to a few kB


def test_until_names_a_stage_or_is_refused_before_any_work(tmp_path):
    study = study_from_dict(json.loads(json.dumps(TINY)), source="tests/tiny")
    with pytest.raises(ValueError, match="choose from references"):
        run_study(study, out=tmp_path / "out", until="nope")
    assert not (tmp_path / "out").exists()
