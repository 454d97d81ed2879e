"""The code's layers and the application's rooms, read from its imports (module level and
inside functions alike).

``analysis.constants`` is a leaf; ``plugins/`` (Mitsuba plugins) may use it and nothing
else of the project; ``analysis/`` (the library: model, solvers, calibration, metrics)
never imports ``plugins/`` or the application. Inside the application ``hazestudy/`` the
rooms stack: ``infra`` (paths, errors, libLLVM, Mitsuba, digests) < ``scenes`` <
``engines`` (path tracer, discrete ordinates, render file, geometry) < ``checks`` (of the
engines) < ``study`` (plan, tasks, cluster) < ``stages`` (the steps and the pipeline);
``benchmarks`` stand beside the study (never imported by a stage), ``commands`` (one module
a command) use everything below them but no other command, and only ``hazestudy.cli`` sees
the commands. No project module imports itself back through others: the import graph has no
cycle.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hazestudy.infra.imports import graph, imports_of

ROOT = Path(__file__).resolve().parents[1]
#: package (or module) -> the project packages/modules it may import.
_LIBS = {"analysis", "plugins"}
_INFRA = _LIBS | {"hazestudy.infra"}
_SCENES = _INFRA | {"hazestudy.scenes"}
_ENGINES = _SCENES | {"hazestudy.engines"}
_CHECKS = _ENGINES | {"hazestudy.checks"}
_STUDY = _CHECKS | {"hazestudy.study"}
ALLOWED = {
    "analysis.constants": set(),
    "plugins": {"plugins", "analysis.constants"},
    "analysis": {"analysis"},
    "hazestudy": {"analysis", "plugins", "hazestudy"},
    "hazestudy.infra": _INFRA,
    "hazestudy.scenes": _SCENES,
    "hazestudy.engines": _ENGINES,
    "hazestudy.checks": _CHECKS,
    "hazestudy.study": _STUDY,
    "hazestudy.stages": _STUDY | {"hazestudy.stages"},
    "hazestudy.benchmarks": _CHECKS | {"hazestudy.benchmarks"},
    "hazestudy.commands": _STUDY | {"hazestudy.stages", "hazestudy.benchmarks"},
}
#: The application's root package: it holds the version and imports nothing, so every room may read it.
ROOT_PACKAGE = "hazestudy"
#: Rooms whose modules never import a sibling module (each command stands alone).
NO_SIBLINGS = ("hazestudy.commands",)


def _imports(path: Path, root: Path = ROOT) -> set[str]:
    return imports_of(path, root)


def _graph() -> dict[str, set[str]]:
    return graph(ROOT)


def _layer(module: str) -> str:
    return max((k for k in ALLOWED if module == k or module.startswith(k + ".")), key=len)


GRAPH = _graph()


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_no_import_runs_up_a_layer(module):
    allowed = ALLOWED[_layer(module)]
    bad = sorted(m for m in GRAPH[module]
                 if m != ROOT_PACKAGE and not any(m == a or m.startswith(a + ".") for a in allowed))
    assert not bad, f"{module} ({_layer(module)} layer) imports {bad}; it may import only {sorted(allowed)}"


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if m.rpartition(".")[0] in NO_SIBLINGS))
def test_a_command_imports_no_other_command(module):
    room = module.rpartition(".")[0]
    bad = sorted(m for m in GRAPH[module] if m.startswith(room + ".") and m != module)
    assert not bad, f"{module} imports {bad}: what two commands share belongs in a room below them"


def test_the_root_package_imports_nothing():
    assert not GRAPH[ROOT_PACKAGE], f"hazestudy/__init__.py imports {sorted(GRAPH[ROOT_PACKAGE])}"


def test_every_application_module_is_in_a_room():
    loose = sorted(m for m in GRAPH if m.startswith("hazestudy.") and _layer(m) == "hazestudy"
                   and m not in {"hazestudy.cli"})
    assert not loose, f"modules outside the rooms: {loose}"


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Cycles of a module graph (depth-first); a package's ``__init__`` that imports its
    own modules, or a module that imports its parent package, is not a cycle."""
    def deps(n):
        return {m for m in graph[n] if not (m.startswith(n + ".") or n.startswith(m + "."))}

    state, cycles = {}, []

    def visit(n, stack):
        state[n] = "open"
        for m in sorted(deps(n)):
            if state.get(m) == "open":
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m, stack + [m])
        state[n] = "done"

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return cycles


def test_the_import_graph_has_no_cycle():
    cycles = find_cycles(GRAPH)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles[:5])


def test_the_cycle_finder_finds_a_cycle():
    graph = {"p": {"p.a"}, "p.a": {"p.b", "p"}, "p.b": {"p.c"}, "p.c": {"p.a"}}
    assert find_cycles(graph) == [["p.a", "p.b", "p.c", "p.a"]]
    assert find_cycles({"p": {"p.a"}, "p.a": {"p"}}) == []


def test_the_layer_test_sees_an_upward_import(tmp_path):
    """The reader resolves relative and absolute imports, inside functions too."""
    assert "analysis.constants" in _imports(ROOT / "analysis" / "model.py")
    (tmp_path / "analysis" / "sub").mkdir(parents=True)
    (tmp_path / "hazestudy").mkdir()
    for f in ("analysis/__init__.py", "analysis/sub/__init__.py", "hazestudy/__init__.py", "hazestudy/paths.py"):
        (tmp_path / f).write_text("")
    src = tmp_path / "analysis" / "sub" / "x.py"
    src.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import analysis.sub.y\n"
                   "def f():\n    from hazestudy import paths\n    from ...hazestudy import cli\n")
    found = _imports(src, tmp_path)
    assert {"hazestudy.paths", "hazestudy"} <= found
    assert not any(m.startswith("analysis") for m in found)
