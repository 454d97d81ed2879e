"""One laws state as a task (:mod:`hazestudy.stages.laws`): its fit and what it identifies,
and the image errors of that fit and of the corrected methods. Its own module so that the
states' cache is keyed by the code of the state's work only (the law fitting across
states can change without refitting them)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from analysis import calibration as cal, metrics, model
from analysis.corrected.physics import ScenePhysics
from analysis.exr import read_exr
from analysis.jsonio import read_json, write_json
from analysis.laws.state import state_fit

from .evaluation import evaluate_image
from .pixels import valid_pixels


def image_errors(ref, geom, params, white, method: str) -> dict:
    """Median and p90 CIEDE2000 of ``method``'s display against ``ref`` over the pixels whose
    path enters the haze (the evaluation's display model and frame: :func:`evaluate_image`)."""
    ev = evaluate_image(ref, np.zeros(geom.sin_phi.shape), geom, params, white, method)
    seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    s = metrics.robust_summary(ev["de00"], seg.entered & valid_pixels(ref, geom))
    return {"median": s["median"], "p90": s["p90"], "n": s["n"]}


def state_task(render: str, geometry, seed: int, max_pixels: int, corrected: list, target: str) -> dict:
    """The state's fit (:func:`analysis.laws.state.state_fit`), the errors of its own fit
    (``paper_fit``) and of the corrected methods ``corrected``, each timed; written to
    ``target`` and reused from there."""
    if Path(target).is_file():
        try:
            return read_json(Path(target), "a laws state")
        except Exception:  # noqa: BLE001 - a damaged entry is recomputed
            pass
    t0 = time.perf_counter()
    ds = cal.dataset_from_render(Path(render), key="state", geometry=geometry)
    fit = state_fit(ds, seed=seed, max_pixels=max_pixels or None)
    times = {"fit_s": time.perf_counter() - t0}
    layers, meta = read_exr(render)
    white = model.physical_params(meta["params"]).n0
    errors = {"paper_fit": image_errors(layers[""], geometry, model.HazeParams.from_dict(fit["params"]), white,
                                        "paper")}
    for m in corrected:
        t1 = time.perf_counter()
        errors[m] = image_errors(layers[""], geometry, ScenePhysics.from_scene_params(meta["params"]), white, m)
        times[f"{m}_s"] = time.perf_counter() - t1
    out = {"fit": fit, "error_de00": errors, "seconds": times}
    write_json(Path(target), out)
    return out
