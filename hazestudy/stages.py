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
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import stats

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
    from . import disort_render
    from .render import render

    if job.engine == "disort":
        return Path(disort_render.render(spec, out=paths.renders_dir(ctx.out)))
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
            if job.group != "stability" and not (job.twin_of or "").startswith("stability/"):
                raise
            ctx.failures[job.id] = f"{type(exc).__name__}: {exc}"
            ctx.progress.step(i, len(jobs), f"{job.id}: FAILED ({exc})")
            continue
        ctx.renders[job.id] = path
        meta = ctx.read(job.id)[1]
        table[job.id] = {
            "file": str(path.relative_to(ctx.out)) if path.is_relative_to(ctx.out) else str(path),
            "kind": job.kind, "group": job.group, "label": job.label, "engine": job.engine,
            "spp": meta.get("spp"), "passes": meta.get("passes"), "seeds": meta.get("seeds"),
            "wall_time_s": meta.get("wall_time_s"), "params": meta.get("params"),
        }
        ctx.progress.step(i, len(jobs), f"{job.id}: {path.name} ({time.perf_counter() - t0:.1f} s here, "
                                        f"{meta.get('wall_time_s') or float('nan'):.1f} s {job.engine})")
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
    """Per-pixel geometry of every image render. In a path-traced render, pixels the finite
    medium box cuts short (:func:`box_clipped`) join the geometry's ``mixed`` pixels, left
    out everywhere; the discrete-ordinates slab is laterally infinite, as the model's."""
    targets = [j for j in ctx.study.jobs if j.id in ctx.renders and j.kind != "probe"]
    clipped = {}
    for i, job in enumerate(targets, 1):
        t0 = time.perf_counter()
        geom = geometry_of(ctx.specs[job.id], ctx.out)
        cut = box_clipped(ctx.specs[job.id], geom) if job.engine == "mitsuba" else np.zeros(geom.sin_phi.shape, bool)
        mixed = cut if geom.mixed is None else (np.asarray(geom.mixed, bool) | cut)
        ctx.geometry[job.id] = replace(geom, mixed=mixed)
        clipped[job.id] = int(np.count_nonzero(cut))
        ctx.progress.step(i, len(targets), f"{job.id} ({time.perf_counter() - t0:.2f} s)")
    ctx.numbers["box_clipped_pixels"] = clipped


# ------------------------------------------------------------------ 4. calibration


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _code_digest(*files) -> str:
    """Hash of source files: a cached result is redone when the code that made it changes."""
    return _digest([(Path(f).name, hashlib.sha256(Path(f).read_bytes()).hexdigest()) for f in files])


def calibration(ctx: Context) -> None:
    """Calibrate on the study's scenes (not sweeps) twice: on the converged references
    (discrete ordinates where plane-parallel: the parameters the study ships) and, beside
    it, on the path-traced renders of the same scenes; each reuses its file for the same
    inputs. The report compares the two."""
    ctx.numbers["calibration"] = _calibrate(ctx, ctx.study.scene_jobs(), paths.calibration_file(ctx.out), "")
    traced = ctx.study.pathtraced_scene_jobs()
    if traced and any(j.engine == "disort" for j in ctx.study.scene_jobs()):
        ctx.numbers["calibration_pathtraced"] = _calibrate(
            ctx, traced, paths.calibration_file(ctx.out, "pathtraced"), "pathtraced")


def _calibrate(ctx: Context, jobs: list, target: Path, tag: str) -> dict:
    from analysis import calibrate as cal
    from analysis import model, perception
    from analysis.jsonio import write_json

    jobs = [j for j in jobs if j.id in ctx.renders]
    inputs = {j.label: str(ctx.renders[j.id]) for j in jobs}
    # the pixels left out (geometry's mixed, finite box) are inputs too
    masks = {j.label: hashlib.sha256(np.packbits(np.asarray(ctx.geometry[j.id].mixed, bool)).tobytes()).hexdigest()
             for j in jobs if j.id in ctx.geometry and ctx.geometry[j.id].mixed is not None}
    key = _digest({"inputs": {k: Path(v).name for k, v in inputs.items()}, "masks": masks,
                   "config": ctx.study.calibration,
                   "seed": ctx.study.seed, "code": _code_digest(cal.__file__, model.__file__, perception.__file__)})
    if target.exists():
        old = json.loads(target.read_text())
        if old.get("inputs_digest") == key:
            ctx.progress.info(f"reusing {target} (same inputs)")
            return old
    datasets = [cal.dataset_from_render(ctx.renders[j.id], key=j.label,
                                        geometry=ctx.geometry.get(j.id)) for j in jobs]
    opts = {k: v for k, v in ctx.study.calibration.items() if k != "method"}
    figdir = paths.results_dir(ctx.out) / "calibration"
    figdir = figdir / tag if tag else figdir
    result = cal.calibrate(datasets, method=ctx.study.calibration.get("method", "paper"), seed=ctx.study.seed,
                           figures_dir=figdir, progress=ctx.progress.info, **opts)
    result["inputs_digest"] = key
    result["references"] = {j.label: j.engine for j in jobs}
    write_json(target, result)
    return result


# ------------------------------------------------------------------ 5. evaluation

#: Bins of the failure atlas: in-haze path length in mean free paths, and view elevation.
ATLAS_D_BINS = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf])
ATLAS_PHI_BINS = np.array([-90.0, -45.0, -20.0, -5.0, 5.0, 20.0, 45.0, 90.0])
#: View azimuth from the sun [deg] and sun elevation [deg] bins.
ATLAS_AZ_BINS = np.array([0.0, 15.0, 45.0, 75.0, 105.0, 135.0, 165.0, 180.0001])
ATLAS_SUN_BINS = np.array([0.0, 7.5, 15.0, 30.0, 50.0, 70.0, 90.0001])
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
#: Every parameter set, in the report's order: the paper's guess ("physical": lambda =
#: 1/sigma_t, delta = 1/lambda), what physics predicts ("physics": delta = sigma_tr, N0
#: from the discrete-ordinates field at the top), this scene's fit, the joint fit.
PARAMETER_SETS = ("physical", "physics", "calibrated", "joint")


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


def reference_noise(ref, var, white, passes=None) -> dict:
    """The reference's own uncertainty in the units of the error maps (per pixel): the
    relative standard error of the channel mean (channels correlated: see
    :func:`analysis.metrics.channel_mean_variance`), its variance, and the CIEDE2000 of a
    one-standard-error change of the pixel (the noise floor below which no model
    difference can be seen in these references; 0 for a noise-free reference)."""
    from analysis import metrics, perception

    lum_var = metrics.channel_mean_variance(var, passes)
    rel = metrics.relative_std(np.nanmean(ref, -1), lum_var)
    de = perception.delta_e_2000(perception.reference_lab(ref + np.sqrt(np.maximum(var, 0)), white),
                                 perception.reference_lab(ref, white))
    return {"abs_rel": rel, "de00": de, "lum_var": lum_var}


def evaluate_image(ref, lum_var, geom, params, white, method: str) -> dict:
    """Model image and its error maps against one reference, in one perceptual frame.

    ``white`` (3,) is the scene's white, a white Lambertian surface under its sun and sky
    above the layer (:func:`analysis.model.physical_params`), fixed by the scene and never
    by a fit parameter. CIEDE2000 compares the model's Weber-Fechner display (eqs. 9/10,
    ``rgb_light * (1 + a ln(N_stray/N0))`` with ``rgb_light`` = N0), decoded as lightness
    ``L* = 100 v`` with ``v = display / white``, against the reference's CIELAB relative
    to ``white``; ``de00_linear`` compares the linear radiance of both in the same frame.
    ``lum_var`` is the variance of the reference's channel mean (the z-scores)."""
    from analysis import metrics, model, perception

    t0 = time.perf_counter()
    img = model.radiance(geom, params, method)
    disp = model.display(geom, params, method)
    eval_s = time.perf_counter() - t0
    rel = metrics.relative_error(img, ref)
    labels = metrics.attribute(np.nanmean(img, -1), np.nanmean(ref, -1), lum_var)
    de00 = perception.delta_e_map(ref, disp / white, white)
    de00_lin = perception.delta_e_2000(perception.reference_lab(img, white), perception.reference_lab(ref, white))
    return {"image": img, "display": disp, "rel": rel, "labels": labels, "de00": de00, "de00_linear": de00_lin,
            "eval_s": eval_s}


