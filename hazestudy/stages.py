"""The stages of :mod:`hazestudy.pipeline`, each reading what earlier ones wrote.

Only the adapter functions at the top touch the scene, render, geometry and
calibration modules; everything below works on arrays and plain dicts.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import paths
from .progress import Progress
from .study import RenderJob, Study

# ------------------------------------------------------------------ adapters


def resolve(job: RenderJob):
    from .scenes import resolve as _resolve

    return _resolve(job.kind, {k: _as_text(v) for k, v in job.overrides.items()})


def _as_text(v) -> str:
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v)
    return str(v)


def render_job(ctx: "Context", job: RenderJob, spec) -> Path:
    from .render import render

    return Path(render(spec, spp=job.settings.spp, passes=job.settings.passes, seed=ctx.study.seed,
                       out=paths.renders_dir(ctx.out)))


def geometry_of(spec, out):
    from analysis.geometry import compute_geometry

    return compute_geometry(spec, cache_dir=paths.cache_dir(out))


# ------------------------------------------------------------------ context


@dataclass
class Context:
    study: Study
    out: Path
    progress: Progress
    numbers: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)  #: job id -> SceneSpec
    renders: dict = field(default_factory=dict)  #: job id -> EXR path
    geometry: dict = field(default_factory=dict)  #: job id -> Geometry
    figures: dict = field(default_factory=dict)  #: name -> (PNG path, caption)
    failures: dict = field(default_factory=dict)  #: job id -> error text

    def read(self, job_id: str):
        from analysis.exr import read_exr

        return read_exr(self.renders[job_id])


# ------------------------------------------------------------------ 1. references


def references(ctx: Context) -> None:
    jobs = ctx.study.jobs
    table = {}
    for i, job in enumerate(jobs, 1):
        t0 = time.perf_counter()
        try:
            spec = resolve(job)
        except ValueError as exc:  # a study entry the scene layer refuses
            ctx.failures[job.id] = f"refused: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: REFUSED ({exc})")
            continue
        ctx.specs[job.id] = spec
        try:
            path = render_job(ctx, job, spec)
        except Exception as exc:  # noqa: BLE001 - a failed render is a result of the audit
            if job.group != "stability":
                raise
            ctx.failures[job.id] = f"{type(exc).__name__}: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: FAILED ({exc})")
            continue
        ctx.renders[job.id] = path
        meta = ctx.read(job.id)[1]
        table[job.id] = {
            "file": str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path),
            "kind": job.kind, "group": job.group, "label": job.label,
            "spp": meta.get("spp"), "passes": meta.get("passes"), "seeds": meta.get("seeds"),
            "wall_time_s": meta.get("wall_time_s"), "params": meta.get("params"),
        }
        ctx.progress.step(i, len(jobs), f"{job.id}: {path.name} ({time.perf_counter() - t0:.1f} s here, "
                                        f"{meta.get('wall_time_s', float('nan')):.1f} s render)")
    ctx.numbers["renders"] = table
    ctx.numbers["render_failures"] = ctx.failures


# ------------------------------------------------------------------ 3. geometry


def geometry(ctx: Context) -> None:
    targets = [j for j in ctx.study.jobs if j.id in ctx.renders and j.kind != "probe"]
    for i, job in enumerate(targets, 1):
        t0 = time.perf_counter()
        ctx.geometry[job.id] = geometry_of(ctx.specs[job.id], ctx.out)
        ctx.progress.step(i, len(targets), f"{job.id} ({time.perf_counter() - t0:.2f} s)")


# ------------------------------------------------------------------ 4. calibration


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps); reuse calibration.json for the same inputs."""
    from analysis import calibrate as cal

    jobs = [j for j in ctx.study.scene_jobs() if j.id in ctx.renders]
    inputs = {j.label: str(ctx.renders[j.id]) for j in jobs}
    key = _digest({"inputs": {k: Path(v).name for k, v in inputs.items()}, "config": ctx.study.calibration,
                   "seed": ctx.study.seed})
    target = paths.calibration_file(ctx.out)
    if target.exists():
        old = json.loads(target.read_text())
        if old.get("inputs_digest") == key:
            ctx.progress.info(f"reusing {target} (same inputs)")
            ctx.numbers["calibration"] = old
            return
    datasets = [cal.dataset_from_render(ctx.renders[j.id], key=j.label,
                                        geometry=ctx.geometry.get(j.id)) for j in jobs]
    result = cal.calibrate(datasets, method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                           max_pixels=ctx.study.calibration.get("max_pixels"),
                           figures_dir=paths.results_dir(ctx.out) / "calibration", progress=ctx.progress.info)
    result["inputs_digest"] = key
    from .pipeline import write_json

    write_json(target, result)
    ctx.numbers["calibration"] = result


