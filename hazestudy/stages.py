"""The stages of :mod:`hazestudy.pipeline`, each reading what earlier ones wrote.

Only the adapter functions at the top touch the scene, render, geometry and
calibration modules; everything below works on arrays and plain dicts.
"""

from __future__ import annotations

import csv
import hashlib
import json
import time
import warnings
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
                       out=paths.renders_dir(ctx.out), partial_dir=paths.cache_dir(ctx.out) / "partial"))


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


# ------------------------------------------------------------------ 2. validation


def validation(ctx: Context) -> None:
    """Slab R and T against adding-doubling; cached by its settings in the results folder."""
    from plugins import haze_medium

    from . import slabscenes
    from . import validation as V
    from analysis.jsonio import write_json

    settings = ctx.study.validation
    key = _digest({"settings": settings, "cases": [V.ALBEDOS, V.THICKNESSES, V.GS], "seed": ctx.study.seed,
                   "code": _code_digest(V.__file__, slabscenes.__file__, haze_medium.__file__)})
    target = paths.cache_dir(ctx.out) / "validation.json"
    if target.exists():
        old = json.loads(target.read_text())
        if old.get("digest") == key:
            ctx.progress.info("reusing the adding-doubling comparison on disk")
            ctx.numbers["validation"] = old
            return
    seeds = [ctx.study.seed + 1000 + k for k in range(int(settings["seeds"]))]
    cases = [tuple(map(float, c)) for c in settings["cases"]] if settings.get("cases") else None
    result = V.validate(int(settings["spp"]), seeds, cases=cases, progress=ctx.progress.info)
    result["digest"] = key
    write_json(target, result)
    ctx.numbers["validation"] = result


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


