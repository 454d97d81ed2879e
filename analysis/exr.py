"""OpenEXR reading and writing for every image the study makes (one place, at the edge).

An image file holds named RGB layers of shape (H, W, 3) and a JSON metadata header
(attribute ``hazestudy``). Layers ``""`` (the mean, stored as R, G, B) and ``"var"``
(per-pixel variance of that mean, stored as var.R, var.G, var.B) are the convention
for renders. Files are written to a temporary name and renamed, so a file that exists
is complete.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import OpenEXR

from .atomic import atomic_path
from .damaged import READ_ERRORS, DamagedFileError, reason_of
from .jsonio import json_default

#: Header attribute holding the JSON metadata.
META_KEY = "hazestudy"
_CHANNELS = ("R", "G", "B")


class ExrError(ValueError):
    """A file that is not a hazestudy EXR, or lacks what was asked for."""


class DamagedExrError(ExrError, DamagedFileError):
    """An EXR that exists but cannot be read (truncated, not an EXR, bad header)."""


def write_exr(path, layers: dict[str, np.ndarray], meta: dict, dtype=np.float32) -> Path:
    """Write ``layers`` (name -> (H, W, 3) array) and ``meta`` atomically to ``path``.

    ``dtype`` float32 by default; float64 inputs are rounded (variances are stored
    in float32 too: they are estimates with far more than float32's error).
    """
    path = Path(path)
    channels = {}
    shape = None
    for name, image in layers.items():
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3:
            raise ExrError(f"layer {name!r} must have shape (H, W, 3), not {image.shape}")
        if shape is not None and image.shape != shape:
            raise ExrError(f"layer {name!r} has shape {image.shape}, others {shape}")
        shape = image.shape
        prefix = f"{name}." if name else ""
        for c, ch in enumerate(_CHANNELS):
            channels[prefix + ch] = np.ascontiguousarray(image[..., c], dtype=dtype)
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        META_KEY: json.dumps(meta, sort_keys=True, default=json_default),
    }
    needed = sum(c.nbytes for c in channels.values())  # uncompressed: an upper bound
    with atomic_path(path, needed) as tmp, OpenEXR.File(header, channels) as f:
        f.write(str(tmp))
    return path


def read_exr(path) -> tuple[dict[str, np.ndarray], dict]:
    """Return ``(layers, meta)`` of a file written by :func:`write_exr`."""
    path = Path(path)
    if not path.is_file():
        raise ExrError(f"no such image: {path}")
    try:
        with OpenEXR.File(str(path)) as f:
            meta_text = f.header().get(META_KEY)
            raw = {k: np.array(v.pixels, dtype=np.float64) for k, v in f.channels().items()}
        meta = json.loads(meta_text) if meta_text else {}
    except READ_ERRORS as exc:
        raise DamagedExrError(path, "EXR image", reason_of(exc)) from exc
    if not isinstance(meta, dict):
        raise DamagedExrError(path, "EXR image", f"its {META_KEY!r} header is not a JSON object")
    layers: dict[str, list] = {}
    for key, pixels in raw.items():
        if pixels.ndim == 3:  # the bindings merge R, G, B into one array on reading
            name = "" if key == "RGB" else key.removesuffix(".RGB")
            layers[name] = [pixels[..., 0], pixels[..., 1], pixels[..., 2]]
            continue
        prefix, _, ch = key.rpartition(".")
        if ch not in _CHANNELS:
            continue
        layers.setdefault(prefix, [None, None, None])[_CHANNELS.index(ch)] = pixels
    out = {}
    for name, planes in layers.items():
        if any(p is None for p in planes):
            raise DamagedExrError(path, "EXR image", f"layer {name!r} lacks a channel")
        out[name] = np.stack(planes, axis=-1)
    return out, meta


def read_meta(path) -> dict:
    return read_exr(path)[1]