# ------------------------------------------------------------------ 5. evaluation

#: Bins of the failure atlas: in-haze path length in mean free paths, and view elevation.
ATLAS_D_BINS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf])
ATLAS_PHI_BINS = np.array([-90.0, -45.0, -20.0, -5.0, 5.0, 20.0, 45.0, 90.0])
#: Pixel case labels (eye in/out of the haze x object or sky in/out).
CASES = ("eye in, object in", "eye in, object/sky above", "eye above, object in", "eye above, object above")


def pixel_cases(geom) -> np.ndarray:
    """Case label per pixel from the geometry (object 'in' = a surface inside the layer)."""
    eye_in = geom.eye_z < geom.layer_top
    obj_in = (~geom.sky) & (np.nan_to_num(geom.surface_z, nan=np.inf) < geom.layer_top)
    idx = np.where(eye_in, np.where(obj_in, 0, 1), np.where(obj_in, 2, 3))
    return np.asarray(CASES, dtype=object)[idx]


def params_from_map(m: dict):
    from analysis.model import HazeParams

    return HazeParams(mfp=np.broadcast_to(np.asarray(m["mfp"], float), (3,)).copy(), delta=float(m["delta"]),
                      n0=np.broadcast_to(np.asarray(m["n0"], float), (3,)).copy(), a=float(m["a"]))


def params_to_dict(p) -> dict:
    return {"mfp": list(map(float, p.mfp)), "delta": float(p.delta), "n0": list(map(float, p.n0)), "a": float(p.a)}


def calibrated_params(ctx: Context, key: str | None):
    cal = ctx.numbers.get("calibration") or {}
    entry = (cal.get("scenes") or {}).get(key) if key else None
    if entry and entry.get("map"):
        return params_from_map(entry["map"]), f"calibrated on {key}"
    if (cal.get("joint") or {}).get("map"):
        return params_from_map(cal["joint"]["map"]), "calibrated jointly"
    return None, "no calibration"


def evaluate_image(ref, var, geom, params, n0_white, method: str) -> dict:
    """Model image and its error maps against one reference."""
    from analysis import metrics, model, perception

    t0 = time.perf_counter()
    img = model.radiance(geom, params, method)
    disp = model.display(geom, params, method)
    eval_s = time.perf_counter() - t0
    rel = metrics.relative_error(img, ref)
    labels = metrics.attribute(np.nanmean(img, -1), np.nanmean(ref, -1), np.nanmean(var, -1) / 3)
    de00 = perception.delta_e_map(ref, disp / n0_white, n0_white)
    de00_lin = perception.delta_e_2000(perception.reference_lab(img, n0_white), perception.reference_lab(ref, n0_white))
    return {"image": img, "display": disp, "rel": rel, "labels": labels, "de00": de00, "de00_linear": de00_lin,
            "eval_s": eval_s}


def _summaries(ev: dict, mask) -> dict:
    from analysis import metrics

    rel = np.nanmean(ev["rel"], -1)
    return {
        "rel": metrics.robust_summary(rel, mask),
        "de00": metrics.robust_summary(ev["de00"], mask),
        "de00_linear": metrics.robust_summary(ev["de00_linear"], mask),
        "attribution": metrics.fractions(ev["labels"], mask),
        "eval_time_s": ev["eval_s"],
    }