def _code_digest(*files) -> str:
    """Hash of source files: a cached result is redone when the code that made it changes."""
    return _digest([(Path(f).name, hashlib.sha256(Path(f).read_bytes()).hexdigest()) for f in files])


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps); reuse calibration.json for the same inputs."""
    from analysis import calibrate as cal
    from analysis import model, perception

    jobs = [j for j in ctx.study.scene_jobs() if j.id in ctx.renders]
    inputs = {j.label: str(ctx.renders[j.id]) for j in jobs}
    key = _digest({"inputs": {k: Path(v).name for k, v in inputs.items()}, "config": ctx.study.calibration,
                   "seed": ctx.study.seed, "code": _code_digest(cal.__file__, model.__file__, perception.__file__)})
    target = paths.calibration_file(ctx.out)
    if target.exists():
        old = json.loads(target.read_text())
        if old.get("inputs_digest") == key:
            ctx.progress.info(f"reusing {target} (same inputs)")
            ctx.numbers["calibration"] = old
            return
    datasets = [cal.dataset_from_render(ctx.renders[j.id], key=j.label,
                                        geometry=ctx.geometry.get(j.id)) for j in jobs]
    opts = {k: v for k, v in ctx.study.calibration.items() if k != "method"}
    result = cal.calibrate(datasets, method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                           figures_dir=paths.results_dir(ctx.out) / "calibration", progress=ctx.progress.info, **opts)
    result["inputs_digest"] = key
    cal.write_calibration(result, ctx.out)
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


#: Parameter sets the model is evaluated with: the physics, the scene's own fit, the
#: joint fit (one set for the whole layer: what a shader would ship). Figures show the
#: first of SHOWN_ORDER that exists.
SHOWN_ORDER = ("joint", "calibrated", "physical")


def parameter_sets(ctx: Context, key: str | None, phys) -> dict:
    cal = ctx.numbers.get("calibration") or {}
    sets = {"physical": phys}
    entry = (cal.get("scenes") or {}).get(key) if key else None
    if entry and entry.get("map"):
        sets["calibrated"] = params_from_map(entry["map"])
    if (cal.get("joint") or {}).get("map"):
        sets["joint"] = params_from_map(cal["joint"]["map"])
    return sets


def shown_set(sets) -> str:
    return next(w for w in SHOWN_ORDER if w in sets)


def reference_noise(ref, var, white) -> dict:
    """The reference's own uncertainty in the units of the error maps (per pixel): relative
    standard error, and the CIEDE2000 of a one-standard-error change of the pixel (the
    noise floor below which no model difference can be seen in these references)."""
    from analysis import metrics, perception

    rel = metrics.relative_std(np.nanmean(ref, -1), np.nanmean(var, -1) / 3)
    de = perception.delta_e_2000(perception.reference_lab(ref + np.sqrt(np.maximum(var, 0)), white),
                                 perception.reference_lab(ref, white))
    return {"abs_rel": rel, "de00": de}


def evaluate_image(ref, var, geom, params, n0_white, method: str) -> dict:
    """Model image and its error maps against one reference."""
    from analysis import metrics, model, perception

    t0 = time.perf_counter()
    img = model.radiance(geom, params, method)
    disp = model.display(geom, params, method)
    eval_s = time.perf_counter() - t0
    rel = metrics.relative_error(img, ref)
    labels = metrics.attribute(np.nanmean(img, -1), np.nanmean(ref, -1), np.nanmean(var, -1) / 3)
    # the display is in units of the model's own rgb_light (its N0): decode v = disp / N0
    de00 = perception.delta_e_map(ref, disp / params.n0, n0_white)
    de00_lin = perception.delta_e_2000(perception.reference_lab(img, n0_white), perception.reference_lab(ref, n0_white))
    return {"image": img, "display": disp, "rel": rel, "labels": labels, "de00": de00, "de00_linear": de00_lin,
            "eval_s": eval_s}


def _summaries(ev: dict, mask) -> dict:
    from analysis import metrics

    with warnings.catch_warnings():  # pixels whose reference is 0 have no relative error: NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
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
    from analysis import figures, metrics, model

    out_fig = paths.report_dir(ctx.out)
    ev_numbers, atlas_pixels = {}, []
    for job in [j for j in ctx.study.jobs if j.id in ctx.geometry]:
        (layers, meta) = ctx.read(job.id)
        ref, var = layers[""], layers["var"]
        geom = ctx.geometry[job.id]
        phys = model.physical_params(meta.get("params"))
        base_key = job.label if job.group == "scene" else (ctx.study.sweeps[job.sweep]["base"] if job.sweep else None)
        sets = parameter_sets(ctx, base_key, phys)
        shown = shown_set(sets)
        # CIELAB white: the scene's own light at the layer top (a white Lambertian surface
        # there, model.physical_params), the same for every fit; a single scene's fit can
        # leave N0 unconstrained (eye at one depth) and must not set the colour scale.
        white = phys.n0
        entry = {"kind": job.kind, "group": job.group, "label": job.label, "calibration_key": base_key,
                 **{w: params_to_dict(sets[w]) if w in sets else None for w in SHOWN_ORDER}, "shown": shown,
                 "methods": {}}
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        d_haze = np.zeros(geom.sin_phi.shape)
        d_haze[seg.entered] = seg.length
        d_over_mfp = d_haze / float(np.mean(phys.mfp))
        haze_mask = seg.entered & np.isfinite(np.nanmean(ref, -1))
        entry["haze_pixel_fraction"] = float(np.mean(seg.entered))
        noise = reference_noise(ref, var, white)
        entry["reference_noise"] = {"rel_std": metrics.robust_summary(noise["abs_rel"], haze_mask),
                                    "de00_one_se": metrics.robust_summary(noise["de00"], haze_mask)}
        images = {}
        for method in model.METHODS:
            entry["methods"][method] = {}
            for which, p in sets.items():
                ev = evaluate_image(ref, var, geom, p, white, method)
                entry["methods"][method][which] = {"all": _summaries(ev, np.ones_like(haze_mask)),
                                                   "haze": _summaries(ev, haze_mask)}
                if which == shown:
                    images[method] = ev
        ev_numbers[job.id] = entry
        if job.group == "scene":
            undecided = np.asarray(images["paper"]["labels"] == "reference too noisy")
            path = figures.side_by_side(
                out_fig / f"scene_{job.label}.png",
                f"{job.label}: reference vs model ({shown} parameters)",
                ref, {m: images[m]["image"] for m in images}, {m: images[m]["rel"] for m in images},
                {m: images[m]["de00"] for m in images}, undecided)
            ctx.figures[f"scene_{job.label}"] = (path, f"Scene {job.label}", "analysis.figures.side_by_side")
            cases = pixel_cases(geom)
            phi = np.degrees(np.arcsin(np.clip(geom.sin_phi, -1, 1)))
            for m, ev in images.items():
                atlas_pixels.append({"method": m, "case": cases, "d_over_mfp": d_over_mfp, "phi_deg": phi,
                                     "de00": ev["de00"], "abs_rel": np.abs(np.nanmean(ev["rel"], -1)),
                                     "mask": haze_mask, "noise": noise})
    ctx.numbers["evaluation"] = ev_numbers
    ctx.numbers["atlas"] = {"pixels": _pixel_atlas(ctx, atlas_pixels, out_fig), "sweeps": _sweep_atlas(ctx, out_fig)}


def _pixel_atlas(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Error against d/lambda and view elevation, per case and method, pooled over scenes,
    with the references' own noise (one standard error, same units) in the same bins."""
    from analysis import figures

    def cat(rows, key, metric=None):
        return np.concatenate([(r[key][metric] if metric else r[key]).ravel() for r in rows])

    result = {}
    for quantity, xlabel, bins, logx in (("d_over_mfp", "in-haze path length d / lambda", ATLAS_D_BINS, True),
                                         ("phi_deg", "view elevation phi [deg]", ATLAS_PHI_BINS, False)):
        for metric, ylabel in (("de00", "CIEDE2000"), ("abs_rel", "|relative error|")):
            series, table = {}, {}
            for method in dict.fromkeys(p["method"] for p in pixels):
                rows = [p for p in pixels if p["method"] == method]
                x, y, noise = cat(rows, quantity), cat(rows, metric), cat(rows, "noise", metric)
                for case in CASES:
                    mask = cat(rows, "case") == case
                    mask &= cat(rows, "mask").astype(bool)
                    b = _binned(x, y, mask, bins, logx)
                    if b["x"]:
                        b["noise_median"] = _binned(x, noise, mask, bins, logx)["median"]
                        table[f"{case} | {method}"] = b
                        if method == "paper" or case == CASES[0]:
                            series[f"{case} | {method}"] = (b["x"], b["median"], b["p16"], b["p84"])
                if method == "paper":
                    nb = _binned(x, noise, cat(rows, "mask").astype(bool), bins, logx)
                    series["reference noise, 1 s.e. (all cases)"] = (nb["x"], nb["median"], nb["median"], nb["median"])
            name = f"atlas_{metric}_vs_{quantity}"
            if series:
                path = figures.binned_error(out_fig / f"{name}.png", f"{ylabel} against {xlabel}", xlabel, series,
                                            thresholds=(1.0, 2.0) if metric == "de00" else (0.05,), ylabel=ylabel,
                                            logx=logx)
                ctx.figures[name] = (path, f"Failure atlas: {ylabel} against {xlabel} (pixels pooled over the "
                                           f"study's scenes; median and 16-84 % band; the references' own noise of "
                                           f"one standard error for comparison)", "analysis.figures.binned_error")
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
            # every method with the shipped (joint) parameters, and the paper's own physical guess
            shown = next((w for w in SHOWN_ORDER if any(r["params"] == w for r in rows)), "physical")
            curves = [(m, shown) for m in dict.fromkeys(r["method"] for r in rows)] + [("paper", "physical")]
            for method, which in dict.fromkeys(curves):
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


