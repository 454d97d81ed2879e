"""The one module that knows where files live."""

from __future__ import annotations

import os
from pathlib import Path

#: Repository root (this file is hazestudy/paths.py).
ROOT = Path(__file__).resolve().parent.parent
SCENES_DIR = ROOT / "scenes"
CONFIGS_DIR = ROOT / "configs"
#: Default output folder; ``HAZESTUDY_RESULTS`` or ``--out`` override it.
RESULTS_DIR = Path(os.environ.get("HAZESTUDY_RESULTS", ROOT / "results"))


def scene_file(kind: str) -> Path:
    return SCENES_DIR / f"{kind}.xml"


def results_dir(out: str | os.PathLike | None = None) -> Path:
    return Path(out) if out is not None else RESULTS_DIR


def renders_dir(out=None) -> Path:
    return results_dir(out) / "renders"


def model_dir(out=None) -> Path:
    return results_dir(out) / "model"


def cache_dir(out=None) -> Path:
    return results_dir(out) / "cache"


def calibration_file(out=None, tag: str = "") -> Path:
    """``calibration.json`` (the shipped fit), or ``calibration-<tag>.json`` beside it."""
    return results_dir(out) / (f"calibration-{tag}.json" if tag else "calibration.json")


def report_dir(out=None) -> Path:
    return results_dir(out) / "report"
