#!/usr/bin/env python3
"""Write the layout table of docs/DESIGN.md (section 3) from the modules' own docstrings.

Each module's row is the first sentence of its docstring, so the table is kept in one
place, the code, and cannot drift from it; ``tests/test_docs.py`` fails when the table in
DESIGN.md is not what this script writes. Usage::

    python scripts/layout.py           # rewrite the table between the markers
    python scripts/layout.py --check   # exit 1 if it is not current
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "DESIGN.md"
BEGIN = "<!-- layout: written by scripts/layout.py from the modules' docstrings; do not edit by hand -->"
END = "<!-- layout: end -->"
#: The sections of the table: (heading, folder, what the folder is). A folder's
#: sub-packages are listed in its table, their modules indented beneath them.
SECTIONS = (
    ("`analysis/`: the library", "analysis", "plain functions and classes; never imports the application or the plugins"),
    ("`plugins/`: Mitsuba plugins", "plugins", "handed the Mitsuba module by `register_all(mi)`; may use `analysis/constants.py` only"),
    ("`hazestudy/`: the application", "hazestudy", "its rooms stack as section 2 says; `tests/test_layers.py` enforces them"),
)
#: Source files listed besides Python modules (none: the GLSL sources belong to `analysis/glsl/`).
OTHER_SUFFIXES: tuple[str, ...] = ()
#: The end of a sentence: a full stop, then a capital or a code quote.
SENTENCE_END = re.compile(r"(?<=[\w)`\]])\.\s+(?=[A-Z`])")


def summary(path: Path) -> str:
    """The first sentence of a module's docstring (of a package: its ``__init__.py``;
    of a GLSL file: its first comment), one line, ``|`` escaped."""
    if path.is_dir():
        path = path / "__init__.py"
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".py":
        doc = ast.get_docstring(ast.parse(text)) or ""
    else:
        m = re.match(r"\s*(?://[^\n]*\n?)+", text)
        doc = re.sub(r"^\s*//\s?", "", m.group(0), flags=re.M).split("\n")[0] if m else ""
    para = " ".join(doc.strip().split("\n\n")[0].split())
    first = next((para[:m.start()] for m in SENTENCE_END.finditer(para)
                  if not re.search(r"\b(e\.g|i\.e|eqs?|cf|vs|Fig|Sec)$", para[:m.start()])), para).rstrip(".")
    return (first or "(no docstring)").replace("|", "\\|")


def _entries(folder: Path):
    for p in sorted(folder.iterdir(), key=lambda p: (p.is_dir(), p.name)):
        if p.name.startswith((".", "_")) and p.name != "__init__.py" or p.name == "__pycache__":
            continue
        if p.is_dir() and (p / "__init__.py").is_file():
            yield p
        elif p.is_file() and (p.suffix == ".py" or p.suffix in OTHER_SUFFIXES) and p.name != "__init__.py":
            yield p


def table(folder: Path, depth: int = 0) -> list[str]:
    """Rows ``| path | first sentence |`` for the modules and sub-packages of ``folder``."""
    rows = []
    for p in _entries(folder):
        rel = p.relative_to(ROOT).as_posix() + ("/" if p.is_dir() else "")
        rows.append(f"| {'&nbsp;' * 4 * depth}`{rel}` | {summary(p)} |")
        if p.is_dir():
            rows += table(p, depth + 1)
    return rows


def render() -> str:
    """The generated block, markers included."""
    out = [BEGIN]
    for heading, folder, what in SECTIONS:
        out += ["", f"### {heading}", f"{what[0].upper()}{what[1:]}.", "",
                "| module | what it is (its docstring's first sentence) |", "|---|---|", *table(ROOT / folder)]
    return "\n".join(out + ["", END])


def current(text: str) -> str:
    """``text`` (DESIGN.md) with the block between the markers replaced by :func:`render`."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{DESIGN}: the layout markers are missing")
    head, rest = text.split(BEGIN, 1)
    return head + render() + rest.split(END, 1)[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if DESIGN.md's table is not current")
    args = ap.parse_args(argv)
    text = DESIGN.read_text(encoding="utf-8")
    new = current(text)
    if args.check:
        if new != text:
            print(f"{DESIGN.relative_to(ROOT)}: the layout table is stale; run python scripts/layout.py", file=sys.stderr)
            return 1
        return 0
    if new != text:
        DESIGN.write_text(new, encoding="utf-8")
        print(f"wrote the layout table of {DESIGN.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