def bin_centres(bins: np.ndarray, log: bool) -> np.ndarray:
    """Plotting positions of bins: geometric means (log) or midpoints; open ends extended."""
    a, b = bins[:-1], bins[1:]
    if not log:
        return 0.5 * (a + b)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.sqrt(a * b)
    return np.where(a <= 0, 0.5 * b, np.where(np.isfinite(b), c, 1.5 * a))


def _binned(x, y, mask, bins, log: bool) -> dict:
    """Median and 16/84 percentiles of ``y`` in bins of ``x`` (bins with < 3 pixels dropped)."""
    out = {"x": [], "median": [], "p16": [], "p84": [], "n": []}
    for a, b, c in zip(bins[:-1], bins[1:], bin_centres(bins, log)):
        v = y[mask & (x >= a) & (x < b) & np.isfinite(y)]
        if v.size < 3:
            continue
        for k, val in zip(out, (float(c), *np.percentile(v, [50, 16, 84]).tolist(), int(v.size))):
            out[k].append(val)
    return out


def evaluation(ctx: Context) -> None:
    from analysis import figures, model

    out_fig = paths.report_dir(ctx.out)
    ev_numbers, atlas_pixels = {}, []
    for job in [j for j in ctx.study.jobs if j.id in ctx.geometry]:
        (layers, meta) = ctx.read(job.id)
        ref, var = layers[""], layers["var"]
        geom = ctx.geometry[job.id]
        phys = model.physical_params(meta.get("params"))
        base_key = job.label if job.group == "scene" else (ctx.study.sweeps[job.sweep]["base"] if job.sweep else None)
        cal, cal_source = calibrated_params(ctx, base_key)
        white = (cal or phys).n0
        entry = {"kind": job.kind, "group": job.group, "label": job.label, "physical": params_to_dict(phys),
                 "calibrated": params_to_dict(cal) if cal else None, "calibration_source": cal_source, "methods": {}}
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        d_haze = np.zeros(geom.sin_phi.shape)
        d_haze[seg.entered] = seg.length
        d_over_mfp = d_haze / float(np.mean(phys.mfp))
        haze_mask = seg.entered & np.isfinite(np.nanmean(ref, -1))
        entry["haze_pixel_fraction"] = float(np.mean(seg.entered))
        images = {}
        for method in model.METHODS:
            entry["methods"][method] = {}
            for which, p in (("physical", phys), ("calibrated", cal)):
                if p is None:
                    continue
                ev = evaluate_image(ref, var, geom, p, white, method)
                entry["methods"][method][which] = {"all": _summaries(ev, np.ones_like(haze_mask)),
                                                   "haze": _summaries(ev, haze_mask)}
                if which == ("calibrated" if cal is not None else "physical"):
                    images[method] = ev
        ev_numbers[job.id] = entry
        if job.group == "scene":
            undecided = np.asarray(images["paper"]["labels"] == "reference too noisy")
            path = figures.side_by_side(
                out_fig / f"scene_{job.label}.png",
                f"{job.label}: reference vs model ({'calibrated' if cal is not None else 'physical'} parameters)",
                ref, {m: images[m]["image"] for m in images}, {m: images[m]["rel"] for m in images},
                {m: images[m]["de00"] for m in images}, undecided)
            ctx.figures[f"scene_{job.label}"] = (path, f"Scene {job.label}", "analysis.figures.side_by_side")
            cases = pixel_cases(geom)
            phi = np.degrees(np.arcsin(np.clip(geom.sin_phi, -1, 1)))
            for m, ev in images.items():
                atlas_pixels.append((m, cases, d_over_mfp, phi, ev["de00"], np.abs(np.nanmean(ev["rel"], -1)),
                                     haze_mask))
    ctx.numbers["evaluation"] = ev_numbers
    ctx.numbers["atlas"] = {"pixels": _pixel_atlas(ctx, atlas_pixels, out_fig), "sweeps": _sweep_atlas(ctx, out_fig)}