#: A ray whose in-haze path the medium box cuts short while its optical depth inside the
#: box is below this is seen differently by the render (sky beyond the box side) and by
#: the plane-parallel model and solver (haze): such pixels are left out and counted [1].
BOX_CLIP_TAU = 30.0


def pixel_directions(params: dict, shape: tuple) -> np.ndarray:
    """(H, W, 3) unit view directions through the pixel centres of the scene's camera
    (:func:`hazestudy.scenes.camera_of`, Mitsuba's perspective map)."""
    from .scenes import camera_of

    h, w = shape
    px, py = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = camera_of(params).direction(px, py)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def box_clipped(spec, geom) -> np.ndarray:
    """(H, W) bool: the render's finite medium box (``|x|, |y| <= extent``) cuts the ray's
    in-haze path after less than :data:`BOX_CLIP_TAU` optical depths (at the layer's
    thinnest extinction), so render and plane-parallel model disagree on what it sees."""
    from analysis import model
    from plugins.haze_medium import extinction_profile

    p = spec.params
    d = pixel_directions(p, geom.sin_phi.shape)
    t0, t1, entered = model.haze_interval(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
    with np.errstate(divide="ignore"):
        t_side = np.minimum(p["extent"] / np.abs(d[..., 0]), p["extent"] / np.abs(d[..., 1]))
    sigma_min = float(np.min(extinction_profile(np.asarray(p["h"]), 1.0 / np.max(p["mfp"]), 0.0, p["h"], p["profile"],
                                                p["scale_height"], p["edge_width"])))
    inside = np.clip(np.minimum(t1, t_side) - t0, 0.0, None)
    return entered & (t1 > t_side) & (inside * sigma_min < BOX_CLIP_TAU)


def valid_pixels(ref, geom) -> np.ndarray:
    """Pixels every comparison uses: a finite reference, not straddling an edge nor cut
    by the finite box (the geometry's ``mixed``, which the geometry stage extends by
    :func:`box_clipped`; calibration leaves the same pixels out)."""
    ok = np.isfinite(ref).all(-1)
    if geom.mixed is not None:
        ok &= ~np.asarray(geom.mixed, bool)
    return ok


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


def _bin_masks(x, y, mask, bins, log: bool = False) -> list[tuple[float, np.ndarray]]:
    """(plotting position, pixel mask) of every bin of ``x`` with at least 3 finite ``y``."""
    out = []
    for a, b, c in zip(bins[:-1], bins[1:], bin_centres(bins, log)):
        sel = mask & (x >= a) & (x < b) & np.isfinite(y)
        if np.count_nonzero(sel) >= 3:
            out.append((float(c), sel))
    return out


def _binned(x, y, mask, bins, log: bool) -> dict:
    """Median and 16/84 percentiles of ``y`` in bins of ``x`` (bins with < 3 pixels dropped)."""
    out = {"x": [], "median": [], "p16": [], "p84": [], "n": []}
    for c, sel in _bin_masks(x, y, mask, bins, log):
        v = y[sel]
        for k, val in zip(out, (c, *np.percentile(v, [50, 16, 84]).tolist(), int(v.size))):
            out[k].append(val)
    return out


def physics_params(meta: dict):
    """What physics alone predicts for the model's parameters: lambda = 1/sigma_t, delta =
    diffusion theory's sigma_tr (channel mean), N0 = the discrete-ordinates mean radiance
    at the layer top (sun included), a = the simulator's 0.1 (physics has no a)."""
    from analysis import model

    from . import disort_render

    p = meta["params"]
    phys = model.physical_params(p)
    sigma_tr = float(np.mean(model.diffusion_sigma_tr(1.0 / np.asarray(p["mfp"], float),
                                                      np.asarray(p["albedo"], float), float(p["g"]))))
    n0 = [float(sol.mean_intensity(np.zeros(1))[1][0]) for sol in disort_render.solutions(p)]
    return model.HazeParams(mfp=phys.mfp, delta=sigma_tr, n0=np.asarray(n0), a=phys.a)


#: Koschmieder's visibility in mean free paths, V = 3.912 lambda (2 % contrast) [1].
KOSCHMIEDER = 3.912
#: Names of the reference engines in the report.
REFERENCE_NAMES = {"disort": "discrete-ordinates", "mitsuba": "path-traced"}
#: Sweeps whose renders join the pixel atlas (they vary geometry, not the haze).
ATLAS_SWEEP_PARAMS = ("sun_azimuth", "sun_elevation")


def view_azimuth(spec, geom) -> np.ndarray:
    """(H, W) azimuth of each pixel's view direction from the sun's azimuth, folded to
    [0, 180] deg (0: looking toward the sun, 90: across, 180: away)."""
    d = pixel_directions(spec.params, geom.sin_phi.shape)
    az = np.degrees(np.arctan2(d[..., 1], d[..., 0])) - float(spec.params["sun_azimuth"])
    return np.abs((az + 180.0) % 360.0 - 180.0)


def evaluation(ctx: Context) -> None:
    from analysis import figures, metrics, model

    from .render import load_passes

    out_fig = paths.report_dir(ctx.out)
    ev_numbers, atlas_pixels = {}, []
    for job in [j for j in ctx.study.jobs if j.id in ctx.geometry and j.group in ("scene", "sweep")]:
        (layers, meta) = ctx.read(job.id)
        ref, var = layers[""], layers["var"]
        geom = ctx.geometry[job.id]
        phys = model.physical_params(meta.get("params"))
        base_key = job.label if job.group == "scene" else (ctx.study.sweeps[job.sweep]["base"] if job.sweep else None)
        sets = parameter_sets(ctx, base_key, phys)
        sets["physics"] = physics_params(meta)
        shown = shown_set(sets)
        # One perceptual frame per scene: a white Lambertian surface under the scene's sun
        # and sky above the layer (model.physical_params' N0), for reference and model and
        # every parameter set alike; no fit parameter moves it.
        white = phys.n0
        entry = {"kind": job.kind, "group": job.group, "label": job.label, "calibration_key": base_key,
                 "reference": job.engine, "white": white.tolist(),
                 **{w: params_to_dict(sets[w]) if w in sets else None for w in PARAMETER_SETS}, "shown": shown,
                 "methods": {}}
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        d_haze = np.zeros(geom.sin_phi.shape)
        d_haze[seg.entered] = seg.length
        d_over_mfp = d_haze / float(np.mean(phys.mfp))
        valid = valid_pixels(ref, geom)
        haze_mask = seg.entered & valid
        entry["haze_pixel_fraction"] = float(np.mean(seg.entered))
        entry["excluded_pixels"] = int(np.count_nonzero(~valid))
        noise = reference_noise(ref, var, white, load_passes(layers))
        entry["reference_noise"] = {"rel_std": metrics.robust_summary(noise["abs_rel"], haze_mask),
                                    "de00_one_se": metrics.robust_summary(noise["de00"], haze_mask)}
        images = {}
        for method in model.METHODS:
            entry["methods"][method] = {}
            for which, p in sets.items():
                ev = evaluate_image(ref, noise["lum_var"], geom, p, white, method)
                entry["methods"][method][which] = {"all": _summaries(ev, valid), "haze": _summaries(ev, haze_mask)}
                if which == shown:
                    images[method] = ev
        ev_numbers[job.id] = entry
        if job.group == "scene":
            undecided = np.asarray(images["paper"]["labels"] == "reference too noisy")
            path = figures.side_by_side(
                out_fig / f"scene_{job.label}.png",
                f"{job.label}: {REFERENCE_NAMES[job.engine]} reference vs model ({shown} parameters)",
                ref, {m: images[m]["image"] for m in images}, {m: images[m]["rel"] for m in images},
                {m: images[m]["de00"] for m in images}, undecided, excluded=~valid)
            ctx.figures[f"scene_{job.label}"] = (
                path, f"Scene {job.label} against its {REFERENCE_NAMES[job.engine]} reference. Row 1: images with one "
                      f"common exposure (Reinhard tone map x/(1+x) of radiance / its 90th percentile, sRGB); row 2: "
                      f"signed relative error of the linear radiance (blue: model too dark); row 3: CIEDE2000 of the "
                      f"Weber-Fechner display against the reference, both relative to the scene white (1 = just "
                      f"noticeable). Grey crosses: pixels left out (edges, finite box).",
                "analysis.figures.side_by_side")
        if job.group == "scene" or (job.sweep and ctx.study.sweeps[job.sweep]["param"] in ATLAS_SWEEP_PARAMS):
            cases = pixel_cases(geom)
            phi = np.degrees(np.arcsin(np.clip(geom.sin_phi, -1, 1)))
            az = view_azimuth(ctx.specs[job.id], geom)
            sun_el = np.full(phi.shape, float(meta["params"]["sun_elevation"]))
            for m, ev in images.items():
                atlas_pixels.append({"method": m, "case": cases, "d_over_mfp": d_over_mfp, "phi_deg": phi,
                                     "azimuth_deg": az, "sun_elevation_deg": sun_el,
                                     "de00": ev["de00"], "abs_rel": np.abs(np.nanmean(ev["rel"], -1)),
                                     "mask": haze_mask, "noise": noise, "group": job.group})
    ctx.numbers["evaluation"] = ev_numbers
    ctx.numbers["atlas"] = {"pixels": _pixel_atlas(ctx, atlas_pixels, out_fig), "sweeps": _sweep_atlas(ctx, out_fig),
                            "map": _verdict_map(ctx, atlas_pixels, out_fig)}
    ctx.numbers["contrast"] = target_contrast(ctx, out_fig)


def target_contrast(ctx: Context, out_fig) -> dict:
    """The visibility a pilot sees: each target panel's apparent contrast against the
    background its ray would see without it, ``C = (L - L_bg) / L_bg``, against its
    distance in mean free paths, for the reference (discrete ordinates: background =
    ``I(tau_eye, w)``) and the model (background: the same ray to the ground or the
    horizon), beside Koschmieder's ``C0 exp(-d / lambda)`` (visibility V = 3.912 lambda at
    2 % of a black target's contrast)."""
    from analysis import figures, model

    from . import disort_render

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
        params = params_from_map(e[e["shown"]])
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
                  f"dotted: 2 % contrast and V = 3.912 lambda.", "analysis.figures.contrast")
    return out


