"""Checking a shader export's folder before any work (``shader --out``, ``params --glsl``):
one rule for every command that exports GLSL."""

from __future__ import annotations

from pathlib import Path

from analysis.glsl.export import ExportConflict, check_export_folder

from hazestudy.infra.errors import UsageError
from hazestudy.infra.outpaths import check_output_folder


def check_export_out(out: str, flag: str = "--out") -> Path:
    """A shader export's folder ``out``: a new folder, an empty one or one an earlier export
    wrote; never the current folder by way of an empty name, a file, or a folder of the
    user's own files (:class:`UsageError` naming ``flag``)."""
    if not str(out).strip():
        raise UsageError(f"{flag} '': empty path; give a folder for the export (a new or empty one)")
    path = Path(out)
    try:
        check_export_folder(path)
    except ExportConflict as exc:
        raise UsageError(f"{flag} {exc}") from None
    check_output_folder(path, flag)
    return path
