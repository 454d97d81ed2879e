"""Atomic file writing: write to a temporary name in the same folder, then rename.

Every file the study writes goes through :func:`atomic_path`, so a file that exists
is complete: an interrupted or failed write leaves the old file (or none) and no
temporary behind.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    The temporary keeps ``path``'s suffix (writers such as ``np.savez`` append their
    own otherwise); the folder is created if needed. On an exception the temporary is
    removed and the exception propagates; ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