def model_koschmieder(rows: list[dict]) -> dict:
    """Koschmieder's law anchored at the nearest panel (per panel row): C0 = C(d1) e^(d1)."""
    out = {}
    for r in dict.fromkeys(x["row"] for x in rows):
        near = min((x for x in rows if x["row"] == r), key=lambda x: x["distance_mfp"])
        out[str(r)] = {"c0": near["reference"] * float(np.exp(near["distance_mfp"])), "visibility_mfp": KOSCHMIEDER}
    return out


def _verdict_map(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Where the paper's method (with the shipped parameters) holds and fails over the two
    axes that matter most, in-haze path length and view elevation: each cell's verdict
    (:func:`analysis.metrics.bin_verdict`) and its debiased median CIEDE2000."""
    from analysis import figures, metrics

    rows = [p for p in pixels if p["method"] == "paper"]
    if not rows:
        return {}
    cat = lambda key, m=None: np.concatenate([(r[key][m] if m else r[key]).ravel() for r in rows])  # noqa: E731
    x, y, e, nz, mask = (cat("d_over_mfp"), cat("phi_deg"), cat("de00"), cat("noise", "de00"),
                         cat("mask").astype(bool))
    rng = np.random.default_rng(ctx.study.seed)
    cells = []
    for i, (x0, x1) in enumerate(zip(ATLAS_D_BINS[:-1], ATLAS_D_BINS[1:])):
        for j, (y0, y1) in enumerate(zip(ATLAS_PHI_BINS[:-1], ATLAS_PHI_BINS[1:])):
            sel = mask & (x >= x0) & (x < x1) & (y >= y0) & (y < y1) & np.isfinite(e)
            if np.count_nonzero(sel) >= 3:
                cells.append({"i": i, "j": j, **metrics.bin_verdict(e[sel], nz[sel], HOLDS_DE00, rng)})
    result = {"x_edges": ATLAS_D_BINS.tolist(), "y_edges": ATLAS_PHI_BINS.tolist(), "cells": cells,
              "threshold": HOLDS_DE00}
    if cells:
        path = figures.verdict_map(out_fig / "glance_map.png", result, "in-haze path length d / lambda",
                                   "view elevation phi [deg]")
        ctx.figures["glance_map"] = (
            path, f"Where the paper's approximation (8) with the shipped parameters holds: colour = median CIEDE2000 "
                  f"of the Weber-Fechner display against the converged reference (noise removed in quadrature), per "
                  f"cell of in-haze path length and view elevation, pixels pooled over the study's scenes; letters: H "
                  f"holds (95 % interval <= {HOLDS_DE00:g}), F fails (interval above), ? undecided; n = pixels.",
            "analysis.figures.verdict_map")
    return result


def recommended(ctx: Context) -> dict:
    """The parameter set to ship (the joint fit on the converged references) with N0 as a
    ratio to the scene white (so it transfers to other lighting), its validity range per
    atlas axis (bins where the paper's method holds, all cases pooled), and the laws that
    set it for another haze. Written to ``results/recommended.json``."""
    from analysis import metrics
    from analysis.jsonio import write_json

    joint = (ctx.numbers.get("calibration") or {}).get("joint") or {}
    if not joint.get("map"):
        return {}
    ev = next((e for e in ctx.numbers.get("evaluation", {}).values() if e["group"] == "scene"), None)
    white = np.asarray(ev["white"], float) if ev else np.full(3, np.nan)
    m = joint["map"]
    rng = np.random.default_rng(ctx.study.seed)
    validity = {}
    for quantity, label, bins, _ in ATLAS_AXES:
        by_case = {}
        for key, b in ctx.numbers["atlas"]["pixels"].get(f"atlas_de00_vs_{quantity}", {}).items():
            case, method = key.split(" | ")
            if method == "paper":
                by_case[case] = [x for x, v in zip(b["x"], b.get("verdict", [])) if v["verdict"] == metrics.HOLDS]
        validity[quantity] = {"axis": label, "holds_at_bin_centres_by_case": by_case}
    prof = ctx.numbers.get("light_profile") or {}
    law = [{"probe": k, "albedo": f["albedo"], "g": f["g"], "delta_over_sigma_tr": f["delta_over_sigma_tr"]}
           for k, f in prof.items()]
    phys = joint.get("physical") or {}
    out = {"method": ctx.study.calibration.get("method", "paper"),
           "params": {"mfp_m": m["mfp"], "delta_per_m": m["delta"], "a": m["a"],
                      "n0_over_white": (np.asarray(m["n0"], float) / white).tolist()},
           "white": white.tolist(),
           "white_definition": "radiance of a white Lambertian surface under the scene's sun and sky above the "
                               "layer, (E_sun sin(elevation) + pi L_sky) / pi",
           "threshold_de00": HOLDS_DE00, "validity": validity,
           "laws": {"lambda_over_inv_sigma_t": float(np.mean(m["mfp"])) / float(np.mean(phys.get("inv_sigma_t", [np.nan]))),
                    "delta_over_sigma_tr_by_probe": law},
           "source": "the joint calibration on the converged references (results/calibration.json)"}
    write_json(paths.results_dir(ctx.out) / "recommended.json", out)
    return out


#: Atlas axes: per-pixel quantity, axis label, bins, log axis.
ATLAS_AXES = (
    ("d_over_mfp", "in-haze path length d / lambda", ATLAS_D_BINS, True),
    ("phi_deg", "view elevation phi [deg]", ATLAS_PHI_BINS, False),
    ("azimuth_deg", "view azimuth from the sun [deg] (0 toward, 90 across, 180 away)", ATLAS_AZ_BINS, False),
    ("sun_elevation_deg", "sun elevation [deg]", ATLAS_SUN_BINS, False),
)


def _pixel_atlas(ctx: Context, pixels: list[dict], out_fig) -> dict:
    """Error against each atlas axis, per case and method, pooled over the study's scenes
    (and the sun-position sweeps), with the references' own noise (one standard error,
    same units) and, for CIEDE2000, each bin's verdict (:func:`analysis.metrics.bin_verdict`
    at threshold HOLDS_DE00)."""
    from analysis import figures, metrics

    def cat(rows, key, metric=None):
        return np.concatenate([(r[key][metric] if metric else r[key]).ravel() for r in rows])

    rng = np.random.default_rng(ctx.study.seed)
    result = {}
    for quantity, xlabel, bins, logx in ATLAS_AXES:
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
                        if metric == "de00":
                            b["verdict"] = [metrics.bin_verdict(y[sel], noise[sel], HOLDS_DE00, rng)
                                            for _, sel in _bin_masks(x, y, mask, bins)]
                        table[f"{case} | {method}"] = b
                        if method == "paper" or case == CASES[0]:
                            series[f"{case} | {method}"] = (b["x"], b["median"], b["p16"], b["p84"])
                if method == "paper":
                    nb = _binned(x, noise, cat(rows, "mask").astype(bool), bins, logx)
                    if nb["x"] and max(nb["median"]) > 0:
                        series["reference noise, 1 s.e. (all cases)"] = (nb["x"], nb["median"], nb["median"],
                                                                         nb["median"])
            name = f"atlas_{metric}_vs_{quantity}"
            if series:
                path = figures.binned_error(out_fig / f"{name}.png", f"{ylabel} against {xlabel}", xlabel, series,
                                            thresholds=(1.0, HOLDS_DE00) if metric == "de00" else (0.05,),
                                            ylabel=ylabel, logx=logx)
                ctx.figures[name] = (path, f"Failure atlas: {ylabel} against {xlabel} (pixels whose path enters the "
                                           f"haze, pooled over the study's scenes on their converged references; "
                                           f"line: median, band: 16-84 %; dashed: 1 and {HOLDS_DE00:g} CIEDE2000 "
                                           f"or 5 % relative error)", "analysis.figures.binned_error")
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
        categories = None
        if not numeric:  # e.g. the density profile: categories at positions 0, 1, ...
            categories = list(dict.fromkeys(str(r["x"]) for r in rows))
            rows = [{**r, "x": categories.index(str(r["x"]))} for r in rows]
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
                                    logx=name == "optical_thickness", categories=categories)
        ctx.figures[f"sweep_{name}"] = (path, f"Sweep {name}: median CIEDE2000 over pixels whose path enters the "
                                              f"haze", "analysis.figures.binned_error")
    return result


# ------------------------------------------------------------------ two-parameter maps


def error_maps(ctx: Context) -> None:
    """Two-parameter maps of the paper's method's error (shipped parameters) on the
    converged references: per cell the bin verdict of its haze pixels' CIEDE2000
    (:func:`analysis.metrics.bin_verdict`) and the debiased median."""
    from analysis import figures, metrics, model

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


# ------------------------------------------------------------------ error against time


def exact_pixels(geom) -> np.ndarray:
    """Pixels whose ray ends on the sky or the ground, where the discrete-ordinates image
    is exact for the plane-parallel slab (target panels carry its panel approximation)."""
    from . import disort_render

    return np.asarray(geom.sky, bool) | (np.nan_to_num(geom.surface_z, nan=np.inf) <= disort_render.GROUND_Z_TOL)


def error_vs_time(ctx: Context) -> None:
    """Like with like: the RMS relative error, against the converged (discrete-ordinates)
    reference, of the path tracer after k passes (bias^2 + variance, measured) and of each
    model, over the same pixels (valid, in the haze, ray ending on sky or ground). The
    crossover render time is stated only inside the measured range."""
    from analysis import figures, metrics, model

    out_fig = paths.report_dir(ctx.out)
    result = {}
    for job in ctx.study.pathtraced_scene_jobs():
        twin = f"disort:{job.id}"
        if job.id not in ctx.geometry or twin not in ctx.renders:
            continue
        layers, meta = ctx.read(job.id)
        truth = np.nanmean(ctx.read(twin)[0][""], -1)
        passes = progressive_passes(ctx, job.id)
        geom = ctx.geometry[job.id]
        seg = model.haze_segment(geom.eye_z, geom.sin_phi, geom.distance, geom.layer_top)
        mask = valid_pixels(layers[""], geom) & exact_pixels(geom) & seg.entered & (truth > 0)
        if passes is None or not mask.any():
            continue
        times = np.cumsum(np.asarray(meta.get("pass_times_s") or [], float))
        csum = np.cumsum(passes.mean(-1), axis=0)
        errs = [float(np.sqrt(np.mean(((csum[k] / (k + 1) - truth) / truth)[mask] ** 2))) for k in range(len(passes))]
        ts = [float(t) for t in times[:len(errs)]]
        sets = parameter_sets(ctx, job.label, model.physical_params(meta["params"]))
        shown = shown_set(sets)
        p = sets[shown]
        models, rows = {}, {}
        for method in model.METHODS:
            t0 = time.perf_counter()
            img = model.radiance(geom, p, method)
            t_eval = time.perf_counter() - t0
            err = float(np.sqrt(np.mean(((img.mean(-1) - truth) / truth)[mask] ** 2)))
            cross = metrics.crossover_measured(np.asarray(ts), np.asarray(errs), err)
            models[method] = (max(t_eval, 1e-6), err, cross)
            rows[method] = {"eval_time_s": t_eval, "rms_rel_error": err, "crossover": cross}
        result[job.label] = {"time_s": ts, "ref_rms_rel_error": errs, "pixels": int(mask.sum()), "params": shown,
                             "models": rows, "truth": "discrete ordinates (pixel-aligned twin)",
                             "slope": metrics.power_law_exponent(np.asarray(ts), np.asarray(errs)) if len(ts) > 1 else None}
        path = figures.error_vs_time(out_fig / f"time_{job.label}.png", f"{job.label}: error against time",
                                     np.asarray(ts), np.asarray(errs), models)
        ctx.figures[f"time_{job.label}"] = (
            path, f"Error against run time, scene {job.label}: RMS relative error against the discrete-ordinates "
                  f"reference over {int(mask.sum())} pixels (in the haze, ray ending on sky or ground) of the path "
                  f"tracer after 1..{len(ts)} passes (bias and noise together) and of each model ({shown} "
                  f"parameters; squares at their evaluation time); diamonds: crossovers inside the measured range.",
            "analysis.figures.error_vs_time")
    ctx.numbers["error_vs_time"] = result


def progressive_passes(ctx: Context, job_id: str):
    """The per-pass images (K, H, W, 3) of a render, or None if the file has none."""
    from .render import load_passes

    return load_passes(ctx.read(job_id)[0])


# ------------------------------------------------------------------ the two references agree

#: The agreement test: chi^2/dof of the per-pixel z-scores, divided by its expectation
#: nu/(nu - 2) for z with a variance estimated from K passes (Student t, nu = K - 1), must
#: lie in this range over at least AGREE_MIN_PIXELS pixels.
AGREE_CHI2_RANGE = (0.8, 1.25)
AGREE_MIN_PIXELS = 256
#: A disagreement whose median z-score lies below this (the typical pixel low, a few far
#: high) is the signature of heavy-tailed path weights, and is named so [1].
HEAVY_TAIL_MEDIAN_Z = -0.3
#: A mean relative difference within this many standard errors of 0 shows no bias [1].
AGREE_BIAS_SE = 3.0


def _regime(params: dict, kind: str) -> dict:
    from plugins.haze_medium import optical_depth

    tau = float(np.mean(optical_depth(0.0, np.inf, 1.0 / np.asarray(params["mfp"], float), 0.0, params["h"],
                                      params["profile"], params["scale_height"], params["edge_width"])))
    az = abs((float(params["sun_azimuth"]) + 180.0) % 360.0 - 180.0)
    return {"tau": tau, "albedo": float(np.mean(params["albedo"])), "g": float(params["g"]),
            "sun_elevation": float(params["sun_elevation"]), "profile": params["profile"],
            "eye": "probe" if kind == "probe" else ("above" if params["eye_z"] > params["h"] else "inside"),
            "view": "toward" if az < 45 else "away" if az > 135 else "across"}


def agreement(ctx: Context) -> None:
    """Per pixel, the path tracer (mean, variance from its passes) against its pixel-aligned
    discrete-ordinates twin, on the pixels where the twin is exact (probe; rays ending on
    sky or ground; valid): chi^2/dof of the z-scores against its expectation, the mean
    relative difference, and on target panels the panel approximation's difference
    against the panel's size in mean free paths."""
    from analysis import figures, metrics
    from analysis import report as R

    from .render import load_passes

    rows, panels = [], []
    for twin in ctx.study.twins():
        src = twin.twin_of
        if ctx.study.job(src).group == "stability":  # too few passes to test: the stability audit compares them
            continue
        if twin.id not in ctx.renders or src not in ctx.renders:
            continue
        layers, meta = ctx.read(src)
        det = np.nanmean(ctx.read(twin.id)[0][""], -1)
        passes = load_passes(layers)
        m = np.nanmean(layers[""], -1)
        var = metrics.channel_mean_variance(layers["var"], passes)
        K = len(passes) if passes is not None else int(meta.get("passes") or 2)
        nu = K - 1
        if src in ctx.geometry:
            geom = ctx.geometry[src]
            ok = valid_pixels(layers[""], geom)
            exact = ok & exact_pixels(geom)
            panel = ok & ~exact
        else:  # the probe: every pixel
            exact, panel = np.isfinite(m), np.zeros(m.shape, bool)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (m - det) / np.sqrt(var)
            rel = (m - det) / det
        sel = exact & np.isfinite(z) & (var > 0)
        n = int(np.count_nonzero(sel))
        expect = nu / (nu - 2) if nu > 2 else float("nan")
        chi2 = float(np.mean(z[sel] ** 2)) / expect if n else float("nan")
        relsel = sel & np.isfinite(rel)
        bias = float(np.mean(rel[relsel])) if relsel.any() else float("nan")
        bias_se = float(np.std(rel[relsel], ddof=1) / np.sqrt(relsel.sum())) if relsel.sum() > 1 else float("nan")
        lo, hi = AGREE_CHI2_RANGE
        no_bias = bool(np.isfinite(bias_se) and abs(bias) <= AGREE_BIAS_SE * bias_se)
        verdict = ("too few passes" if not np.isfinite(chi2) else "too few pixels" if n < AGREE_MIN_PIXELS else
                   "agree" if lo <= chi2 <= hi and no_bias else "DISAGREE")
        median_z = float(np.median(z[sel])) if n else float("nan")
        # median z^2 against its Student-t expectation: insensitive to a few extreme pixels
        robust = float(np.median(z[sel] ** 2) / stats.f.median(1, nu)) if n and nu > 0 else float("nan")
        unbiased = no_bias
        cause = ""
        if verdict == "DISAGREE":
            if ctx.specs.get(src) is not None and ctx.specs[src].targets:
                cause = (f"target panels (albedo {R.fmt(np.mean(meta['params']['target_albedo']))}, black backs: "
                         f"Mitsuba's diffuse BSDF is one-sided) absorb light within the diffusion length 1/sigma_tr of "
                         f"the eye and darken the field around them; the plane-parallel solution has no panels (the "
                         f"control with panels of albedo 1 shows how much of it is their front)")
            elif median_z < HEAVY_TAIL_MEDIAN_Z:
                cause = (f"heavy-tailed path weights: the median pixel lies low (median z = {median_z:.2g}) while a "
                         f"few lie far high, so the per-pass variance misses the rare large contributions; a "
                         f"convergence, not a bias, question (more samples move it toward agreement)")
            elif unbiased and lo <= robust <= hi:
                cause = (f"no bias (mean relative difference {bias:+.2%} ± {bias_se:.2%}) and the typical pixel as "
                         f"expected (median z^2 / its expectation = {robust:.2f}): the excess chi^2 comes from a few "
                         f"pixels whose variance, estimated from {K} passes of heavy-tailed path weights, is too small")
            else:
                cause = "not explained"
        row = {"case": src, "kind": twin.kind, **_regime(meta["params"], twin.kind), "pixels": n, "passes": K,
               "cause": cause,
               "chi2_dof": chi2, "median_z": median_z, "robust_chi2": robust, "frac_z_gt_3": float(np.mean(np.abs(z[sel]) > 3)) if n else float("nan"),
               "mean_rel_diff": bias, "mean_rel_diff_se": bias_se, "verdict": verdict,
               "excluded_box": int(ctx.numbers.get("box_clipped_pixels", {}).get(src, 0))}
        rows.append(row)
        spec = ctx.specs.get(src)
        for t in (spec.targets if spec is not None else []):
            x0, x1, y0, y1 = t["pixels"]
            blk = np.zeros(m.shape, bool)
            blk[y0:y1, x0:x1] = True
            blk &= panel
            if not blk.any():
                continue
            size = float(np.linalg.norm(np.subtract(t["corners"][1], t["corners"][0])))
            mfp = float(np.mean(meta["params"]["mfp"]))
            d = float(np.mean(m[blk] - det[blk]) / np.mean(det[blk]))
            se = float(np.sqrt(np.sum(var[blk])) / blk.sum() / np.mean(det[blk]))
            panels.append({"case": src, "panel": [t["row"], t["column"]], "size_mfp": size / mfp,
                           "distance_mfp": t["distance_mfp"], "rel_diff": d, "rel_diff_se": se})
    ctx.numbers["agreement"] = {"rows": rows, "panels": panels, "chi2_range": list(AGREE_CHI2_RANGE),
                                "min_pixels": AGREE_MIN_PIXELS}
    out_fig = paths.report_dir(ctx.out)
    if rows:
        path = figures.agreement(out_fig / "agreement.png", rows, AGREE_CHI2_RANGE)
        ctx.figures["agreement"] = (path, "Path tracer against discrete ordinates, per case: chi^2/dof of the "
                                          "per-pixel z-scores over the pixels where the discrete-ordinates image is "
                                          "exact, divided by its expectation nu/(nu-2) (grey band: accepted range), "
                                          "and the mean relative difference with its standard error.",
                                    "analysis.figures.agreement")
    if panels:
        path = figures.panel_approximation(out_fig / "panel_approximation.png", panels)
        ctx.figures["panel_approximation"] = (
            path, "The panel approximation: path tracer minus plane-parallel on target-panel pixels (relative to the "
                  "plane-parallel value, error bars one standard error) against the panel's width in mean free "
                  "paths; the plane-parallel value ignores the light the panel itself shadows and reflects.",
            "analysis.figures.panel_approximation")


