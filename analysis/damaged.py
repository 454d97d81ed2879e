"""Files that exist but cannot be read: one exception, and the reading of cache files.

Library readers (:func:`analysis.jsonio.read_json`, :func:`read_npz`,
:func:`analysis.exr.read_exr`) raise :class:`DamagedFileError` naming the file. A
cache catches it through :func:`read_cached` (one line printed, the entry removed, so
the caller recomputes it); a command turns it into a ``UsageError`` naming the file.
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

import numpy as np

#: What reading a truncated or foreign file raises, besides DamagedFileError itself.
READ_ERRORS = (OSError, ValueError, KeyError, EOFError, RuntimeError, zipfile.BadZipFile, UnicodeDecodeError)


class DamagedFileError(ValueError):
    """``path`` exists but is not a readable ``what``; the message says so and what to do."""

    def __init__(self, path, what: str, reason: str):
        self.path, self.what, self.reason = Path(path), what, reason
        super().__init__(f"{path}: damaged {what} ({reason}); delete it or replace it with a good one")


def reason_of(exc: BaseException) -> str:
    """A short, one-line reason from a reader's exception."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def read_npz(path, what: str, keys=()) -> dict:
    """All arrays of an ``.npz`` (loaded, file closed); :class:`DamagedFileError` if it
    cannot be read or lacks one of ``keys``."""
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:  # np.load(path) leaks f on a bad zip
            data = {k: z[k] for k in z.files}
    except READ_ERRORS as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise DamagedFileError(path, what, reason_of(exc)) from exc
    missing = [k for k in keys if k not in data]
    if missing:
        raise DamagedFileError(path, what, f"lacks {', '.join(missing)}")
    return data


def read_cached(path, what: str, reader, stream=None):
    """``reader(path)`` of a cache entry, or None when it is missing or damaged.

    A damaged entry (``reader`` raises :class:`DamagedFileError` or a read error) is
    reported in one line on ``stream`` (stderr) and removed, so the caller recomputes.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return reader(path)
    except (DamagedFileError, *READ_ERRORS) as exc:
        reason = exc.reason if isinstance(exc, DamagedFileError) else reason_of(exc)
        print(f"{path}: damaged {what} ({reason}); recomputing it", file=stream or sys.stderr, flush=True)
        path.unlink(missing_ok=True)
        return None
