"""Code digests are derived from the import graph: touching a module a product depends on
invalidates that product and nothing else (issue: hand-listed digests left the
calibration's profile reader and constants out)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hazestudy.infra.digests import PRODUCTS, code_files, product_code
from hazestudy.infra.imports import PACKAGES, ROOT


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A copy of the project's three packages to touch."""
    root = tmp_path_factory.mktemp("tree")
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def _all(root: Path) -> dict:
    return {p: product_code(p, root=root) for p in PRODUCTS}


#: module touched -> products it must invalidate (read from what each product imports; the
#: named ones are the cases a hand-kept list got wrong or could get wrong).
MUST = {
    "analysis/profile.py": {"calibration"},
    "analysis/constants.py": {"calibration", "render", "geometry", "validation", "disort"},
    "plugins/haze_medium.py": {"render", "geometry", "validation", "disort"},
    "plugins/haze_integrator.py": {"render"},
    "analysis/disort/solution.py": {"disort"},
    "analysis/calibration/fit.py": {"calibration"},
}
#: module touched -> products it must leave alone.
MUST_NOT = {
    "analysis/profile.py": {"render", "geometry", "disort", "validation"},
    "plugins/haze_integrator.py": {"calibration"},
    "analysis/calibration/fit.py": {"render", "disort", "geometry", "validation"},
    "hazestudy/stages/report.py": set(PRODUCTS),
    "hazestudy/infra/progress.py": {"render", "disort", "geometry", "calibration"},
}


@pytest.mark.parametrize("module", sorted(set(MUST) | set(MUST_NOT)))
def test_touching_a_module_invalidates_exactly_its_products(tree, module):
    before = _all(tree)
    path = tree / module
    original = path.read_text()
    try:
        path.write_text(original + "\n# touched\n")
        from hazestudy.infra import digests, imports
        digests._code_digest_of.cache_clear()
        imports._graph_cached.cache_clear()
        after = _all(tree)
    finally:
        path.write_text(original)
        digests._code_digest_of.cache_clear()
        imports._graph_cached.cache_clear()
    changed = {p for p in PRODUCTS if before[p] != after[p]}
    name = module.removesuffix(".py").replace("/", ".").removesuffix(".__init__")
    depends = {p for p in PRODUCTS if name in code_files(PRODUCTS[p], root=tree)}
    assert changed == depends, f"{module}: changed {sorted(changed)}, depend {sorted(depends)}"
    assert MUST.get(module, set()) <= changed, f"{module} must invalidate {sorted(MUST[module] - changed)}"
    assert not (MUST_NOT.get(module, set()) & changed), f"{module} must not invalidate {sorted(MUST_NOT[module] & changed)}"


def test_a_product_digest_covers_its_own_module_and_the_plugins():
    files = code_files(PRODUCTS["render"])
    assert "hazestudy.engines.pathtracer" in files and "plugins.haze_integrator" in files
    assert "analysis.profile" in code_files(PRODUCTS["calibration"])


#: Plugins registered by their own engine, not by register_all (kept out of the path
#: tracer's digest, so its render cache does not see them): plugin -> the engine module.
ENGINE_PLUGINS = {"perturbation_integrator": "hazestudy.engines.perturbation"}


def test_register_all_names_every_plugin():
    """Every plugin module with a ``register`` is imported by name in register_all, so a
    render's code digest covers it -- or, for :data:`ENGINE_PLUGINS`, by its engine, whose
    digest covers it (and the path tracer's does not)."""
    with_register = {p.stem for p in (ROOT / "plugins").glob("*.py") if "\ndef register(mi)" in p.read_text()}
    named = {m.rpartition(".")[2] for m in code_files("plugins")}
    assert with_register - set(ENGINE_PLUGINS) <= named
    for plugin, engine in ENGINE_PLUGINS.items():
        assert f"plugins.{plugin}" in code_files(engine)
        assert f"plugins.{plugin}" not in code_files(PRODUCTS["render"])