# ------------------------------------------------------------------ light profile (probe)


def light_profiles(ctx: Context) -> None:
    """N(dz) from every probe render: exponential and linear fits, delta against the
    physics (1/lambda and the diffusion sigma_tr)."""
    from analysis import figures, model
    from analysis.profile import fit_profile, probe_profile

    out_fig = paths.report_dir(ctx.out)
    result, series, fits = {}, {}, {}
    for job in [j for j in ctx.study.jobs if j.kind == "probe" and j.id in ctx.renders and j.group in ("scene", "sweep")]:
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
                                              "included), with each probe's exponential (6, solid) and linear "
                                              "(dashed) fits in its colour",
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
            twin = f"disort:{job.id}"
            agree, checked, consistent = "", False, True
            if twin in ctx.renders:
                det = ctx.read(twin)[0][""]
                m, d = float(np.nanmean(ref)), float(np.nanmean(det))
                agree = f"; discrete ordinates {d:.4g} (image means"
                # target panels darken the field around them (section 1b): no test with panels
                if not ctx.specs[job.id].targets:
                    checked = True
                    se = float(np.sqrt(np.nansum(var)) / var.size)  # s.e. of the image mean (pixels independent)
                    consistent = bool(abs(m - d) <= REF_REL_TOL * abs(d) or (se > 0 and abs(m - d) <= STABILITY_MAX_Z * se))
                    agree += f"; {'consistent' if consistent else 'INCONSISTENT'} within {STABILITY_MAX_Z:g} s.e."
                agree += ")"
            # a render whose noise swamps its mean decides nothing: it does not pass unless its twin confirms it
            ok = finite and consistent and (rel <= STABILITY_MAX_REL_NOISE or checked)
            row.update({"finite": ok, "time_s": meta.get("wall_time_s"),
                        "result": f"mean radiance {float(np.nanmean(ref)):.4g}, relative noise {rel:.2g}"
                                  + ("" if rel <= STABILITY_MAX_REL_NOISE else
                                     f" (above {STABILITY_MAX_REL_NOISE:g}: too noisy to count as a pass)") + agree})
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


