"""The one module that knows where files live.

In a source checkout (the repository: ``pyproject.toml`` beside ``scenes/``) the scenes,
presets and plugins are the checkout's own and results go to ``results/`` in it. An
installed package (a wheel, ``pip install .``) reads its scene files and presets from
``<prefix>/share/hazestudy/{scenes,configs}`` (installed with it) and writes its results to
``./results`` in the working directory, never into its own install folder. Either way
``HAZESTUDY_RESULTS`` (or a command's ``--out``) names another results folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

#: Where the package's modules are: the repository root in a checkout, site-packages when
#: installed (this file is hazestudy/infra/paths.py).
ROOT = Path(__file__).resolve().parents[2]
#: True in a source checkout, False for an installed package.
SOURCE_TREE = (ROOT / "pyproject.toml").is_file() and (ROOT / "scenes").is_dir()
#: Scene files and presets: the checkout's, or those installed with the package.
DATA_ROOT = ROOT if SOURCE_TREE else Path(sys.prefix) / "share" / "hazestudy"
SCENES_DIR = DATA_ROOT / "scenes"
CONFIGS_DIR = DATA_ROOT / "configs"
#: The Mitsuba plugins (a package of the project, beside hazestudy/ in either layout).
PLUGINS_DIR = ROOT / "plugins"
#: Default output folder; ``HAZESTUDY_RESULTS`` or ``--out`` override it.
RESULTS_DIR = Path(os.environ.get("HAZESTUDY_RESULTS", ROOT / "results" if SOURCE_TREE else Path.cwd() / "results"))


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
