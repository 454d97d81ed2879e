"""Where a reference image is written and whether the file on disk is the one asked for
(shared by the path tracer, :mod:`hazestudy.render`, and the discrete-ordinates engine,
:mod:`hazestudy.disort_render`)."""

from __future__ import annotations

from pathlib import Path

from analysis import exr
from analysis.damaged import read_cached

from . import paths
from .scenes import SceneSpec


def output_path(spec: SceneSpec, digest: str, out=None, prefix: str = "") -> Path:
    """``out`` an ``.exr`` path, a folder, or None (:func:`hazestudy.paths.renders_dir`)."""
    name = f"{prefix}{spec.kind}-{digest[:12]}.exr"
    if out is None:
        return paths.renders_dir() / name
    out = Path(out)
    return out if out.suffix.lower() == ".exr" else out / name


def cached_digest(path: Path, stream=None) -> str | None:
    """The digest recorded in the image at ``path``; None if there is none (a damaged
    file is reported in one line on ``stream`` and removed, so it is rendered again)."""
    meta = read_cached(path, "render", exr.read_meta, stream)
    return None if meta is None else meta.get("digest")