# ------------------------------------------------------------------ error against time


def error_vs_time(ctx: Context) -> None:
    """Reference error against render time from progressively more passes, against each
    model's evaluation time and error; the crossover render time per scene.

    The reference error of a k-pass mean is its RMS relative standard error over the
    haze pixels, estimated from those k passes alone (sample variance / k) when the
    per-pass images are kept, else from the full variance image scaled by K/k."""
    from analysis import figures, metrics

    out_fig = paths.report_dir(ctx.out)
    result = {}
    for job in ctx.study.scene_jobs():
        e = ctx.numbers["evaluation"].get(job.id)
        if e is None:
            continue
        layers, meta = ctx.read(job.id)
        ref, var = layers[""], layers["var"]
        mask = np.isfinite(ref).all(-1) & (np.nanmean(ref, -1) > 0)
        times = np.cumsum(np.asarray(meta.get("pass_times_s") or [], float))
        passes = progressive_passes(ctx, job.id)
        if passes is not None and len(passes) >= 2:
            errs, ts = [], []
            for k in range(2, len(passes) + 1):
                sub = passes[:k]
                mean = sub.mean(0)
                se = sub.std(0, ddof=1) / np.sqrt(k)
                rel = metrics.relative_std(np.nanmean(mean, -1), np.nanmean(se**2, -1))
                errs.append(float(np.sqrt(np.nanmean(rel[mask] ** 2))))
                ts.append(float(times[k - 1]) if len(times) >= k else float("nan"))
            source = "per-pass images"
        else:
            K = int(meta.get("passes", 1))
            rel_full = metrics.relative_std(np.nanmean(ref, -1), np.nanmean(var, -1))
            e_full = float(np.sqrt(np.nanmean(rel_full[mask] ** 2)))
            ks = np.arange(1, K + 1)
            errs = list(e_full * np.sqrt(K / ks))
            ts = list(times[:K]) if len(times) >= K else list(ks * meta.get("wall_time_s", np.nan) / K)
            source = "variance image scaled by K/k"
        models, rows = {}, {}
        for method, r in e["methods"].items():
            s = r[e["shown"]]
            model_err = s["all"]["rel"]["rms"]
            models[method] = (max(s["all"]["eval_time_s"], 1e-6), model_err)
            rows[method] = {"eval_time_s": s["all"]["eval_time_s"], "rms_rel_error": model_err,
                            "crossover_render_time_s": metrics.crossover_time(np.asarray(ts), np.asarray(errs), model_err)}
        result[job.label] = {"time_s": ts, "ref_rms_rel_error": errs, "source": source, "models": rows,
                             "slope": metrics.power_law_exponent(np.asarray(ts), np.asarray(errs)) if len(ts) > 1 else None}
        path = figures.error_vs_time(out_fig / f"time_{job.label}.png", f"{job.label}: error against time",
                                     np.asarray(ts), np.asarray(errs), models)
        ctx.figures[f"time_{job.label}"] = (path, f"Error against run time, scene {job.label} ({source})",
                                            "analysis.figures.error_vs_time")
    ctx.numbers["error_vs_time"] = result


def progressive_passes(ctx: Context, job_id: str):
    """The per-pass images (K, H, W, 3) of a render, or None if the file has none."""
    from .render import load_passes

    return load_passes(ctx.read(job_id)[0])


