"""A calibration file named on the command line (``model --calibration``, ``shader
--params``): checked whole before any work, its errors one line naming the flag."""

from __future__ import annotations

from pathlib import Path

from analysis.calibration.calfile import CalibrationFileError, keys_of, read_calibration_file
from analysis.damaged import DamagedFileError

from hazestudy.infra import paths
from hazestudy.infra.errors import UsageError


def named_calibration(flag: str, name: str | None, key: str | None, key_flag: str) -> dict:
    """The checked calibration of ``flag`` (``name``; None: ``results/calibration.json`` if it
    exists, else none), which must hold ``key`` when one is named (``key_flag``)."""
    if name is not None and not name.strip():
        raise UsageError(f"{flag} '': empty path; give a calibration JSON file")
    path = Path(name) if name is not None else paths.calibration_file()
    if not path.is_file():
        if name is None:
            cal = {"scenes": {}, "joint": None}
            if key is not None:
                raise UsageError(f"{key_flag} {key!r}: there is no calibration ({path} does not exist; "
                                 f"run `hazestudy calibrate` or name one with {flag})")
            return cal
        problem = "is a folder, not a file" if path.is_dir() else "no such file"
        raise UsageError(f"{flag} {path}: {problem} (run `hazestudy calibrate` or name an existing one)")
    try:
        cal = read_calibration_file(path)
    except (DamagedFileError, CalibrationFileError) as exc:
        raise UsageError(f"{flag}: {exc}") from None
    if key is not None and key not in keys_of(cal):
        raise UsageError(f"{key_flag} {key!r}: no such fit in {path} (known: {', '.join(keys_of(cal)) or 'none'})")
    return cal
