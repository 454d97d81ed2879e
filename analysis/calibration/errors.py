"""What a calibration refuses: bad inputs (each error carries ``.data`` with what was
wrong) and the warning for parameters fixed for lack of information."""

from __future__ import annotations


class CalibrationInputError(ValueError):
    """Bad calibration input; ``.data`` holds what was wrong."""
    def __init__(self, message: str, **data):
        super().__init__(message)
        self.data = data


class MissingRenderError(CalibrationInputError):
    """A render file named for calibration does not exist or is unreadable."""

class MixedScenesError(CalibrationInputError):
    """Renders of different scenes (kind or parameters) under one key."""

class BadPixelsError(CalibrationInputError):
    """NaN/inf means, or negative/NaN variances."""

class ShapeMismatchError(CalibrationInputError):
    """Images, variances, geometry or depths of inconsistent shapes."""

class CalibrationWarning(UserWarning):
    """A parameter fixed for lack of information, or a chain that did not converge."""