# ------------------------------------------------------------------ light profile (probe)


def light_profiles(ctx: Context) -> None:
    """N(dz) from every probe render: exponential and linear fits, delta against the
    physics (1/lambda and the diffusion sigma_tr)."""
    from analysis import figures, model
    from analysis.profile import fit_profile, probe_profile

    out_fig = paths.report_dir(ctx.out)
    result, series, fits = {}, {}, {}
    for job in [j for j in ctx.study.jobs if j.kind == "probe" and j.id in ctx.renders]:
        layers, meta = ctx.read(job.id)
        depth, n, n_err = probe_profile(layers, meta)
        p = meta["params"]
        mfp = float(np.mean(np.atleast_1d(p["mfp"])))
        fit = fit_profile(depth, n, n_err, mfp=mfp)
        sigma_tr = float(np.mean(model.diffusion_sigma_tr(1.0 / np.atleast_1d(np.asarray(p["mfp"], float)),
                                                          np.atleast_1d(np.asarray(p["albedo"], float)), float(p["g"]))))
        fit.update({"inv_mfp": 1.0 / mfp, "sigma_tr": sigma_tr, "albedo": p["albedo"], "g": p["g"],
                    "delta_over_inv_mfp": fit["delta"] * mfp, "delta_over_sigma_tr": fit["delta"] / sigma_tr
                    if sigma_tr > 0 else float("nan"), "depth_m": depth.tolist(), "n": n.tolist(),
                    "n_err": n_err.tolist()})
        result[job.label] = fit
        series[job.label] = (n.mean(-1) if n.ndim > 1 else n, n_err.mean(-1) if n_err.ndim > 1 else n_err)
        fits[f"{job.label}: exp fit"] = (lambda z, f=fit: f["n0"] * np.exp(-f["delta"] * z))
        fits[f"{job.label}: linear fit"] = (lambda z, f=fit: f["lin_c0"] - f["lin_c1"] * z)
    if result:
        path = figures.profile(out_fig / "light_profile.png", "light profile inside the layer", depth, series, fits)
        ctx.figures["light_profile"] = (path, "Mean radiance N against depth below the top (probe, direct sun "
                                              "included), with exponential (6) and linear fits",
                                        "analysis.figures.profile")
    ctx.numbers["light_profile"] = result


# ------------------------------------------------------------------ stability audit


def _fan_geometry(h: float, eye_z: float, n: int = 181, distance: float = np.inf):
    """A synthetic geometry: one ray per view elevation from -90 to +90 degrees, ground
    below (distance to the ground for rays going down), sky above."""
    from analysis.model import Geometry

    phi = np.radians(np.linspace(-90.0, 90.0, n))
    s = np.sin(phi)
    with np.errstate(divide="ignore"):
        to_ground = np.where(s < 0, eye_z / -s, np.inf)
    dist = np.minimum(to_ground, distance)
    sky = ~np.isfinite(dist)
    with np.errstate(invalid="ignore"):  # inf * 0 on sky rays, masked by np.where
        z_hit = np.where(sky, np.nan, np.where(dist == to_ground, 0.0, eye_z + dist * s))
    return Geometry(layer_top=h, eye_z=eye_z, sin_phi=s[None, :], distance=dist[None, :],
                    surface_z=z_hit[None, :],
                    albedo=np.where(sky[..., None], 0.0, 0.3)[None, :, :] * np.ones((1, n, 3)),
                    sky=sky[None, :], sky_radiance=np.full(3, 0.05))


#: Stiff and extreme cases of the model: (name, layer top h, eye height, params change).
MODEL_CASES = [
    ("layer optical thickness 1000", 1000.0, 10.0, {"mfp": 1.0}),
    ("lambda = 1e-6 h (tiny)", 100.0, 20.0, {"mfp": 1e-4}),
    ("lambda = 1e6 h (huge)", 100.0, 20.0, {"mfp": 1e8}),
    ("eye exactly at the layer top", 100.0, 100.0, {}),
    ("eye 1e-9 m below the top", 100.0, 100.0 - 1e-9, {}),
    ("k = 1/lambda - delta sin(phi) = 0 (delta = 1/lambda, looking up)", 100.0, 20.0, {}),
    ("d -> 0 (object 1e-9 m away)", 100.0, 20.0, {"distance": 1e-9}),
    ("dz of 10^4 mean free paths", 1e5, 1.0, {"mfp": 10.0}),
    ("grazing sun (N0 from 1 deg elevation)", 100.0, 20.0, {"n0_scale": np.sin(np.radians(1.0))}),
]


