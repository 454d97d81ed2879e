"""The project's import graph, read from the source (module level and inside functions;
``if TYPE_CHECKING:`` blocks left out): what each module imports, and everything a module
needs transitively. ``tests/test_layers.py`` checks the layers and rooms on it, and
:func:`hazestudy.infra.digests.code_digest_of` keys a product by the code it imports."""

from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path

#: The project's top-level packages (the three layers).
PACKAGES = ("analysis", "plugins", "hazestudy")
#: The folder holding them (the checkout, or site-packages when installed).
ROOT = Path(__file__).resolve().parents[2]


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_file(name: str, root: Path = ROOT) -> Path | None:
    base = root / Path(*name.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def imports_of(path: Path, root: Path = ROOT) -> set[str]:
    """Project modules ``path`` imports, resolved to dotted names (``from pkg import mod``
    is ``pkg.mod``; ``from pkg import name`` is ``pkg``)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and getattr(block.test, "id", getattr(block.test, "attr", None)) == "TYPE_CHECKING"
                   for stmt in block.body for n in ast.walk(stmt)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = {f"{mod}.{a.name}" for a in node.names if module_file(f"{mod}.{a.name}", root)}
            found |= subs if len(subs) == len(node.names) else subs | {mod}
    return {m for m in found if m.split(".")[0] in PACKAGES}


def graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the project modules it imports directly (itself excluded)."""
    files = [p for pkg in PACKAGES if (root / pkg).is_dir() for p in (root / pkg).rglob("*.py")]
    names = {module_name(p, root): p for p in files}
    return {n: {m for m in imports_of(p, root) if m in names and m != n} for n, p in names.items()}


@lru_cache(maxsize=None)
def _graph_cached(root: Path) -> dict:
    return graph(root)


def closure(modules, root: Path = ROOT) -> list[str]:
    """Every project module the ``modules`` need (themselves, what they import, and so on;
    a module's parent packages too, since importing it runs their ``__init__``), sorted."""
    g = _graph_cached(Path(root))
    todo, seen = list(modules), set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        if m not in g:
            raise KeyError(f"{m!r} is not a module of the project under {root}")
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))] + sorted(g[m])
    return sorted(seen)
