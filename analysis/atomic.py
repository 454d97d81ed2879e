"""Atomic file writing: write to a temporary name in the same folder, then rename.

Every file the study writes goes through :func:`atomic_path` (or :func:`atomic_folder` for
a set of files that belong together), so a file that exists is complete: an interrupted or
failed write leaves the old file (or none) and no temporary behind. A write that fills the
disk raises :class:`DiskFullError`, one sentence naming the file, the space it needed and
the space there was.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
from pathlib import Path

#: errno values of a full disk or an exhausted quota.
_FULL = {errno.ENOSPC, errno.EDQUOT}
#: A short write reported without an errno.
_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")


class DiskFullError(OSError):
    """A write that found no space left: ``path``, bytes ``needed`` (None: unknown), bytes ``free``."""

    def __init__(self, path, needed: int | None, free: int | None, at_least: bool = False):
        self.path, self.needed, self.free = Path(path), needed, free
        about = "more than" if at_least else "about"
        need = f"{about} {_size(needed)} needed" if needed else "more space needed than there was"
        have = f", {_size(free)} free" if free is not None else ""
        super().__init__(errno.ENOSPC, f"{path}: no space left on the device ({need}{have}); nothing was "
                                       f"written there: free some space or choose another folder")

    def __str__(self):
        return self.strerror


def _size(n: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk is full (an ``OSError`` ENOSPC/EDQUOT, or a library's
    ``RuntimeError`` such as OpenEXR's "No space left on device")."""
    if isinstance(exc, OSError) and exc.errno in _FULL:
        return True
    if isinstance(exc, OSError) and exc.errno is None and _SHORT_WRITE.search(str(exc)):
        return True  # numpy's tofile on a full disk: "500240 requested and 992 written"
    return isinstance(exc, RuntimeError) and any(os.strerror(e) in str(exc) for e in _FULL)


def free_bytes(folder) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


@contextlib.contextmanager
def atomic_path(path, needed: int | None = None):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    The temporary keeps ``path``'s suffix (writers such as ``np.savez`` append their
    own otherwise); the folder is created if needed. On an exception the temporary is
    removed and the exception propagates; ``path`` is untouched. A full disk becomes
    :class:`DiskFullError` (``needed``: the bytes the writer meant to write, if known).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError(path, needed, free_bytes(path.parent.parent)) from None
        raise
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        if is_disk_full(exc):
            written = tmp.stat().st_size if tmp.is_file() else 0
            tmp.unlink(missing_ok=True)
            free = free_bytes(path.parent)  # with the partial temporary gone: it needed more than this
            raise DiskFullError(path, needed or max(written, free or 0) or None, free, at_least=not needed) from None
        raise
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_folder(folder, needed: int | None = None):
    """Yield a temporary folder beside ``folder`` to write a set of files into; on success
    move each into ``folder`` (created if needed): all of them land, or none (on a failure
    the temporary folder is removed; files already in ``folder`` are untouched)."""
    folder = Path(folder)
    parent = folder.resolve().parent
    tmp = parent / f".{folder.resolve().name}.{os.getpid()}.tmp"
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        yield tmp
        folder.mkdir(parents=True, exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, folder / f.name)  # a rename within one file system: no space needed
    except (OSError, RuntimeError) as exc:
        if is_disk_full(exc):
            shutil.rmtree(tmp, ignore_errors=True)
            raise DiskFullError(folder, needed, free_bytes(parent)) from None
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
