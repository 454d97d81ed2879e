"""The per-scene geometry cache, robust to a damaged entry.

:func:`analysis.geometry.compute_geometry` reuses ``geometry-<digest>.npz``; a
truncated or foreign file there would end every later run in a traceback.
:func:`cached_geometry` reads the entry through :func:`analysis.damaged.read_cached`
(a damaged one is reported in one line and removed) and computes it otherwise.
"""

from __future__ import annotations

from pathlib import Path

from .damaged import read_cached, read_npz
from .geometry import SUBPIXEL_OFFSETS, compute_geometry, geometry_digest, load_geometry


def geometry_cache_file(spec, cache_dir, offsets=SUBPIXEL_OFFSETS) -> Path:
    """Where :func:`~analysis.geometry.compute_geometry` keeps ``spec``'s geometry."""
    return Path(cache_dir) / f"geometry-{geometry_digest(spec, offsets)}.npz"


def read_geometry_file(path):
    """:func:`~analysis.geometry.load_geometry`, its file checked first by
    :func:`~analysis.damaged.read_npz` (which closes a truncated file)."""
    read_npz(path, "geometry cache")
    return load_geometry(path)


def cached_geometry(spec, cache_dir=None, offsets=SUBPIXEL_OFFSETS, stream=None):
    """:func:`~analysis.geometry.compute_geometry`, recomputing a damaged cache entry."""
    if cache_dir is not None:
        geometry = read_cached(geometry_cache_file(spec, cache_dir, offsets), "geometry cache", read_geometry_file,
                               stream)
        if geometry is not None:
            return geometry
    return compute_geometry(spec, cache_dir=cache_dir, offsets=offsets)
