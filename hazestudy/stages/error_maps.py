"""Error maps of every method on every scene, in the report's one frame."""

from __future__ import annotations

import numpy as np

from analysis import figures, metrics, model

from hazestudy.infra import paths
from .atlas import HOLDS_DE00
from .context import Context
from .evaluation import evaluate_image, reference_noise
from .parameters import parameter_sets, shown_set
from .pixels import valid_pixels


def error_maps(ctx: Context) -> None:
    """Two-parameter maps of the paper's method's error (shipped parameters) on the
    converged references: per cell the bin verdict of its haze pixels' CIEDE2000
    (:func:`analysis.metrics.bin_verdict`) and the debiased median."""
    out_fig = paths.report_dir(ctx.out)
    rng = np.random.default_rng(ctx.study.seed)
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
            v = metrics.bin_verdict(ev["de00"][mask], noise[mask], HOLDS_DE00, rng)
            cells.append({"i": xs.index(str(job.value[1])), "j": ys.index(str(job.value[2])), "params": shown,
                          "reference": job.engine, **v})
        grid = {"x_labels": xs, "y_labels": ys, "x_param": mp["x"]["param"], "y_param": mp["y"]["param"],
                "cells": cells, "threshold": HOLDS_DE00}
        result[name] = grid
        if cells:
            path = figures.verdict_map(out_fig / f"map_{name}.png", grid, mp["x"]["param"], mp["y"]["param"])
            ctx.figures[f"map_{name}"] = (
                path, f"Map {name}: the paper's method ({cells[0]['params']} parameters) against the converged "
                      f"reference over {mp['x']['param']} and {mp['y']['param']} (base scene {mp['base']}): colour = "
                      f"median CIEDE2000 of the haze pixels (noise removed), H holds (95 % interval <= "
                      f"{HOLDS_DE00:g}), F fails, ? undecided.", "analysis.figures.verdict_map")
    ctx.numbers["maps"] = result
