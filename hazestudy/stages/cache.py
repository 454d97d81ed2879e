"""Digests that key a stage's products on disk: a product is reused while its inputs and
the code that made it are unchanged, and redone otherwise."""

from __future__ import annotations

from pathlib import Path

from analysis.damaged import read_cached
from analysis.jsonio import read_json

from hazestudy.infra.digests import digest, product_code

__all__ = ["digest", "product_code", "reusable"]


def reusable(target: Path, field: str, key: str, progress, what: str) -> dict | None:
    """The product at ``target`` if its ``field`` equals ``key``, else None (compute it).

    A product that cannot be read (truncated, not JSON, not an object) is a damaged cache
    entry: one line says so, it is removed and the caller recomputes it; nothing else
    ever blocks a run.
    """
    old = read_cached(target, what, lambda p: read_json(p, what), progress.stream)
    if old is None or old.get(field) != key:
        return None
    progress.info(f"reusing {what} on disk ({target.name}: same inputs)")
    return old