#: A stability render whose mean relative noise exceeds this has not been measured: it
#: does not count as a pass, unless its discrete-ordinates twin confirms its mean [1].
STABILITY_MAX_REL_NOISE = 0.5
#: A stability render agrees with its discrete-ordinates twin when their image means
#: differ by at most this many standard errors of the render's mean [1] ...
STABILITY_MAX_Z = 4.0
#: ... or by at most this fraction of the twin's mean (the solver's accuracy) [1].
REF_REL_TOL = 1e-4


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
            # the calibration's own flag, on the physical parameters (not the discrepancy scales)
            bound = [k for k, v in fit["params"].items() if v.get("at_prior_bound") and not k.startswith(("s[", "t["))]
            result = "MAP " + ", ".join(f"{k}={np.round(np.asarray(v, float), 4).tolist()}" for k, v in fit["map"].items())
            if bound:  # a fit that ends on a prior bound has not found an answer: not a pass
                finite = False
                result += f"; on a prior bound: {', '.join(bound)}"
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
    ctx.numbers["slips"] = {"variants": rows, "verdicts": slip_verdicts(rows, ctx.numbers.get("light_profile") or {})}


#: The paper's slips: (name, the variant that fixes it, the printed variant).
SLIPS = (("sign of dz along the ray (section 4)", "paper (physical sign)", "paper, printed sign"),
         ("1/lambda weight of (7)", "exact (with 1/lambda)", "exact, no 1/lambda weight"))


