"""Checking an output path before any work: a bad ``--out`` is refused at once, not
after the whole render (empty, over-long, an existing file that is not the output,
an image name that is not ``.exr``, a folder that cannot be written)."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from hazestudy.infra.errors import UsageError

#: A suffix that names a file type (``.png``, ``.txt``), not a folder like ``run-1.5``.
_FILE_SUFFIX = re.compile(r"\.[A-Za-z][A-Za-z0-9]*")


def check_output_file(out, default_folder, flag: str = "--out", suffix: str = ".exr", folder_ok: bool = True) -> None:
    """``out`` a ``suffix`` file, a folder (if ``folder_ok``), or None (``default_folder``);
    raise :class:`UsageError` naming ``flag`` if the output could not be written there."""
    if out is None:
        return check_output_folder(default_folder, flag)
    p = _nonempty(out, flag, f"an {suffix} file or a folder")
    _check_lengths(p, flag)
    is_file_name = p.suffix.lower() == suffix
    if not folder_ok and not (is_file_name and not p.is_dir()):
        raise UsageError(f"{flag} {p}: must name a {suffix} file (not a folder or another file type)")
    if p.is_dir():
        if is_file_name:
            raise UsageError(f"{flag} {p}: is a folder, not an {suffix} file; give another file name")
        return check_output_folder(p, flag)
    if p.exists() and not is_file_name:
        raise UsageError(f"{flag} {p}: exists and is not a folder or an {suffix} file; "
                         f"give an {suffix} file name or a folder")
    if not is_file_name and _FILE_SUFFIX.fullmatch(p.suffix):
        raise UsageError(f"{flag} {p}: an output file must end in {suffix} (a folder name must not end "
                         f"in {p.suffix})")
    return check_output_folder(p.parent if is_file_name else p, flag, shown=p)


def check_output_folder(folder, flag: str = "--out", shown=None) -> None:
    """``folder`` (which may not exist yet) can be created and written."""
    folder = _nonempty(folder, flag, "a folder")
    shown = shown if shown is not None else folder
    _check_lengths(shown, flag)
    ancestor = folder
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{flag} {shown}: {ancestor} is a file, not a folder; choose another path")
    try:
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".hazestudy-write-test-")
    except OSError as exc:
        raise UsageError(f"{flag} {shown}: cannot write in {ancestor} ({exc.strerror or exc}); "
                         f"choose a writable folder") from None
    os.close(fd)
    os.unlink(probe)


def _nonempty(value, flag: str, wanted: str) -> Path:
    if not str(value).strip():
        raise UsageError(f"{flag} {str(value)!r}: empty path; give {wanted}")
    return Path(value)


def _check_lengths(shown, flag: str) -> None:
    """Names of at most 255 bytes, a path of at most 4096 - 64 (room for the file name)."""
    name_max, path_max = 255, 4096
    path = Path(os.path.abspath(shown))
    for part in path.parts:
        if len(os.fsencode(part)) > name_max:
            raise UsageError(f"{flag} {str(shown)[:60]}...: a name in it is {len(os.fsencode(part))} bytes long "
                             f"(at most {name_max}); use a shorter name")
    if len(os.fsencode(str(path))) > path_max - 64:
        raise UsageError(f"{flag}: the path is {len(os.fsencode(str(path)))} bytes long "
                         f"(at most {path_max - 64}); use a shorter path")


#: The first four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"


def check_replaceable(path, digest: str, force: bool, flag: str = "--out") -> None:
    """An existing file at an output ``path`` the user named is replaced only if it is the same
    product (its header's ``digest``: then it is reused), a damaged EXR image (the engine names
    it and recomputes it), or with ``--force``; anything else (a text file, a foreign image, a
    render of another scene or size, a model image) is refused, never silently overwritten."""
    from analysis import exr  # noqa: PLC0415 - OpenEXR only where a file is there to read
    from analysis.damaged import READ_ERRORS, DamagedFileError  # noqa: PLC0415

    path = Path(path)
    if force or not path.is_file():
        return
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: exists and cannot be read ({exc.strerror or exc}); "
                         f"give another name") from None
    if magic != EXR_MAGIC:
        raise UsageError(f"{flag} {path}: exists and is not an EXR image; not overwritten: give another name, or "
                         f"--force to replace it")
    try:
        meta = exr.read_meta(path)
    except (DamagedFileError, *READ_ERRORS):
        return  # a damaged image: reported and recomputed
    if meta.get("digest") == digest:
        return
    if "digest" not in meta or "scene" not in meta:
        what = "an EXR image hazestudy did not write"
    else:
        kind = "model image" if meta.get("kind") == "model" else "render"
        p = meta.get("params") or {}
        size = f", {p['width']} x {p['height']} px" if "width" in p and "height" in p else ""
        what = f"another {kind} (scene {meta['scene']}{size}, digest {str(meta['digest'])[:12]})"
    raise UsageError(f"{flag} {path}: holds {what}, not this one; not overwritten: give another name, or --force "
                     f"to replace it")