def stability(ctx: Context) -> None:
    from analysis import model

    rows = []
    for job in [j for j in ctx.study.jobs if j.group == "stability"]:
        case = next(c for c in ctx.study.stability if c["name"] == job.label)
        row = {"part": "renderer", "case": job.label, "handling": case.get("handling", "")}
        if job.id in ctx.failures:
            row.update({"finite": False, "result": ctx.failures[job.id]})
        else:
            layers, meta = ctx.read(job.id)
            ref, var = layers[""], layers["var"]
            finite = bool(np.isfinite(ref).all() and np.isfinite(var).all())
            rel = np.sqrt(np.nanmean(var)) / max(float(np.nanmean(ref)), 1e-300)
            row.update({"finite": finite, "time_s": meta.get("wall_time_s"),
                        "result": f"mean radiance {float(np.nanmean(ref)):.4g}, relative noise {rel:.2g}"})
        rows.append(row)
    for name, h, eye_z, change in MODEL_CASES:
        base = model.physical_params({})
        mfp = change.get("mfp", float(base.mfp[0]))
        p = model.HazeParams(mfp=np.full(3, mfp), delta=1.0 / mfp, n0=base.n0 * change.get("n0_scale", 1.0), a=base.a)
        geom = _fan_geometry(h, eye_z, distance=change.get("distance", np.inf))
        for method in model.METHODS:
            t0 = time.perf_counter()
            try:
                with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
                    img = model.radiance(geom, p, method)
                    disp = model.display(geom, p, method)
                dt = time.perf_counter() - t0
                bound = max(float(np.max(p.n0)), float(np.max(geom.sky_radiance)))
                finite = bool(np.isfinite(img).all() and np.isfinite(disp).all())
                ok = finite and bool((img >= 0).all()) and bool((img <= bound * (1 + 1e-12)).all())
                result = f"range [{np.min(img):.3g}, {np.max(img):.3g}], {'within' if ok else 'OUTSIDE'} [0, max(N0, sky)]"
            except FloatingPointError as exc:
                dt, finite, result = time.perf_counter() - t0, False, f"floating-point exception: {exc}"
            rows.append({"part": "model", "case": f"{name} [{method}]", "finite": finite, "time_s": dt,
                         "result": result, "handling": "log-space exponents, relexp() for k d -> 0, masks for "
                                                      "pixels outside the haze (analysis/model.py)"})
    rows.extend(fit_stability(ctx))
    ctx.numbers["stability"] = rows


#: Chain length of the fits in the stability audit (they test finiteness, not precision).
STABILITY_FIT_STEPS = 300


def fit_stability(ctx: Context) -> list[dict]:
    """The fit on the stiff stability renders: a MAP fit must end finite."""
    from analysis import calibrate as cal

    rows = []
    for job in [j for j in ctx.study.jobs if j.group == "stability" and j.id in ctx.renders and j.id in ctx.geometry]:
        t0 = time.perf_counter()
        try:
            ds = cal.dataset_from_render(ctx.renders[job.id], key=job.label, geometry=ctx.geometry[job.id])
            fit = cal.fit([ds], method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                          max_pixels=ctx.study.calibration.get("max_pixels"), max_steps=STABILITY_FIT_STEPS)
            finite = all(np.isfinite(np.asarray(v, float)).all() for v in fit["map"].values())
            result = "MAP " + ", ".join(f"{k}={np.round(np.asarray(v, float), 4).tolist()}" for k, v in fit["map"].items())
        except Exception as exc:  # noqa: BLE001 - the audit reports whatever happens
            finite, result = False, f"{type(exc).__name__}: {exc}"
        rows.append({"part": "fit", "case": job.label, "finite": finite, "time_s": time.perf_counter() - t0,
                     "result": result, "handling": "bounded log-parameters, priors; the MAP is found by "
                                                   "scipy.optimize from several starts (analysis/calibrate.py)"})
    return rows


# ------------------------------------------------------------------ the paper's slips


def slips(ctx: Context) -> None:
    """Evidence on the paper's printed sign and normalisation, and on the profile shape."""
    from analysis import metrics, model
    from analysis.slips import VARIANTS

    rows = []
    for job in ctx.study.scene_jobs():
        if job.id not in ctx.geometry:
            continue
        layers, _ = ctx.read(job.id)
        ref = layers[""]
        e = ctx.numbers["evaluation"][job.id]
        p = params_from_map(e[e["shown"]])
        geom = ctx.geometry[job.id]
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        if not seg.entered.any():
            continue
        up = seg.entered & (geom.sin_phi > 0.05)
        down = seg.entered & (geom.sin_phi < -0.05)
        for name, img in (("paper (physical sign)", model.radiance(geom, p, "paper")),
                          ("exact (with 1/lambda)", model.radiance(geom, p, "exact")),
                          *((n, model.method_radiance(v, geom, p)) for n, v in VARIANTS.items())):
            rel = np.nanmean(metrics.relative_error(img, ref), -1)
            rows.append({"scene": job.label, "variant": name,
                         "rel_median_up": metrics.robust_summary(rel, up)["median"],
                         "rel_median_down": metrics.robust_summary(rel, down)["median"],
                         "rel_median_haze": metrics.robust_summary(rel, seg.entered)["median"]})
    ctx.numbers["slips"] = {"variants": rows}


# ------------------------------------------------------------------ 6. report


