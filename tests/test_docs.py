"""Docs that cannot drift: DESIGN.md's layout table is what ``scripts/layout.py`` writes
from the modules' docstrings, and README.md and docs/*.md name only files, folders and
modules that exist.

Names are read from backticks: a path with a slash (``hazestudy/engines/pathtracer.py``,
``analysis/disort/``) must exist from the project's root; a bare file name
(``pathtracer.py``) must be the name of some file of the project; a dotted name that
starts with a package (``hazestudy.stages.agreement.pixel_statistics``) must be a module,
or a module and a name it defines. Paths of what the study writes (``results/...``),
placeholders (``<kind>``, ``*``, ``NAME``) and folders outside the project are not checked.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PACKAGES = ("analysis", "plugins", "hazestudy")
#: Suffixes of the project's own files that a bare backticked name may be.
FILE_SUFFIXES = (".py", ".md", ".yaml", ".xml", ".glsl", ".toml", ".sh", ".cfg")
#: Top-level folders a path may start with (others, like ``/tmp`` or ``~/.drjit``, are not ours).
TOP = {p.name for p in ROOT.iterdir() if not p.name.startswith(".")} | {".ci", ".github"}
#: Written by the study or the user, not part of the tree.
OUTPUTS = ("results/", "share/")
BACKTICKED = re.compile(r"``?([^`\n]+?)``?")
PLACEHOLDER = re.compile(r"[<>*{}$\[\]|= ]|\bNAME\b|\bKIND\b|\.\.\.")


def _load_layout():
    spec = importlib.util.spec_from_file_location("layout", ROOT / "scripts" / "layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_layout_table_is_current():
    layout = _load_layout()
    text = layout.DESIGN.read_text(encoding="utf-8")
    assert layout.current(text) == text, "docs/DESIGN.md's layout table is stale: run python scripts/layout.py"


@lru_cache(maxsize=None)
def _file_names() -> frozenset[str]:
    skip = {".git", ".venv", "results", "__pycache__", "build", "dist"}
    return frozenset(p.name for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts))


@lru_cache(maxsize=None)
def _defined(path: Path) -> frozenset[str]:
    """Top-level names a module defines (functions, classes, assignments, imports)."""
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return frozenset(names)


def _module_file(dotted: str) -> Path | None:
    base = ROOT / Path(*dotted.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def dotted_ok(name: str) -> bool:
    """A module, or a module and one or two names inside it (a class and its method)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        path = _module_file(".".join(parts[:i]))
        if path is not None:
            rest = parts[i:]
            return not rest or (len(rest) <= 2 and rest[0] in _defined(path))
    return False


def problem(token: str) -> str | None:
    """Why ``token`` names something that does not exist, or None (fine, or not a name we check)."""
    token = re.sub(r"\(\)$", "", token.strip().rstrip(".,;:"))
    if PLACEHOLDER.search(token) or token.startswith(("-", "~", "/", "http")) or "(" in token:
        return None
    if "/" in token:
        path = token.split("::")[0].split("#")[0]
        if path.split("/")[0] not in TOP or path.startswith(OUTPUTS):
            return None
        return None if (ROOT / path).exists() else f"no such path {path}"
    if re.fullmatch(r"(analysis|plugins|hazestudy)(\.\w+)+", token):
        return None if dotted_ok(token) else f"no such module or name {token}"
    if re.fullmatch(r"[\w.-]+", token) and token.endswith(FILE_SUFFIXES):
        return None if token in _file_names() else f"no file named {token}"
    return None


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_the_docs_name_only_what_exists(doc):
    bad = []
    for lineno, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
        for token in BACKTICKED.findall(line):
            why = problem(token)
            if why:
                bad.append(f"{doc.name}:{lineno}: {why}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("token,ok", [
    ("hazestudy/engines/pathtracer.py", True), ("analysis/disort/", True), ("analysis/disort.py", False),
    ("hazestudy.stages.agreement.pixel_statistics", True), ("hazestudy.render", False),
    ("pathtracer.py", True), ("modelimage.py", False), ("results/report.html", True), ("scenes/<kind>.xml", True),
])
def test_the_name_check_itself(token, ok):
    assert (problem(token) is None) == ok, problem(token)
