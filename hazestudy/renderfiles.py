"""Where a reference image is written and whether the file on disk is the one asked for
(shared by the path tracer, :mod:`hazestudy.render`, and the discrete-ordinates engine,
:mod:`hazestudy.disort_render`)."""

from __future__ import annotations

from pathlib import Path

from analysis import exr

from . import paths
from .scenes import SceneSpec


def output_path(spec: SceneSpec, digest: str, out=None, prefix: str = "") -> Path:
    """``out`` an ``.exr`` path, a folder, or None (:func:`hazestudy.paths.renders_dir`)."""
    name = f"{prefix}{spec.kind}-{digest[:12]}.exr"
    if out is None:
        return paths.renders_dir() / name
    out = Path(out)
    return out if out.suffix.lower() == ".exr" else out / name


def cached_digest(path: Path) -> str | None:
    try:
        return exr.read_meta(path).get("digest")
    except (exr.ExrError, OSError, ValueError):
        return None