#: Just-noticeable colour difference the atlas judges by (CIEDE2000) and the factor by
#: which a larger error must exceed the references' own noise to be called a failure.
HOLDS_DE00 = 2.0
FAIL_OVER_NOISE = 3.0


def _holds_table(ctx: Context) -> list[list]:
    """'The approximation holds within X where ..., fails where ...', from the pixel atlas:
    a d/lambda bin holds where the median CIEDE2000 <= HOLDS_DE00, fails where it is larger
    and exceeds FAIL_OVER_NOISE x the references' noise there, else is undecided."""
    rows = []
    atlas = ctx.numbers.get("atlas", {}).get("pixels", {}).get("atlas_de00_vs_d_over_mfp", {})
    for key, b in atlas.items():
        case, method = key.split(" | ")
        holds, fails, undecided = [], [], []
        for x, m, nz in zip(b["x"], b["median"], b["noise_median"]):
            (holds if m <= HOLDS_DE00 else fails if m > FAIL_OVER_NOISE * nz else undecided).append(x)
        rng = lambda xs: f"d/λ ≈ {min(xs):.2g}–{max(xs):.2g}" if xs else "nowhere"  # noqa: E731
        rows.append([method, case, f"{min(b['median']):.2g}–{max(b['median']):.2g}",
                     f"{min(b['noise_median']):.2g}–{max(b['noise_median']):.2g}", rng(holds), rng(fails),
                     rng(undecided)])
    return sorted(rows)


def _fig(ctx: Context, name: str) -> str:
    from analysis import report as R

    if name not in ctx.figures:
        return ""
    path, caption, made_by = ctx.figures[name]
    return R.figure(path, caption, made_by)


