"""Digests that key a stage's products on disk: a product is reused while its inputs and
the code that made it are unchanged, and redone otherwise."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def code_digest(*files) -> str:
    """Hash of source files: a cached result is redone when the code that made it changes.

    A package's ``__init__.py`` (``package.__file__``) stands for every module of it."""
    sources = []
    for f in map(Path, files):
        sources += sorted(f.parent.glob("*.py")) if f.name == "__init__.py" else [f]
    return digest([(f"{f.parent.name}/{f.name}", hashlib.sha256(f.read_bytes()).hexdigest()) for f in sources])


def reusable(target: Path, field: str, key: str, progress, what: str) -> dict | None:
    """The product at ``target`` if its ``field`` equals ``key``, else None (compute it).

    A product that cannot be read (truncated, not JSON, not an object) is a damaged cache
    entry: one line says so and the caller recomputes it; nothing else ever blocks a run.
    """
    if not target.exists():
        return None
    try:
        old = json.loads(target.read_text())
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (ValueError, UnicodeDecodeError, OSError) as exc:
        progress.info(f"{target.name} is damaged ({exc}); recomputing {what}")
        return None
    if old.get(field) != key:
        return None
    progress.info(f"reusing {what} on disk ({target.name}: same inputs)")
    return old
