"""The corrected cheap method against the path tracer: the check that is not circular.

Against the discrete-ordinates references the ``table`` method is exact by construction
(it interpolates the same solution), so its atlas there measures only its table and its
float arithmetic. The path-traced renders are an independent truth: each is compared
with the corrected method's image pixel by pixel, with the same statistics as the path
tracer against discrete ordinates (:func:`hazestudy.stages.agreement.pixel_statistics`)
and the CIEDE2000 of the display, on the pixels whose path enters the haze.
"""

from __future__ import annotations

import numpy as np

from analysis import metrics, model
from analysis.corrected.physics import ScenePhysics

from hazestudy.engines.renderfile import load_passes
from .agreement import pixel_statistics
from .context import Context
from .evaluation import evaluate_image
from .pixels import exact_pixels, valid_pixels


def corrected_against_pathtraced(ctx: Context) -> None:
    """Per path-traced scene and corrected method: agreement statistics (sky/ground rays,
    where the plane-parallel field is exact, and target panels apart) and CIEDE2000."""
    rows = []
    for job in ctx.study.pathtraced_scene_jobs():
        if job.id not in ctx.geometry:
            continue
        layers, meta = ctx.read(job.id)
        ref, geom = layers[""], ctx.geometry[job.id]
        white = model.physical_params(meta["params"]).n0
        passes = load_passes(layers)
        var = metrics.channel_mean_variance(layers["var"], passes)
        k = len(passes) if passes is not None else int(meta.get("passes") or 2)
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        valid = valid_pixels(ref, geom)
        exact = valid & exact_pixels(geom)
        m = np.nanmean(ref, -1)
        try:
            physics = ScenePhysics.from_scene_params(meta["params"])
        except ValueError as exc:
            rows += [{"case": job.id, "method": method, "skipped": str(exc)} for method in model.CORRECTED_METHODS]
            continue
        for method in model.CORRECTED_METHODS:
            ev = evaluate_image(ref, var, geom, physics, white, method)
            img = np.nanmean(ev["image"], -1)
            rows.append({"case": job.id, "label": job.label, "method": method,
                         "noise_amplitude": float(meta["params"].get("noise_amplitude", 0.0)),
                         "sky_ground": pixel_statistics(m, img, var, exact & seg.entered, k),
                         "panels": pixel_statistics(m, img, var, valid & ~exact & seg.entered, k),
                         "de00": metrics.robust_summary(ev["de00"], valid & seg.entered)})
    ctx.numbers["corrected_vs_pathtraced"] = rows
