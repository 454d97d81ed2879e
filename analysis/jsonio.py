"""JSON for every numbers file the study writes and reads (one place, at the edge)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .damaged import DamagedFileError, reason_of


def json_default(obj):
    """``json.dumps`` fallback for numpy arrays and scalars and paths."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path, data) -> Path:
    """Write ``data`` as JSON atomically (temporary file, then rename)."""
    path = Path(path)
    text = json.dumps(data, indent=1, sort_keys=True, default=json_default)
    with atomic_path(path, len(text.encode())) as tmp:
        tmp.write_text(text)
    return path


def read_json(path, what: str, expect: type = dict):
    """The JSON value in ``path``, which must be an ``expect`` (an object by default).

    A missing file raises ``FileNotFoundError``; one that is not UTF-8 JSON of that type
    raises :class:`~analysis.damaged.DamagedFileError` naming ``path`` and ``what``.
    """
    path = Path(path)
    try:
        value = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DamagedFileError(path, what, f"not valid JSON: {reason_of(exc)}") from exc
    if not isinstance(value, expect):
        raise DamagedFileError(path, what, f"holds a JSON {type(value).__name__}, not an {expect.__name__}")
    return value
