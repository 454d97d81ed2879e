"""The render file the engines share: where a reference image is written, whether the file
on disk is the one asked for, its pass layers, and the path tracer's partial file (shared by
the path tracer, :mod:`hazestudy.engines.pathtracer`, and the discrete-ordinates engine,
:mod:`hazestudy.engines.disort`)."""

from __future__ import annotations

from pathlib import Path

from analysis import exr
import numpy as np

from analysis.damaged import read_cached, read_npz

from hazestudy.infra import paths
from hazestudy.scenes import SceneSpec


def output_path(spec: SceneSpec, digest: str, out=None, prefix: str = "") -> Path:
    """``out`` an ``.exr`` path, a folder, or None (:func:`hazestudy.infra.paths.renders_dir`)."""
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


#: EXR layer name prefix of the individual passes (``pass.0`` ... ``pass.K-1``).
PASS_LAYER = "pass"


def load_passes(layers: dict) -> np.ndarray | None:
    """The individual passes (K, H, W, 3) of a render's layers, in seed order, or None."""
    keys = sorted((k for k in layers if k.startswith(PASS_LAYER + ".")), key=lambda k: int(k.split(".")[1]))
    return np.stack([layers[k] for k in keys]) if keys else None


#: Arrays of a partial render (``.npz``).
PARTIAL_KEYS = ("digest", "images", "pass_times")


def read_partial(path) -> dict:
    """The arrays of a partial-render file; ``DamagedFileError`` if it is not one."""
    return read_npz(path, "partial render", PARTIAL_KEYS)
