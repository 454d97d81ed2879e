"""Digests that key products on disk (renders, solves, fits): a stable hash of the inputs
and of the code that made them, so a product is redone exactly when either changes.

A product's code is derived, never listed by hand: :func:`code_digest_of` hashes every
project module that the product's own module imports, transitively
(:func:`hazestudy.infra.imports.closure`), so touching a module a product depends on
invalidates that product, and touching any other module does not.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

from hazestudy.infra.imports import ROOT, closure, module_file


def digest(obj) -> str:
    """SHA-256 of ``obj`` as canonical JSON (sorted keys; other types by ``str``)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def file_digest(path) -> str:
    """SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def code_files(*modules: str, root: Path = ROOT) -> dict[str, Path]:
    """Dotted name -> source file of every project module ``modules`` need."""
    return {m: module_file(m, root) for m in closure(modules, root)}


@lru_cache(maxsize=None)
def _code_digest_of(modules: tuple, root: Path) -> str:
    files = code_files(*modules, root=root)
    return digest([(name, file_digest(f)) for name, f in sorted(files.items())])


def code_digest_of(*modules: str, root: Path = ROOT) -> str:
    """Hash of the source of ``modules`` and of every project module they import (by dotted
    name, e.g. ``code_digest_of(__name__)`` in the module that makes a product). Read once
    per process: the code does not change while it runs."""
    return _code_digest_of(tuple(sorted(modules)), Path(root))


#: Each product kept on disk -> the module that makes it; its code digest covers that
#: module and everything it imports (a path-traced render: the engine, the scene layer,
#: the Mitsuba set-up and every plugin; a calibration: the fit, the datasets' readers, the
#: model and the constants they use).
PRODUCTS = {
    "render": "hazestudy.engines.pathtracer",
    "disort": "hazestudy.engines.disort",
    "geometry": "hazestudy.engines.geometry",
    "validation": "hazestudy.checks.adding_doubling",
    "grid3d": "hazestudy.checks.suite3d",
    "calibration": "analysis.calibration",
    "model_image": "hazestudy.commands.model",
}


def product_code(product: str, root: Path = ROOT) -> str:
    """The code digest of a product of :data:`PRODUCTS`."""
    return code_digest_of(PRODUCTS[product], root=root)