def _pixel_atlas(ctx: Context, pixels, out_fig) -> dict:
    """Error against d/lambda and view elevation, per case and method, pooled over scenes."""
    from analysis import figures

    result = {}
    for quantity, xlabel, col, bins, logx in (("d_over_mfp", "in-haze path length d / lambda", 2, ATLAS_D_BINS, True),
                                              ("phi_deg", "view elevation phi [deg]", 3, ATLAS_PHI_BINS, False)):
        for metric, mcol, ylabel in (("de00", 4, "CIEDE2000"), ("abs_rel", 5, "|relative error|")):
            series, table = {}, {}
            for case in CASES:
                for method in dict.fromkeys(p[0] for p in pixels):
                    rows = [p for p in pixels if p[0] == method]
                    x = np.concatenate([r[col].ravel() for r in rows])
                    y = np.concatenate([r[mcol].ravel() for r in rows])
                    mask = np.concatenate([(r[1] == case).ravel() & r[6].ravel() for r in rows])
                    b = _binned(x, y, mask, bins, logx)
                    if b["x"]:
                        table[f"{case} | {method}"] = b
                        if method == "paper" or case == CASES[0]:
                            series[f"{case} | {method}"] = (b["x"], b["median"], b["p16"], b["p84"])
            name = f"atlas_{metric}_vs_{quantity}"
            if series:
                path = figures.binned_error(out_fig / f"{name}.png", f"{ylabel} against {xlabel}", xlabel, series,
                                            thresholds=(1.0, 2.0) if metric == "de00" else (0.05,), ylabel=ylabel,
                                            logx=logx)
                ctx.figures[name] = (path, f"Failure atlas: {ylabel} against {xlabel} (pixels pooled over the "
                                           f"study's scenes; median and 16-84 % band)", "analysis.figures.binned_error")
            result[name] = table
    return result


def _sweep_atlas(ctx: Context, out_fig) -> dict:
    """Median error over haze pixels against each swept parameter."""
    from analysis import figures

    ev = ctx.numbers["evaluation"]
    result = {}
    for name, sw in ctx.study.sweeps.items():
        jobs = [j for j in ctx.study.jobs if j.sweep == name and j.id in ev]
        if not jobs:
            continue
        rows = []
        for j in jobs:
            e = ev[j.id]
            x = j.value
            if name == "optical_thickness":
                x = float(j.value) / float(np.mean(e["physical"]["mfp"]))
            for method, r in e["methods"].items():
                for which, s in r.items():
                    rows.append({"x": x, "method": method, "params": which, "de00_median": s["haze"]["de00"]["median"],
                                 "rel_median": s["haze"]["rel"]["median"], "model_error_fraction":
                                 s["haze"]["attribution"]["model error"]})
        result[name] = {"param": sw["param"], "rows": rows}
        numeric = all(isinstance(r["x"], (int, float)) for r in rows)
        if numeric:
            series = {}
            for method in dict.fromkeys(r["method"] for r in rows):
                for which in ("physical", "calibrated"):
                    pts = sorted((r["x"], r["de00_median"]) for r in rows if r["method"] == method and r["params"] == which)
                    if pts:
                        xs, ys = zip(*pts)
                        series[f"{method} ({which})"] = (list(xs), list(ys), list(ys), list(ys))
            label = "layer optical thickness h / lambda" if name == "optical_thickness" else sw["param"]
            path = figures.binned_error(out_fig / f"sweep_{name}.png", f"median CIEDE2000 of haze pixels vs {label}",
                                        label, series, ylabel="median CIEDE2000",
                                        logx=name == "optical_thickness")
            ctx.figures[f"sweep_{name}"] = (path, f"Sweep {name}: median CIEDE2000 over pixels whose path enters the "
                                                  f"haze", "analysis.figures.binned_error")
    return result