def _write_csv(path: Path, header: list, rows: list) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def _glance(n: dict) -> str:
    """The headline findings, each sentence built from the pipeline's numbers."""
    from analysis import report as R

    items = []
    val = n.get("validation") or {}
    if val.get("rows"):
        ok = sum(r["pass"] for r in val["rows"])
        items.append(f"Renderer against adding-doubling: {ok} of {len(val['rows'])} slab R/T values agree "
                     f"({R.esc(val.get('criterion', ''))}).")
    joint = (n.get("calibration") or {}).get("joint") or {}
    jp, phys = joint.get("params") or {}, joint.get("physical") or {}
    if jp:
        def iv(name):
            v = jp.get(name, {})
            return f"{R.fmt(v.get('median'))} [{R.fmt(v.get('p16'))}, {R.fmt(v.get('p84'))}]"
        mfp_key = "mfp" if "mfp" in jp else next((k for k in jp if k.startswith("mfp")), None)
        conv = (joint.get("convergence") or {}).get("converged")
        items.append(
            f"Joint calibration ({'converged' if conv else 'NOT converged'}): lambda = {iv(mfp_key)} m against the "
            f"medium's 1/sigma_t = {R.fmt(np.mean(phys.get('inv_sigma_t', [np.nan])))} m; delta = {iv('delta')} /m, "
            f"{R.fmt(phys.get('ratio_delta_to_sigma_tr'))} x the diffusion sigma_tr "
            f"({R.fmt(phys.get('sigma_tr'))} /m) and {R.fmt(phys.get('ratio_delta_to_inv_mfp'))} x 1/lambda "
            f"(the paper suggests 1); a = {iv('a')} (the simulator uses 0.1).")
    ev = [e for e in (n.get("evaluation") or {}).values() if e["group"] == "scene"]
    if ev:
        rows = []
        for method in ev[0]["methods"]:
            for which in SHOWN_ORDER[::-1]:
                rel = [e["methods"][method][which]["haze"]["rel"]["median"] for e in ev if which in e["methods"][method]]
                de = [e["methods"][method][which]["haze"]["de00"]["median"] for e in ev if which in e["methods"][method]]
                if rel:
                    rows.append([method, which, float(np.nanmedian(rel)), float(np.nanmedian(de))])
        noise_rel = float(np.nanmedian([e["reference_noise"]["rel_std"]["median"] for e in ev]))
        noise_de = float(np.nanmedian([e["reference_noise"]["de00_one_se"]["median"] for e in ev]))
        items.append("Model error over the pixels whose path enters the haze, median over the study's scenes:"
                     + R.table(["method", "parameters", "median |relative error|", "median CIEDE2000"], rows, left=2)
                     + f"The references' own noise on those pixels: median relative standard error "
                       f"{R.fmt(noise_rel)}, CIEDE2000 of one standard error {R.fmt(noise_de)}; errors near these "
                       f"values are mostly the references' noise (section 3 separates them pixel by pixel).")
    prof = (n.get("light_profile") or {})
    for key, f in prof.items():
        items.append(f"Light profile ({R.esc(key)}, albedo {R.esc(f['albedo'])}): the {f['better']} profile fits "
                     f"better (chi^2/dof {R.fmt(f['exp_chi2_dof'])} exponential, {R.fmt(f['lin_chi2_dof'])} linear); "
                     f"fitted delta = {R.fmt(f['delta'])} /m = {R.fmt(f['delta_over_sigma_tr'])} sigma_tr = "
                     f"{R.fmt(f['delta_over_inv_mfp'])} / lambda.")
    times = [m["crossover_render_time_s"] for t in (n.get("error_vs_time") or {}).values()
             for name, m in t["models"].items() if name == "paper"]
    times = [t for t in times if t is not None and np.isfinite(t)]
    if times:
        items.append(f"Brute force matches the paper's approximation after a median {R.fmt(float(np.median(times)))} s "
                     f"of rendering per scene at this resolution (range {R.fmt(min(times))}-{R.fmt(max(times))} s), "
                     f"against milliseconds for the model.")
    bad = [r for r in (n.get("stability") or []) if not r.get("finite")]
    items.append(f"Stability audit: {len(n.get('stability') or []) - len(bad)} of {len(n.get('stability') or [])} "
                 f"stiff or extreme cases finite" + (": not finite: " + R.esc(", ".join(r["case"] for r in bad)) if bad else "."))
    return "<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def report(ctx: Context) -> Path:
    from analysis import report as R
    from analysis.jsonio import write_json

    n = ctx.numbers
    out = paths.report_dir(ctx.out)
    sections = []

    sections.append(("glance", "At a glance", _glance(n)))

    # 1. reproducibility
    env_rows = [[k, str(v)] for k, v in n["environment"].items()]
    st = n["study"]
    body = R.table(["item", "value"], env_rows, left=2)
    body += (f"<p>Study <b>{R.esc(st['name'])}</b> ({R.esc(st['source'])}): {R.esc(st['description'])} "
             f"Base seed {st['seed']}; {st['n_renders']} renders taking "
             f"{R.fmt(sum({r['file']: r.get('wall_time_s') or 0 for r in n.get('renders', {}).values()}.values()))} s "
             f"of rendering in all (each distinct render once); "
             f"this run's wall time {R.fmt(n.get('wall_time_s'))} s (work already on disk is reused).</p>")
    rrows = [[jid, r["kind"], r["spp"], r["passes"], ", ".join(map(str, (r.get("seeds") or [])[:3])) + " …",
              r.get("wall_time_s")] for jid, r in n.get("renders", {}).items()]
    body += "<h3>Reference renders</h3>" + R.table(["render", "scene", "spp/pass", "passes", "seeds", "time [s]"], rrows, left=2)
    val = n.get("validation", {}).get("rows", [])
    if val:
        body += ("<h3>Renderer against adding-doubling (slab under a collimated normal sun)</h3>"
                 + R.table(["albedo", "b", "g", "quantity", "Mitsuba", "± s.e.", "adding-doubling", "z", "pass"],
                           [[v["albedo"], v["b"], v["g"], v["quantity"], v["mitsuba"], v["se"], v["reference"], v["z"],
                             "yes" if v["pass"] else "NO"] for v in val],
                           classes=["good" if v["pass"] else "bad" for v in val], left=0)
                 + f"<p class=small>{R.esc(n['validation'].get('criterion', ''))}</p>")
    if n.get("render_failures"):
        body += "<p>Renders that failed or were refused: " + R.esc(n["render_failures"]) + "</p>"
    sections.append(("repro", "1. Reproducibility and validation of the references", body))

    # 2. calibration
    cal = n.get("calibration") or {}
    body = ""
    for key, entry in list((cal.get("scenes") or {}).items()) + ([("joint", cal["joint"])] if cal.get("joint") else []):
        prow = []
        for pname, v in (entry.get("params") or {}).items():
            prow.append([pname, v.get("median"), f"{R.fmt(v.get('p16'))} – {R.fmt(v.get('p84'))}",
                         f"{R.fmt(v.get('p2.5'))} – {R.fmt(v.get('p97.5'))}", v.get("map"),
                         "fixed" if v.get("fixed") else "", R.esc(v.get("note", ""))])
        conv = entry.get("convergence", {})
        phys = entry.get("physical", {})
        body += (f"<h3>{R.esc(key)}</h3>" + R.table(["parameter", "median", "16–84 %", "2.5–97.5 %", "MAP", "", "note"],
                                                    prow, left=1)
                 + "<p class=small>Convergence: " + ", ".join(
                     f"{k} {R.fmt(conv.get(k))}" for k in ("converged", "n_steps", "n_tau", "acceptance") if k in conv)
                 + ". Against the physics: " + ", ".join(
                     f"{k} {R.fmt(np.mean(v)) if isinstance(v, list) else R.fmt(v)}" for k, v in phys.items()
                     if k != "note" and not k.endswith("per_channel")) + ".</p>")
        cp = paths.results_dir(ctx.out) / "calibration" / f"corner_{key}.png"
        if cp.exists():
            body += R.figure(cp, f"Posterior of the {key} calibration", "analysis.calibrate.corner_plot", width="55%")
    sections.append(("calibration", "2. Calibrated parameters against their physical counterparts", body or "<p>No calibration.</p>"))

    # 3. side by side
    body = ("<p>Parameter sets: <b>physical</b> = the scene's physics as the paper suggests (lambda = 1/sigma_t, "
            "delta = 1/lambda, a = 0.1, N0 = a white Lambertian surface at the top); <b>calibrated</b> = this "
            "scene's own fit; <b>joint</b> = the joint fit over the study's scenes (one set for the whole layer, what "
            "a shader would use). Figures show the joint set where it exists. Error shares: a pixel's error is the "
            "model's only where it exceeds 3 standard errors of the reference; 'undecided' pixels had references too "
            "noisy to tell.</p>")
    for jid, e in n.get("evaluation", {}).items():
        if e["group"] != "scene":
            continue
        srows = []
        for method, r in e["methods"].items():
            for which, s in r.items():
                h = s["haze"]
                srows.append([method, which, h["rel"]["median"], h["rel"]["p90"], h["de00"]["median"], h["de00"]["p90"],
                              h["attribution"]["model error"], h["attribution"]["reference too noisy"]])
        body += _fig(ctx, f"scene_{e['label']}") + R.table(
            ["method", "parameters", "median |rel|", "p90 |rel|", "median ΔE00", "p90 ΔE00", "model-error share",
             "undecided share"], srows, left=2)
    sections.append(("side", "3. Reference and model side by side", body))

    # 4. atlas
    body = "".join(_fig(ctx, k) for k in ctx.figures if k.startswith("atlas_"))
    body += "".join(_fig(ctx, k) for k in ctx.figures if k.startswith("sweep_"))
    body += (f"<h3>Where the approximation holds (median CIEDE2000 ≤ {HOLDS_DE00:g}) and where it fails (above "
             f"that and above {FAIL_OVER_NOISE:g} x the references' own noise)</h3>"
             + R.table(["method", "case", "median ΔE00 range", "reference noise ΔE00 (1 s.e.)", "holds where",
                        "fails where", "references too noisy where"], _holds_table(ctx), left=7))
    sections.append(("atlas", "4. Failure atlas", body))

    # 5. error vs time
    body = ""
    trows = []
    for scene, t in n.get("error_vs_time", {}).items():
        body += _fig(ctx, f"time_{scene}")
        for method, m in t["models"].items():
            trows.append([scene, method, m["eval_time_s"], m["rms_rel_error"], m["crossover_render_time_s"], t.get("slope")])
    body += R.table(["scene", "method", "model time [s]", "model RMS rel. error", "render time to match [s]",
                     "reference error slope"], trows, left=2)
    sections.append(("time", "5. Error against run time", body))

    # 6. stability
    srows = [[r["part"], r["case"], "yes" if r.get("finite") else "NO", r.get("time_s"), R.esc(r.get("result", "")),
              R.esc(r.get("handling", ""))] for r in n.get("stability", [])]
    sections.append(("stability", "6. Numerical stability on stiff and extreme cases",
                     R.table(["part", "case", "finite", "time [s]", "result", "what the code does"], srows, left=6,
                             classes=["good" if r.get("finite") else "bad" for r in n.get("stability", [])])))

    # 7. slips
    sl = n.get("slips", {})
    body = R.table(["scene", "variant", "median |rel| looking up", "median |rel| looking down", "median |rel| in haze"],
                   [[r["scene"], r["variant"], r["rel_median_up"], r["rel_median_down"], r["rel_median_haze"]]
                    for r in sl.get("variants", [])], left=2)
    prof = n.get("light_profile", {})
    body += _fig(ctx, "light_profile") + R.table(
        ["probe", "albedo", "g", "delta [1/m]", "± s.e.", "1/lambda", "sigma_tr", "delta·lambda", "delta/sigma_tr",
         "χ²/dof exp", "χ²/dof linear", "better"],
        [[k, str(v["albedo"]), v["g"], v["delta"], v["delta_se"], v["inv_mfp"], v["sigma_tr"], v["delta_over_inv_mfp"],
          v["delta_over_sigma_tr"], v["exp_chi2_dof"], v["lin_chi2_dof"], v["better"]] for k, v in prof.items()], left=1)
    sections.append(("slips", "7. The paper's slips: confirmed or refuted", body))

    write_json(out / "numbers.json", n)
    _write_csv(out / "stability.csv", ["part", "case", "finite", "time_s", "result"],
               [[r["part"], r["case"], r.get("finite"), r.get("time_s"), r.get("result")] for r in n.get("stability", [])])
    _write_csv(out / "errors.csv", ["render", "method", "params", "median_abs_rel", "median_de00", "model_error_share"],
               [[jid, m, w, s["haze"]["rel"]["median"], s["haze"]["de00"]["median"], s["haze"]["attribution"]["model error"]]
                for jid, e in n.get("evaluation", {}).items() for m, r in e["methods"].items() for w, s in r.items()])
    return R.write(out / "index.html", f"hazestudy: Renk (2011) haze model against path-traced ground truth "
                                       f"({ctx.study.name} study)", sections, n)
