"""The README's marked numbers are the report's: scripts/readme_numbers.py fills them from
results/report/numbers.json, and this checks the committed pair agrees."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hazestudy.infra import paths

sys.path.insert(0, str(paths.ROOT / "scripts"))
import readme_numbers as RN  # noqa: E402

NUMBERS = {"atlas": {"overall": {"table": {"median": 0.0029076, "pixels": 201632}},
                     "pixels": {"a_vs_x": {"all cases | table": {"median": [0.1, float("nan"), 0.3]}},
                                "a_vs_y": {"all cases | table": {"median": [0.2]}}}},
           "rows": [{"label": "inside", "method": "table", "v": -0.061},
                    {"label": "inside", "method": "twostream", "v": 0.1}],
           "renders": {"r1": {"engine": "mitsuba"}, "r2": {"engine": "disort"}, "r3": {"engine": "mitsuba"}},
           "table": [["paper", "joint", 6.34]]}


@pytest.mark.parametrize("expr, text", [
    ("atlas.overall.table.median", "0.00291"),
    ("atlas.overall.table.pixels @,d", "201,632"),
    ('max(atlas.pixels."a_vs_*"."all cases | table".median) @.2g', "0.3"),  # the NaN bin is skipped
    ('min(atlas.pixels.a_vs_x."all cases | table".median)', "0.1"),
    ("rows[label=inside,method=table].v @+.1%", "-6.1%"),
    ("len(renders[?engine=mitsuba])", "2"),
    ("table[0=paper,1=joint].2 @.2g", "6.3"),
    ("atlas.overall.table.pixels *1e-3 @.1f", "201.6"),
])
def test_expressions(expr, text):
    assert RN.evaluate(NUMBERS, expr) == text


@pytest.mark.parametrize("expr", ["atlas.overall.paper.median", "rows[label=inside].v", "atlas.overall",
                                  "len(atlas.overall.table.median)"])
def test_an_expression_numbers_json_cannot_answer_is_an_error(expr):
    with pytest.raises(RN.MarkError):
        RN.evaluate(NUMBERS, expr)


def test_fill_replaces_stale_numbers_and_reports_them():
    text = "median <!-- n:atlas.overall.table.median @.2g -->0.003<!-- /n --> here"
    new, changed = RN.fill(text, NUMBERS)
    assert new == "median <!-- n:atlas.overall.table.median @.2g -->0.0029<!-- /n --> here"
    assert changed == [("atlas.overall.table.median @.2g", "0.003", "0.0029")]
    assert RN.fill(new, NUMBERS)[1] == []


def _committed_full_numbers() -> dict | None:
    """The full study's numbers.json the README quotes: the one on disk if it is the full
    study's, else the committed one (``make study`` writes the quick study's over it)."""
    numbers_file = paths.ROOT / "results" / "report" / "numbers.json"
    if numbers_file.is_file():
        numbers = json.loads(numbers_file.read_text())
        if (numbers.get("study") or {}).get("name") == "full":
            return numbers
    shown = subprocess.run(["git", "show", "HEAD:results/report/numbers.json"], cwd=paths.ROOT,
                           capture_output=True, check=False)
    return json.loads(shown.stdout) if shown.returncode == 0 else None


def test_the_readme_quotes_numbers_json():
    """Every marked number in README.md equals what the full study's numbers.json gives
    (run ``python scripts/readme_numbers.py`` after regenerating the full study)."""
    numbers = _committed_full_numbers()
    if numbers is None:
        pytest.skip("no full-study report, on disk or committed")
    assert (numbers.get("study") or {}).get("name") == "full"
    text = (paths.ROOT / "README.md").read_text()
    assert len(RN.MARK.findall(text)) >= 40
    _, changed = RN.fill(text, numbers)
    assert changed == [], "README.md is stale: run python scripts/readme_numbers.py\n" + "\n".join(
        f"{e}: README {o}, numbers.json {n}" for e, o, n in changed)