def slip_verdicts(rows: list[dict], profiles: dict) -> list[dict]:
    """A verdict per slip from the numbers: the printed form is 'confirmed' a slip where it
    is worse than the corrected form (median |relative error| over the haze pixels) in
    every scene, 'refuted' where better in every scene, else 'mixed'; the profile shape of
    (5)/(6) from the probes' fits (albedo 1 should give a linear profile)."""
    out = []
    for name, fixed, printed in SLIPS:
        pairs = [(r["rel_median_haze"], q["rel_median_haze"]) for r in rows if r["variant"] == fixed
                 for q in rows if q["variant"] == printed and q["scene"] == r["scene"]]
        pairs = [(a, b) for a, b in pairs if np.isfinite(a) and np.isfinite(b)]
        worse = sum(b > a for a, b in pairs)
        verdict = ("no evidence" if not pairs else "confirmed" if worse == len(pairs) else
                   "refuted" if worse == 0 else "mixed")
        out.append({"slip": name, "verdict": verdict,
                    "evidence": f"the printed form is worse in {worse} of {len(pairs)} scenes"})
    for key, f in profiles.items():
        alb = np.atleast_1d(np.asarray(f["albedo"], float))
        if np.all(alb >= 1.0):
            verdict = {"linear": "confirmed", "exponential": "refuted"}.get(f["better"], "undecided")
            out.append({"slip": f"(5) gives a linear, not exponential, profile at albedo 1 ({key})", "verdict": verdict,
                        "evidence": f"{f['better']} ({f['fit_test']})"})
    return out


# ------------------------------------------------------------------ 6. report


#: The atlas's threshold: a bin holds where its (noise-debiased) median CIEDE2000 is
#: significantly at or below this, fails where significantly above (metrics.bin_verdict).
HOLDS_DE00 = 2.0


def _holds_table(ctx: Context, quantity: str = "d_over_mfp") -> list[list]:
    """'The approximation holds within HOLDS_DE00 where ..., fails where ...', per case and
    method, from the bins' verdicts (95 % bootstrap interval of the debiased median)."""
    from analysis import report as R

    rows = []
    atlas = ctx.numbers.get("atlas", {}).get("pixels", {}).get(f"atlas_de00_vs_{quantity}", {})
    for key, b in atlas.items():
        case, method = key.split(" | ")
        by = {"holds": [], "fails": [], "undecided": []}
        for x, v in zip(b["x"], b.get("verdict", [])):
            by[v["verdict"]].append(x)
        rng = lambda xs: ", ".join(R.fmt(x) for x in xs) if xs else "nowhere"  # noqa: E731
        rows.append([method, case, f"{min(b['median']):.2g}–{max(b['median']):.2g}",
                     f"{min(b['noise_median']):.2g}–{max(b['noise_median']):.2g}", rng(by["holds"]),
                     rng(by["fails"]), rng(by["undecided"])])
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


def _recommended_html(n: dict) -> str:
    from analysis import report as R

    rec = n.get("recommended") or {}
    if not rec:
        return "<p>No joint calibration: no recommended set.</p>"
    p = rec["params"]
    body = R.table(["parameter", "meaning", "unit", "value"], [
        ["lambda", "mean free path of the transmission (2)", "m", float(np.mean(p["mfp_m"]))],
        ["delta", "decay of the light profile (6)", "1/m", p["delta_per_m"]],
        ["a", "Weber-Fechner parameter (9)", "", p["a"]],
        ["N0 / white", "light at the layer top as a ratio to the white (a white Lambertian surface under sun and "
                       "sky)", "", float(np.mean(p["n0_over_white"]))],
    ], left=3)
    body += R.table(["atlas axis", "case", f"bins (centres) where the paper's method stays within "
                                           f"{rec['threshold_de00']:g} CIEDE2000 (holds)"],
                    [[v["axis"], case, ", ".join(R.fmt(x) for x in xs) or "nowhere"]
                     for v in rec["validity"].values() for case, xs in v["holds_at_bin_centres_by_case"].items()],
                    left=3)
    law = rec["laws"]
    lam = float(np.mean(p["mfp_m"]))
    body = (f"<p>For the paper's method (8) with the Weber-Fechner display (9)/(10); the simulator's variant hard-codes "
            f"a = 0.1 and is not what these values were fitted for. Read before use: the fitted lambda is not the "
            f"haze's mean free path (it gives a Koschmieder visibility of 3.912 lambda = {R.fmt(KOSCHMIEDER * lam)} m, "
            f"where the medium's 1/sigma_t gives {R.fmt(KOSCHMIEDER * lam / law['lambda_over_inv_sigma_t'])} m: targets "
            f"fade far too fast, see the contrast figure); the one joint set is a compromise over scenes whose own fits "
            f"differ widely (section 2), and it does worse than the paper's guess in some of them (section 3); a and "
            f"delta enter the display only as their product where the data are perceptual (degenerate pairs are "
            f"listed in section 2).</p>") + body
    body += (f"<p>Measured relations, from this study's medium only (one optical thickness, albedo and g for lambda; "
             f"the probes for delta), not laws: the fitted lambda is {R.fmt(law['lambda_over_inv_sigma_t'])} x the "
             f"physical mean free path 1/sigma_t; the light-profile decay of the probes' exponential fits (which fit "
             f"their profiles only to the residuals in section 7) against diffusion theory's sigma_tr:</p>"
             + R.table(["probe", "albedo", "g", "fitted delta / sigma_tr"],
                       [[x["probe"], str(x["albedo"]), x["g"], x["delta_over_sigma_tr"]]
                        for x in law["delta_over_sigma_tr_by_probe"]], left=2)
             + "<p class=small>Machine-readable in <code>results/recommended.json</code>; "
               f"{R.esc(rec['source'])}.</p>")
    return body


def _calibrations_compared(n: dict) -> str:
    """The fit on the converged references against the fit on the path-traced renders:
    the shipped parameters must not depend on which solver made the truth."""
    from analysis import report as R

    a, b = (n.get("calibration") or {}).get("joint"), (n.get("calibration_pathtraced") or {}).get("joint")
    if not a or not b:
        return ""
    rows = []
    for name, va in (a.get("params") or {}).items():
        vb = (b.get("params") or {}).get(name)
        if not vb or va.get("fixed") or vb.get("fixed") or name.startswith(("s[", "t[")):
            continue
        overlap = va["p2.5"] <= vb["p97.5"] and vb["p2.5"] <= va["p97.5"]
        rows.append([name, va["median"], f"{R.fmt(va['p2.5'])} – {R.fmt(va['p97.5'])}", vb["median"],
                     f"{R.fmt(vb['p2.5'])} – {R.fmt(vb['p97.5'])}", "yes" if overlap else "NO"])
    apart = [r[0] for r in rows if r[-1] == "NO"]
    panels = [r["case"] for r in (n.get("agreement") or {}).get("rows", []) if "panels" in (r.get("cause") or "")]
    why = ""
    if apart:
        why = (f"<p>The fits differ beyond their 95 % intervals in {R.esc(', '.join(apart))}. "
               + (f"A likely cause, not tested by a separate fit: the path-traced references are not the "
                  f"plane-parallel slab where target panels darken the field around them ({R.esc(', '.join(panels))}, "
                  f"section 1b), and the fit absorbs that difference." if panels else "No cause is established.")
               + "</p>")
    return ("<h3>The joint fit on discrete-ordinates references against the joint fit on path-traced renders</h3>"
            + R.table(["parameter", "median (discrete ordinates)", "95 %", "median (path traced)", "95 %",
                       "95 % intervals overlap"], rows, classes=["good" if r[-1] == "yes" else "bad" for r in rows],
                      left=1) + why)


