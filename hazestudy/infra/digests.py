"""Digests that key products on disk (renders, solves, fits): a stable hash of the inputs
and of the code that made them, so a product is redone exactly when either changes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


def digest(obj) -> str:
    """SHA-256 of ``obj`` as canonical JSON (sorted keys; other types by ``str``)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def code_digest(*files) -> str:
    """Hash of source files: a cached result is redone when the code that made it changes.

    A package's ``__init__.py`` (``package.__file__``) stands for every module of it."""
    sources = []
    for f in map(Path, files):
        sources += sorted(f.parent.glob("*.py")) if f.name == "__init__.py" else [f]
    return digest([(f"{f.parent.name}/{f.name}", hashlib.sha256(f.read_bytes()).hexdigest()) for f in sources])
