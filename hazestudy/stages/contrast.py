"""What a pilot sees: the target panels' apparent contrast against distance, the
reference beside the model and Koschmieder's law."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from analysis import constants as C, figures, model
from analysis.model import HazeParams

from hazestudy.engines import disort as disort_render
from .context import Context
from .pixels import pixel_directions

#: Koschmieder's visibility in mean free paths, V = KOSCHMIEDER lambda (2 % contrast) [1].
KOSCHMIEDER = C.KOSCHMIEDER


def target_contrast(ctx: Context, out_fig) -> dict:
    """The visibility a pilot sees: each target panel's apparent contrast against the
    background its ray would see without it, ``C = (L - L_bg) / L_bg``, against its
    distance in mean free paths, for the reference (discrete ordinates: background =
    ``I(tau_eye, w)``) and the model (background: the same ray to the ground or the
    horizon), beside Koschmieder's ``C0 exp(-d / lambda)`` (visibility V = 3.912 lambda at
    2 % of a black target's contrast)."""
    out = {}
    for job in ctx.study.scene_jobs():
        spec = ctx.specs.get(job.id)
        if job.engine != "disort" or spec is None or spec.kind != "inside" or job.id not in ctx.geometry:
            continue
        layers, meta = ctx.read(job.id)
        ref = layers[""].mean(-1)
        geom = ctx.geometry[job.id]
        p = meta["params"]
        h, w = geom.sin_phi.shape
        d = pixel_directions(p, (h, w))
        sky = np.ones((h, w), bool)
        zero = np.zeros((h, w, 3))
        bg_ref = disort_render.ray_radiance(p, disort_render.solutions(p), np.array([0.0, 0.0, p["eye_z"]]), d,
                                            zero, zero, zero, sky).mean(-1)
        down = geom.sin_phi < 0
        with np.errstate(divide="ignore"):
            dist_bg = np.where(down, geom.eye_z / -np.where(down, geom.sin_phi, -1.0), np.inf)
        geom_bg = replace(geom, distance=dist_bg, sky=~down, surface_z=np.where(down, 0.0, np.nan),
                          albedo=np.where(down[..., None], np.asarray(p["ground_albedo"], float), 0.0))
        e = ctx.numbers["evaluation"][job.id]
        params = HazeParams.from_dict(e[e["shown"]])
        img = model.radiance(geom, params, "paper").mean(-1)
        bg_model = model.radiance(geom_bg, params, "paper").mean(-1)
        rows = []
        for t in spec.targets:
            x0, x1, y0, y1 = t["pixels"]
            sl = (slice(y0, y1), slice(x0, x1))
            rows.append({"row": t["row"], "distance_mfp": t["distance_mfp"],
                         "reference": float(np.mean((ref[sl] - bg_ref[sl]) / bg_ref[sl])),
                         "model": float(np.mean((img[sl] - bg_model[sl]) / bg_model[sl]))})
        out[job.label] = {"panels": rows, "params": e["shown"], "koschmieder": model_koschmieder(rows)}
        path = figures.contrast(out_fig / f"contrast_{job.label}.png", rows, out[job.label]["koschmieder"])
        ctx.figures[f"contrast_{job.label}"] = (
            path, f"Target contrast against distance ({job.label}): |C| = |L - L_bg| / L_bg of each panel against the "
                  f"background its ray would see without it, reference (discrete ordinates) and the paper's method "
                  f"({e['shown']} parameters), with Koschmieder's law C0 exp(-d/lambda) through the nearest panel; "
                  f"dotted: 2 % contrast and V = {KOSCHMIEDER:g} lambda.", "analysis.figures.contrast")
    return out


def model_koschmieder(rows: list[dict]) -> dict:
    """Koschmieder's law anchored at the nearest panel (per panel row): C0 = C(d1) e^(d1)."""
    out = {}
    for r in dict.fromkeys(x["row"] for x in rows):
        near = min((x for x in rows if x["row"] == r), key=lambda x: x["distance_mfp"])
        out[str(r)] = {"c0": near["reference"] * float(np.exp(near["distance_mfp"])), "visibility_mfp": KOSCHMIEDER}
    return out