def _cross_text(c: dict) -> str:
    from analysis import report as R

    if c["status"] == "crossed":
        return f"the path tracer is as accurate after {R.fmt(c['time_s'])} s of rendering"
    if c["status"] == "before the first measured point":
        return f"the path tracer is more accurate already at its first pass ({R.fmt(c['time_s'])} s)"
    return c["status"]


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
            for which in PARAMETER_SETS:
                rel = [e["methods"][method][which]["haze"]["rel"]["median"] for e in ev if which in e["methods"][method]]
                de = [e["methods"][method][which]["haze"]["de00"]["median"] for e in ev if which in e["methods"][method]]
                if rel:
                    rows.append([method, which, float(np.nanmedian(rel)), float(np.nanmedian(de))])
        n.setdefault("glance", {})["model_error"] = rows  # the numbers of the table, in numbers.json
        noise_rel = float(np.nanmedian([e["reference_noise"]["rel_std"]["median"] for e in ev]))
        noise_de = float(np.nanmedian([e["reference_noise"]["de00_one_se"]["median"] for e in ev]))
        items.append("Model error over the pixels whose path enters the haze, median over the study's scenes:"
                     + R.table(["method", "parameters", "median |relative error|", "median CIEDE2000"], rows, left=2)
                     + f"References: {R.esc(', '.join(sorted({REFERENCE_NAMES[e['reference']] for e in ev})))}; "
                       f"their own noise on those pixels: median relative standard error {R.fmt(noise_rel)}, "
                       f"CIEDE2000 of one standard error {R.fmt(noise_de)} (0 for the noise-free discrete-ordinates "
                       f"solution; section 3 separates noise from model error pixel by pixel).")
    prof = (n.get("light_profile") or {})
    for key, f in prof.items():
        verdict = {"exponential": "only the exponential (6) fits", "linear": "only the linear profile fits",
                   "both fit": "both the exponential and the linear profile fit",
                   "neither fits": "neither the exponential nor the linear profile fits"}[f["better"]]
        items.append(f"Light profile ({R.esc(key)}, albedo {R.esc(f['albedo'])}): {verdict} ({R.esc(f['fit_test'])}; "
                     f"largest relative residual {R.fmt(f['exp_max_rel_resid'])} exponential, "
                     f"{R.fmt(f['lin_max_rel_resid'])} linear); "
                     f"fitted delta = {R.fmt(f['delta'])} /m = {R.fmt(f['delta_over_sigma_tr'])} sigma_tr = "
                     f"{R.fmt(f['delta_over_inv_mfp'])} / lambda.")
    cross = [(scene, m["crossover"]) for scene, t in (n.get("error_vs_time") or {}).items()
             for name, m in t["models"].items() if name == "paper"]
    if cross:
        items.append("The path tracer against the paper's approximation (RMS relative error against the "
                     "discrete-ordinates reference, section 5): " + "; ".join(
                         f"{R.esc(sc)}: {_cross_text(c)}" for sc, c in cross) + ".")
    agr = (n.get("agreement") or {}).get("rows") or []
    if agr:
        ok = [r for r in agr if r["verdict"] == "agree"]
        items.append(f"Path tracer against discrete ordinates, per pixel: {len(ok)} of {len(agr)} cases agree "
                     f"(chi^2/dof of the z-scores within {n['agreement']['chi2_range'][0]:g}-"
                     f"{n['agreement']['chi2_range'][1]:g} of its expectation over at least "
                     f"{n['agreement']['min_pixels']} pixels); the rest are listed in section 1b with their cause.")
    bad = [r for r in (n.get("stability") or []) if not r.get("finite")]
    items.append(f"Stability audit: {len(n.get('stability') or []) - len(bad)} of {len(n.get('stability') or [])} "
                 f"stiff or extreme cases pass" + (": failed: " + R.esc(", ".join(f"{r['part']} {r['case']}" for r in bad))
                                                   + " (section 6 says why)" if bad else "."))
    return "<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def report(ctx: Context) -> Path:
    from analysis import metrics as M
    from analysis import report as R
    from analysis.jsonio import write_json

    n = ctx.numbers
    out = paths.report_dir(ctx.out)
    sections = []

    sections.append(("glance", "At a glance", _fig(ctx, "glance_map") + _glance(n)
                     + "".join(_fig(ctx, k) for k in ctx.figures if k.startswith("contrast_"))))
    sections.append(("recommended", "Recommended parameters for shaders", _recommended_html(n)))

    # 1. reproducibility
    env_rows = [[k, str(v)] for k, v in n["environment"].items()]
    st = n["study"]
    body = R.table(["item", "value"], env_rows, left=2)
    body += (f"<p>Study <b>{R.esc(st['name'])}</b> ({R.esc(st['source'])}): {R.esc(st['description'])} "
             f"Base seed {st['seed']}; {st['n_renders']} renders taking "
             f"{R.fmt(sum({r['file']: r.get('wall_time_s') or 0 for r in n.get('renders', {}).values()}.values()))} s "
             f"of rendering in all (each distinct render once); "
             f"this run's wall time {R.fmt(n.get('wall_time_s'))} s (work already on disk is reused).</p>")
    rrows = [[jid, r["kind"], REFERENCE_NAMES[r.get("engine", "mitsuba")], r["spp"], r["passes"],
              ", ".join(map(str, (r.get("seeds") or [])[:3])) + " …" if r.get("seeds") else "—",
              r.get("wall_time_s")] for jid, r in n.get("renders", {}).items()]
    body += "<h3>Reference renders</h3>" + R.table(["render", "scene", "engine", "spp/pass", "passes", "seeds",
                                                    "time [s]"], rrows, left=3)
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

    # 1b. the two references
    agr = n.get("agreement") or {}
    body = ("<p>Every plane-parallel scene (no density noise) has a second, noise-free reference: the discrete-"
            "ordinates solution of the same slab (analysis/disort.py), one per channel, evaluated on the path tracer's "
            "own camera rays. Per pixel the path tracer's mean is compared with it through the z-score of its "
            "per-pass variance, on the pixels where the solution is exact (the probe, and rays that end on sky or "
            "ground; target panels carry the panel approximation, measured below; pixels the finite medium box "
            "cuts short are left out and counted).</p>")
    body += _fig(ctx, "agreement")
    body += R.table(["case", "tau", "albedo", "g", "sun [deg]", "eye", "view", "pixels", "passes",
                     "χ²/dof ÷ ν/(ν−2)", "median z² ÷ its expectation", "|z| > 3", "mean rel. diff.", "± s.e.",
                     "box-cut pixels", "verdict"],
                    [[r["case"], r["tau"], r["albedo"], r["g"], r["sun_elevation"], r["eye"], r["view"], r["pixels"],
                      r["passes"], r["chi2_dof"], r["robust_chi2"], r["frac_z_gt_3"], r["mean_rel_diff"],
                      r["mean_rel_diff_se"],
                      r["excluded_box"], r["verdict"]] for r in agr.get("rows", [])],
                    classes=["good" if r["verdict"] == "agree" else "bad" for r in agr.get("rows", [])], left=1)
    causes = [f"<li><b>{R.esc(r['case'])}</b>: {R.esc(r['cause'])}</li>" for r in agr.get("rows", []) if r.get("cause")]
    if causes:
        body += "<p>Why the disagreeing cases disagree:</p><ul>" + "".join(causes) + "</ul>"
    body += _fig(ctx, "panel_approximation")
    sections.append(("references", "1b. The path tracer against the discrete-ordinates solution", body))

    # 2. calibration
    cal = n.get("calibration") or {}
    body = ""
    for key, entry in list((cal.get("scenes") or {}).items()) + ([("joint", cal["joint"])] if cal.get("joint") else []):
        prow, classes = [], []
        for pname, v in (entry.get("params") or {}).items():
            status = ("derived" if pname == "a_delta" else "fixed (not measured)" if v.get("fixed") else
                      "on a prior bound" if v.get("at_prior_bound") else
                      f"degenerate with {', '.join(v['degenerate_with'])}" if v.get("degenerate_with") else "fitted")
            prow.append([pname, v.get("median"), f"{R.fmt(v.get('p16'))} – {R.fmt(v.get('p84'))}",
                         f"{R.fmt(v.get('p2.5'))} – {R.fmt(v.get('p97.5'))}", v.get("map"), R.esc(v.get("note", "")),
                         status])
            classes.append("good" if status in ("fitted", "derived") else "warn")
        conv = entry.get("convergence", {})
        phys = entry.get("physical", {})
        measured = [f"{k} {R.fmt(np.mean(v)) if isinstance(v, list) else R.fmt(v)}" for k, v in phys.items()
                    if k.startswith(("ratio", "sigma_tr", "inv_sigma_t")) and not k.endswith("per_channel")
                    and v is not None]
        unmeasured = [f"{k}: {R.esc(why)}" for k, why in (phys.get("not_measured") or {}).items()]
        degenerate = [f"{d['params'][0]} and {d['params'][1]} (rho = {R.fmt(d['rho'])})"
                      for d in entry.get("degenerate") or []]
        body += (f"<h3>{R.esc(key)}</h3>" + R.table(["parameter", "median", "16–84 %", "2.5–97.5 %", "MAP", "note",
                                                     "status"], prow, classes=classes, left=1)
                 + "<p class=small>Convergence: " + ", ".join(
                     f"{k} {R.fmt(conv.get(k))}" for k in ("converged", "n_steps", "n_tau", "acceptance") if k in conv)
                 + ". Against the physics (fitted parameters only): " + ", ".join(measured) + "."
                 + (" Not measured: " + "; ".join(unmeasured) + "." if unmeasured else "")
                 + (" Degenerate directions (only their combination is measured): " + "; ".join(degenerate) + "."
                    if degenerate else "") + "</p>")
        cp = paths.results_dir(ctx.out) / "calibration" / f"corner_{key}.png"
        if cp.exists():
            body += R.figure(cp, f"Posterior of the {key} calibration", "analysis.calibrate.corner_plot", width="55%")
    body += _calibrations_compared(n)
    sections.append(("calibration", "2. Calibrated parameters against their physical counterparts", body or "<p>No calibration.</p>"))

    # 3. side by side
    body = ("<p>Parameter sets: <b>physical</b> = the paper's guess (lambda = 1/sigma_t, delta = 1/lambda, "
            "a = 0.1, N0 = a white Lambertian surface under the sun and sky above the layer); <b>physics</b> = what "
            "physics alone predicts (lambda = 1/sigma_t, delta = diffusion theory's sigma_tr, N0 = the discrete-"
            "ordinates mean radiance at the layer top, a = 0.1); <b>calibrated</b> = this scene's own fit; "
            "<b>joint</b> = the joint fit over the study's scenes (one set for the whole layer, what a shader would "
            "use). Figures show the joint set where it exists. Compared images: the linear radiance (relative error) "
            "and the model's Weber-Fechner display against the perceived lightness of the reference (CIEDE2000), "
            "both in one perceptual frame per scene: the white is a white Lambertian surface under the scene's sun "
            "and sky above the layer, fixed by the scene, never by a fit. Each scene states its reference. Error "
            f"shares: a pixel's error is the model's where it exceeds {M.Z_SIGNIFICANT:g} standard errors of the reference (a "
            "noise-free reference counts as accurate to 1e-4 relative); 'undecided' pixels had references too noisy "
            "to tell.</p>")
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
    body += "".join(_fig(ctx, k) for k in ctx.figures if k.startswith("map_"))
    for quantity, label, *_ in ATLAS_AXES:
        body += (f"<h3>Where the approximation holds and fails, by {R.esc(label)} (bin centres)</h3>"
                 + R.table(["method", "case", "median ΔE00 range", "reference noise ΔE00 (1 s.e.)", "holds",
                            "fails", "undecided"], _holds_table(ctx, quantity), left=7))
    body += (f"<p class=small>A bin holds where the whole {100 * (1 - M.BIN_ALPHA):g} % bootstrap interval (pixels resampled "
             f"{M.BIN_BOOTSTRAP} times, seeded by the study's seed) of its median CIEDE2000, "
             f"with the references' own noise removed in quadrature, lies at or below {HOLDS_DE00:g}; it fails where "
             f"the interval lies above; else it is undecided. References: "
             + R.esc(", ".join(sorted({REFERENCE_NAMES[e["reference"]] for e in n.get("evaluation", {}).values()})))
             + " (the discrete-ordinates ones are noise-free).</p>")
    sections.append(("atlas", "4. Failure atlas", body))

    # 5. error vs time
    body = ("<p>Like with like: the RMS relative error against the converged discrete-ordinates reference, over the "
            "same pixels, of the path tracer after k passes (its bias and its noise together, measured) and of each "
            "model. A crossover is stated only inside the measured range of render times.</p>")
    trows = []
    for scene, t in n.get("error_vs_time", {}).items():
        body += _fig(ctx, f"time_{scene}")
        for method, m in t["models"].items():
            trows.append([scene, method, t["params"], m["eval_time_s"], m["rms_rel_error"],
                          t["ref_rms_rel_error"][0], t["ref_rms_rel_error"][-1], _cross_text(m["crossover"])])
    body += R.table(["scene", "method", "parameters", "model time [s]", "model RMS rel. error",
                     "path tracer, first pass", "path tracer, all passes", "path tracer vs model"], trows, left=3)
    sections.append(("time", "5. Error against run time", body))

    # 6. stability
    srows = [[r["part"], r["case"], "yes" if r.get("finite") else "NO", r.get("time_s"), R.esc(r.get("result", "")),
              R.esc(r.get("handling", ""))] for r in n.get("stability", [])]
    sections.append(("stability", "6. Numerical stability on stiff and extreme cases",
                     R.table(["part", "case", "passes", "time [s]", "result", "what the code does"], srows, left=6,
                             classes=["good" if r.get("finite") else "bad" for r in n.get("stability", [])])))

    # 7. slips
    sl = n.get("slips", {})
    body = R.table(["scene", "variant", "median |rel| looking up", "median |rel| looking down", "median |rel| in haze"],
                   [[r["scene"], r["variant"], r["rel_median_up"], r["rel_median_down"], r["rel_median_haze"]]
                    for r in sl.get("variants", [])], left=2)
    body = R.table(["slip", "verdict", "evidence"], [[v["slip"], v["verdict"], v["evidence"]]
                                                     for v in sl.get("verdicts", [])], left=3) + body
    prof = n.get("light_profile", {})
    body += _fig(ctx, "light_profile") + R.table(
        ["probe", "albedo", "g", "delta [1/m]", "1/lambda", "sigma_tr", "delta·lambda", "delta/sigma_tr",
         "largest rel. residual, exp", "largest rel. residual, linear", "χ²/dof exp", "χ²/dof linear", "verdict"],
        [[k, str(v["albedo"]), v["g"], v["delta"], v["inv_mfp"], v["sigma_tr"], v["delta_over_inv_mfp"],
          v["delta_over_sigma_tr"], v["exp_max_rel_resid"], v["lin_max_rel_resid"],
          v["exp_chi2_dof"] if "noise-free" not in v["fit_test"] else None,
          v["lin_chi2_dof"] if "noise-free" not in v["fit_test"] else None, v["better"]] for k, v in prof.items()], left=1)
    body += ("<p class=small>A profile shape fits where " + R.esc(next(iter(prof.values()))["fit_test"]) + "; "
             "χ²/dof only for noisy (path-traced) profiles.</p>" if prof else "")
    sections.append(("slips", "7. The paper's slips: confirmed or refuted", body))

    write_json(out / "numbers.json", n)
    _write_csv(out / "stability.csv", ["part", "case", "finite", "time_s", "result"],
               [[r["part"], r["case"], r.get("finite"), r.get("time_s"), r.get("result")] for r in n.get("stability", [])])
    _write_csv(out / "errors.csv", ["render", "method", "params", "median_abs_rel", "median_de00", "model_error_share"],
               [[jid, m, w, s["haze"]["rel"]["median"], s["haze"]["de00"]["median"], s["haze"]["attribution"]["model error"]]
                for jid, e in n.get("evaluation", {}).items() for m, r in e["methods"].items() for w, s in r.items()])
    return R.write(out / "index.html", f"hazestudy: Renk (2011) haze model against path-traced and discrete-"
                                       f"ordinates ground truth ({ctx.study.name} study)", sections, n)
