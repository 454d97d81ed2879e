"""Where the plane-parallel methods break in patchy haze, and what the patchy-haze methods
recover: ``paper``, ``table`` and ``twostream`` fed the *mean* extinction, ``effective`` the
field's statistics, ``column`` the realisation, each scored against a path-traced render of
one realisation of the field (:func:`score`).

Two scores per method, on the pixels whose ray enters the haze and is valid (finite
reference, not ``mixed``):

* **per pixel**: what a viewer sees, the realisation rendered; ``|rel|`` the channel mean of
  the relative error (:func:`analysis.metrics.relative_error`) and CIEDE2000 of the linear
  radiances as CIELAB relative to the scene white (:func:`analysis.perception.reference_lab`,
  the study's frame for the corrected methods);
* **area means**: the same on the means over square blocks of ``block`` pixels a side (only
  blocks whose pixels are all scored), which the caller chooses many correlation lengths wide
  at the scene's distances: there the realisation's own patchiness averages out and an
  ensemble method (``effective``) can be right where it cannot be per pixel.

Each is the median and 90th percentile of :func:`analysis.metrics.robust_summary`.
"""

from __future__ import annotations

import numpy as np

from analysis import metrics, model, perception

#: The plane-parallel methods, fed the mean extinction.
MEAN_FED = ("paper", "table", "twostream")
#: The patchy-haze methods (:mod:`analysis.corrected.patchy`).
PATCHY = ("effective", "column")
#: Every method scored, in the order reported.
SCORED = MEAN_FED + PATCHY


def mean_fed_params(pp) -> model.HazeParams:
    """The paper's physical parameters (:func:`analysis.model.physical_params`) of the mean slab."""
    m = pp.mean_physics
    return model.physical_params({"mfp": m.mfp.tolist(), "sun_elevation": m.sun_elevation_deg,
                                  "sun_irradiance": m.sun_irradiance, "sky_radiance": m.sky_radiance.tolist()})


def method_images(geometry, pp, methods=SCORED, paper_params=None) -> dict:
    """Linear radiance images S + (3,) by method: the paper's with ``paper_params`` (default
    :func:`mean_fed_params`), ``table``/``twostream`` with ``pp.mean_physics``, the patchy
    ones with ``pp`` (:class:`analysis.corrected.patchy.PatchyPhysics`)."""
    out = {}
    for m in methods:
        if m in model.METHODS:
            out[m] = model.radiance(geometry, paper_params or mean_fed_params(pp), m)
        elif m in model.CORRECTED_METHODS:
            out[m] = model.radiance(geometry, pp.mean_physics, m)
        else:
            out[m] = model.radiance(geometry, pp, m)
    return out


def block_means(img: np.ndarray, mask: np.ndarray, block: int) -> tuple:
    """``(means, ok)``: the means (nb_y, nb_x, C) of ``img`` (H, W, C) over ``block`` x ``block``
    squares from the top-left corner (a partial edge row or column left out) and whether every
    pixel of each is in ``mask``."""
    if block < 1:
        raise ValueError(f"block={block!r} must be a number of pixels >= 1")
    h, w = mask.shape
    ny, nx = h // block, w // block
    if ny == 0 or nx == 0:
        raise ValueError(f"block={block} px is larger than the {w}x{h} image")
    cut = img[: ny * block, : nx * block].reshape(ny, block, nx, block, -1)
    ok = mask[: ny * block, : nx * block].reshape(ny, block, nx, block).all(axis=(1, 3))
    return cut.mean(axis=(1, 3)), ok


def _errors(img, ref, white, mask) -> dict:
    rel = np.nanmean(metrics.relative_error(img, ref), -1)
    de = perception.delta_e_2000(perception.reference_lab(img, white), perception.reference_lab(ref, white))
    return {"abs_rel": metrics.robust_summary(rel, mask), "de00": metrics.robust_summary(de, mask)}


def score(ref: np.ndarray, geometry, pp, white, block: int, images: dict | None = None, mask=None) -> dict:
    """Scores of every method of :data:`SCORED` (or of ``images``, method -> image) against the
    reference ``ref`` (H, W, 3) on ``geometry``: ``{"pixel": {method: {"abs_rel": s, "de00": s}},
    "area": {...}, "block_px", "pixels", "blocks"}``, ``s`` a :func:`analysis.metrics.robust_summary`.
    ``white`` (3,): the scene white (:func:`analysis.perception.scene_white`); ``mask``: the
    pixels scored (default: valid and entering the haze)."""
    images = method_images(geometry, pp) if images is None else images
    if mask is None:
        seg = model.haze_segment(geometry.eye_z, geometry.sin_phi, geometry.distance, geometry.layer_top)
        mask = np.isfinite(ref).all(-1) & np.asarray(seg.entered, bool)
        if geometry.mixed is not None:
            mask &= ~np.asarray(geometry.mixed, bool)
    ref_b, ok = block_means(ref, mask, block)
    out = {"pixel": {}, "area": {}, "block_px": int(block), "pixels": int(mask.sum()), "blocks": int(ok.sum())}
    for m, img in images.items():
        out["pixel"][m] = _errors(img, ref, white, mask)
        out["area"][m] = _errors(block_means(img, mask, block)[0], ref_b, white, ok)
    return out
