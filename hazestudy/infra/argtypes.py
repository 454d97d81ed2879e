"""argparse ``type=`` helpers for bounded numbers (a leaf: any command may import it).

``type=positive_int(2**24)`` turns ``--spp 0``, ``--spp 1e12`` or ``--spp 4294967295``
into one argparse error line naming the flag's value and the range, before any work.
"""

from __future__ import annotations

import argparse
import math

from hazestudy.infra.errors import UsageError


def int_in(minimum: int | None = None, maximum: int | None = None, what: str = "an integer"):
    """A ``type=`` callable: an integer written in decimal, ``minimum <= n <= maximum``."""
    low = "" if minimum is None else f">= {minimum}"
    high = "" if maximum is None else f"<= {maximum}"
    bounds = " and ".join(filter(None, (low, high)))
    wanted = f"{what} {bounds}".strip()

    def parse(text: str) -> int:
        try:
            value = int(text.strip().replace("_", ""), 10)
        except (ValueError, AttributeError):
            raise argparse.ArgumentTypeError(f"{text!r} is not {wanted}") from None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"{text!r} is out of range: expected {wanted}")
        return value

    parse.__name__ = "int_in"
    return parse


def positive_int(maximum: int | None = None):
    """``int_in(1, maximum)``: counts of steps, passes, samples."""
    return int_in(1, maximum, "a whole number")


def nonnegative_int(maximum: int | None = None):
    """``int_in(0, maximum)``: counts where 0 has a meaning (e.g. ``--max-pixels 0``: all)."""
    return int_in(0, maximum, "a whole number")


def parse_sets(items: list[str], flag: str = "--set") -> dict[str, str]:
    """``["name=value", ...]`` -> dict; a name given twice is refused (which one was meant?)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"{flag} {item!r}: expected NAME=VALUE")
        name = name.strip()
        if name in out:
            raise UsageError(f"{flag} {name}: given twice ({name}={out[name]} and {item}); give each name once")
        out[name] = value.strip()
    return out


#: ``--param`` names of the patchy-haze methods -> :class:`~analysis.corrected.patchy.PatchyPhysics` fields
#: (``hazestudy model`` and ``hazestudy shader``).
PATCHY_PARAMS = {"cv": "cv", "ell": "correlation_length"}


def parse_patchy_params(items: list[str]) -> dict:
    """``["cv=1", "ell=30"]`` -> ``{"cv": 1.0, "correlation_length": 30.0}`` (each finite, >= 0)."""
    out = {}
    for name, text in parse_sets(items, "--param").items():
        if name not in PATCHY_PARAMS:
            raise UsageError(f"--param {name}: unknown for the patchy-haze methods (choose from {', '.join(PATCHY_PARAMS)})")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--param {name}={text!r}: expected a number") from None
        if not (math.isfinite(value) and value >= 0):
            raise UsageError(f"--param {name}={text!r}: must be finite and >= 0")
        out[PATCHY_PARAMS[name]] = value
    return out
