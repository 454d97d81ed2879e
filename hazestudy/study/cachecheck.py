"""Damaged cache entries of a results folder, found before a run instead of in it.

``hazestudy run`` reuses renders, partial passes, geometry, the adding-doubling
comparison and calibrations from earlier runs. A truncated or foreign file among them
would end every later run in a traceback until ``--force``; :func:`discard_damaged`
reads each once (:func:`analysis.damaged.read_cached`: one line per damaged entry,
which is removed and so recomputed by its stage).
"""

from __future__ import annotations

from analysis import exr
from analysis.damaged import read_cached
from hazestudy.engines.geometry import load_geometry as read_geometry_file
from analysis.jsonio import read_json

from hazestudy.infra import paths
from hazestudy.engines.renderfile import read_partial


def cache_entries(out=None) -> list[tuple[object, str, object]]:
    """``(path, what, reader)`` of every reusable product in the results folder ``out``."""
    cache = paths.cache_dir(out)
    found = [(p, "render", exr.read_meta) for p in sorted(paths.renders_dir(out).glob("*.exr"))]
    found += [(p, "partial render", read_partial) for p in sorted((cache / "partial").glob("*.npz"))]
    found += [(p, "geometry cache", read_geometry_file) for p in sorted(cache.glob("geometry-*.npz"))]
    found += [(p, "cache file", lambda q: read_json(q, "cache file")) for p in sorted(cache.glob("*.json"))]
    found += [(p, "calibration", lambda q: read_json(q, "calibration"))
              for p in sorted(paths.results_dir(out).glob("calibration*.json"))]
    return found


def discard_damaged(out=None, stream=None) -> list:
    """Remove (and report, one line each) every damaged cache entry; return their paths."""
    return [path for path, what, reader in cache_entries(out) if read_cached(path, what, reader, stream) is None]
