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

Net of the reference's noise (:func:`noise_net`): a path-traced reference ``r`` carries
noise of variance ``v`` (its render's ``var`` layer), which inflates every error measured
against it. On the channel-mean radiance (``v`` that of perfectly correlated channels,
``(mean_c sqrt(v_c))^2``, an upper bound), over the ``N`` scored pixels (or blocks, their
variance ``mean(v) / block^2``): the squared excess ``e2 = mean((m - r)^2 - v) / mean(r)^2``
is unbiased for the method's mean squared error against the noise-free image, with the
standard error its noise leaves, ``sqrt(sum(4 (m - r)^2_+ v + 2 v^2)) / N / mean(r)^2``
(Gaussian noise; ``(m - r)^2_+`` the excess's own estimate, which makes it conservative:
on a synthetic test the actual scatter is 0.7 of it). ``rms_excess = sqrt(max(e2, 0))``; a method **holds within** ``tol`` where ``e2 + Z se < tol^2``,
**breaks** where ``e2 - Z se > tol^2``, and the reference leaves it **undecided** otherwise
(:data:`VERDICT_Z`). The mean bias ``mean(m - r) / mean(r)`` comes with its noise standard
error ``sqrt(sum v) / N / mean(r)``.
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
#: A noise-net verdict is decided beyond this many standard errors of the squared excess [1].
VERDICT_Z = 2.0
#: The verdicts of :func:`noise_net`.
HOLDS, BREAKS, UNDECIDED = "holds", "breaks", "undecided"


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


def scored_mask(ref: np.ndarray, geometry) -> np.ndarray:
    """The pixels scored: a finite reference, a ray that enters the haze, not ``mixed``."""
    seg = model.haze_segment(geometry.eye_z, geometry.sin_phi, geometry.distance, geometry.layer_top)
    mask = np.isfinite(ref).all(-1) & np.asarray(seg.entered, bool)
    if geometry.mixed is not None:
        mask &= ~np.asarray(geometry.mixed, bool)
    return mask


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
        mask = scored_mask(ref, geometry)
    ref_b, ok = block_means(ref, mask, block)
    out = {"pixel": {}, "area": {}, "block_px": int(block), "pixels": int(mask.sum()), "blocks": int(ok.sum())}
    for m, img in images.items():
        out["pixel"][m] = _errors(img, ref, white, mask)
        out["area"][m] = _errors(block_means(img, mask, block)[0], ref_b, white, ok)
    return out


def channel_mean_variance(var: np.ndarray) -> np.ndarray:
    """The variance (H, W) of the channel mean of a radiance whose channels have variances
    ``var`` (H, W, C), bounded above by perfectly correlated channels: ``(mean_c sqrt(var))^2``."""
    return np.mean(np.sqrt(np.maximum(var, 0.0)), axis=-1) ** 2


def _net(m, r, v, tol: float) -> dict:
    n, scale = m.size, float(np.mean(r))
    d2 = (m - r) ** 2
    e2 = float(np.mean(d2 - v)) / scale**2
    se = float(np.sqrt(np.sum(4.0 * np.maximum(d2 - v, 0.0) * v + 2.0 * v * v))) / n / scale**2
    verdict = HOLDS if e2 + VERDICT_Z * se < tol**2 else BREAKS if e2 - VERDICT_Z * se > tol**2 else UNDECIDED
    return {"e2": e2, "e2_se": se, "rms_excess": float(np.sqrt(max(e2, 0.0))), "verdict": verdict,
            "bias": float(np.mean(m - r)) / scale, "bias_se": float(np.sqrt(np.sum(v))) / n / scale,
            "noise_median": float(np.median(np.sqrt(v) / r)), "n": int(n)}


def noise_net(images: dict, ref: np.ndarray, var: np.ndarray, mask: np.ndarray, block: int, tol: float) -> dict:
    """The errors of ``images`` (method -> (H, W, 3)) against the reference ``ref`` net of its
    noise ``var`` (both (H, W, 3)) on ``mask``, per pixel and on ``block``-px block means (see
    the module docstring): ``{"pixel": {method: r}, "area": {...}}``, ``r`` with ``e2``,
    ``e2_se``, ``rms_excess``, ``verdict`` (within ``tol``, relative), ``bias``, ``bias_se``,
    ``noise_median`` (the reference's median relative standard error there) and ``n``."""
    r, v = np.mean(ref, -1), channel_mean_variance(var)
    mask = np.asarray(mask, bool) & np.isfinite(r) & np.isfinite(v) & (r > 0)
    rb, ok = block_means(r[..., None], mask, block)
    vb = block_means(v[..., None], mask, block)[0][..., 0] / block**2
    out = {"pixel": {}, "area": {}}
    for name, img in images.items():
        m = np.mean(img, -1)
        out["pixel"][name] = _net(m[mask], r[mask], v[mask], tol)
        mb = block_means(m[..., None], mask, block)[0][..., 0]
        out["area"][name] = _net(mb[ok], rb[..., 0][ok], vb[ok], tol) if ok.any() else None
    return out
