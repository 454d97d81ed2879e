"""Digests that key a stage's products on disk: a product is reused while its inputs and
the code that made it are unchanged, and redone otherwise."""

from __future__ import annotations

import json
from pathlib import Path

from ..digests import code_digest, digest

__all__ = ["code_digest", "digest", "reusable"]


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
