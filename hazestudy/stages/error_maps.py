"""Error maps of every method on every scene, in the report's one frame."""

from __future__ import annotations

import numpy as np

from analysis import figures, metrics, model

from hazestudy.infra import paths
from .atlas import HOLDS_DE00, axis_label
from .context import Context
from .evaluation import evaluate_image, reference_noise
from .parameters import parameter_sets, sets_used, shown_set
from .pixels import valid_pixels


def error_maps(ctx: Context) -> None:
    """Two-parameter maps of the paper's method's error (shipped parameters, applied in each
    cell's scene by their rule: N0 follows the cell's scene white) on the converged
    references: a cell is one image, and its verdict is that image's
    (:func:`analysis.metrics.image_verdict` on the DECIDE_PERCENTILE of its haze pixels'
    CIEDE2000, with the median and p95 beside) with the parameters and white it used; cells
    where the scene cannot be built (an eye depth deeper than the layer) are absent."""
    out_fig = paths.report_dir(ctx.out)
    result = {}
    for name, mp in ctx.study.maps.items():
        xs, ys = [str(v) for v in mp["x"]["values"]], [str(v) for v in mp["y"]["values"]]
        cells = []
        for job in [j for j in ctx.study.jobs if j.group == "map" and j.value[0] == name and j.id in ctx.geometry]:
            layers, meta = ctx.read(job.id)
            geom = ctx.geometry[job.id]
            phys = model.physical_params(meta["params"])
            sets = parameter_sets(ctx, mp["base"], phys)
            shown = shown_set(sets)
            ev = evaluate_image(layers[""], np.zeros(geom.sin_phi.shape), geom, sets[shown], phys.n0, "paper")
            seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
            mask = seg.entered & valid_pixels(layers[""], geom)
            noise = reference_noise(layers[""], layers["var"], phys.n0)["de00"]
            e = ev["de00"][mask]
            v = metrics.image_verdict(e, noise[mask], HOLDS_DE00)
            fin = e[np.isfinite(e)]
            cells.append({"i": xs.index(str(job.value[1])), "j": ys.index(str(job.value[2])), "params": shown,
                          "reference": job.engine, "white": phys.n0.tolist(),
                          "parameters_used": sets_used({shown: sets[shown]}, phys.n0)[shown], **v, "stat": v["q"],
                          "median": float(np.median(fin)) if fin.size else None,
                          "p95": float(np.percentile(fin, 95)) if fin.size else None,
                          "eye_depth_mfp": (float(meta["params"]["h"]) - float(meta["params"]["eye_z"]))
                          / float(np.mean(meta["params"]["mfp"])),
                          "reference_max": float(np.nanmax(layers[""]))})
        grid = {"x_labels": xs, "y_labels": ys, "x_param": mp["x"]["param"], "y_param": mp["y"]["param"],
                "cells": cells, "threshold": HOLDS_DE00, "quantile": metrics.DECIDE_PERCENTILE,
                "set": mp.get("set") or {}}
        result[name] = grid
        if cells:
            xl, yl = axis_label(mp["x"]["param"]), axis_label(mp["y"]["param"])
            fixed = "".join(f", {axis_label(k)} = {v:g}" if isinstance(v, (int, float)) else f", {k} = {v}"
                            for k, v in (mp.get("set") or {}).items())
            path = figures.verdict_map(out_fig / f"map_{name}.png", grid, xl, yl)
            ctx.figures[f"map_{name}"] = (
                path, f"Map {name}: the paper's method ({cells[0]['params']} parameters) against the converged "
                      f"reference over {xl} and {yl} (base scene {mp['base']}{fixed}); each cell is one image: "
                      f"colour = the {metrics.DECIDE_PERCENTILE:g}th percentile of its haze pixels' CIEDE2000 (1 = "
                      f"just noticeable), H holds (that percentile, errors moved up by {metrics.BIN_NOISE_Z:g} "
                      f"reference standard errors, <= {HOLDS_DE00:g}), F fails, ? undecided; empty cells: no such "
                      f"scene (the eye would sit below the ground).", "analysis.figures.verdict_map")
    ctx.numbers["maps"] = result
