"""Stage 5a: model images against the references, one perceptual frame per scene, and the
per-scene summaries and side-by-side figures."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from analysis import figures, metrics, model, perception
from analysis.exr import read_exr
from analysis.calibration.settings import CAL_SHIPPED_SET
from analysis.model import HazeParams

from hazestudy.infra import paths
from hazestudy.engines.renderfile import load_passes
from .atlas import atlas_overall, pixel_atlas, sweep_atlas, verdict_map
from .context import Context
from .contrast import target_contrast
from .parameters import (
    PARAMETER_SETS,
    REFERENCE_NAMES,
    method_sets,
    parameter_sets,
    physics_params,
    sets_used,
    shown_for,
    shown_set,
)
from .pixels import pixel_cases, scattering_angle, valid_pixels, view_azimuth


def reference_noise(ref, var, white, passes=None) -> dict:
    """The reference's own uncertainty in the units of the error maps (per pixel): the
    relative standard error of the channel mean (channels correlated: see
    :func:`analysis.metrics.channel_mean_variance`), its variance, and the CIEDE2000 of a
    one-standard-error change of the pixel (the noise floor below which no model
    difference can be seen in these references; 0 for a noise-free reference)."""
    lum_var = metrics.channel_mean_variance(var, passes)
    rel = metrics.relative_std(np.nanmean(ref, -1), lum_var)
    de = perception.delta_e_2000(perception.reference_lab(ref + np.sqrt(np.maximum(var, 0)), white),
                                 perception.reference_lab(ref, white))
    return {"abs_rel": rel, "de00": de, "lum_var": lum_var}


def converged_references(ctx: Context) -> dict:
    """``{scene job id: EXR path}`` of the 3-D references near the panels that the
    panel-reference stage made (:mod:`hazestudy.stages.panel_reference`): those scenes are
    scored against them instead of their plane-parallel reference, which misses the light the
    panels shadow and reflect around them. A sweep value that renders the scene's own image
    keeps the plane-parallel reference, as the rest of its sweep (one reference along a
    sweep), and the atlas counts the image once, as the scene's (its identity is the
    discrete-ordinates file both jobs render)."""
    rows = (ctx.numbers.get("panel_reference") or {}).get("rows") or []
    return {f"scene/{r['scene']}": Path(ctx.out) / r["file"] for r in rows}


def evaluate_image(ref, lum_var, geom, params, white, method: str) -> dict:
    """Model image and its error maps against one reference, in one perceptual frame and
    one display model (docs/PHYSICS.md 3.6).

    ``white`` (3,) is the scene's white, a white Lambertian surface under its sun and sky
    above the layer (:func:`analysis.model.physical_params`), fixed by the scene and never
    by a fit parameter. ``de00`` is the CIEDE2000 of what the display shows against the
    reference, both as CIELAB relative to ``white``: for the paper's methods the radiance
    their Weber-Fechner display shows (:func:`analysis.model.display`: the haze colour (9)
    shown as the stray radiance it stands for, the transmitted direct term as a radiance),
    for a corrected method its image. ``de00_linear`` compares the model's linear radiance
    in the same frame; the two differ only where the factor (9) is clamped (``floor``,
    the pixels whose shown stray light sits at the clamp's floor ``N0 e^((clamp-1)/a)``).
    ``lum_var`` is the variance of the reference's channel mean (the z-scores)."""
    corrected = method in model.CORRECTED_METHODS
    t0 = time.perf_counter()
    img = model.radiance(geom, params, method)
    disp = img if corrected else model.display(geom, params, method)
    eval_s = time.perf_counter() - t0
    rel = metrics.relative_error(img, ref)
    labels = metrics.attribute(np.nanmean(img, -1), np.nanmean(ref, -1), lum_var)
    de00_lin = perception.delta_e_2000(perception.reference_lab(img, white), perception.reference_lab(ref, white))
    de00 = de00_lin if corrected else perception.delta_e_map(ref, disp, white)
    floor = np.any(np.abs(disp - img) > 1e-9 * np.maximum(np.abs(img), np.max(np.abs(white))), axis=-1)
    return {"image": img, "display": disp, "rel": rel, "labels": labels, "de00": de00, "de00_linear": de00_lin,
            "floor": floor, "eval_s": eval_s}


def summaries(ev: dict, mask) -> dict:
    with warnings.catch_warnings():  # pixels whose reference is 0 have no relative error: NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        rel = np.nanmean(ev["rel"], -1)
    return {
        "rel": metrics.robust_summary(rel, mask),
        "de00": metrics.robust_summary(ev["de00"], mask),
        "de00_linear": metrics.robust_summary(ev["de00_linear"], mask),
        "display_floor_fraction": float(np.mean(ev["floor"][mask])) if np.any(mask) else None,
        "attribution": metrics.fractions(ev["labels"], mask),
        "eval_time_s": ev["eval_s"],
    }


#: Sweeps that change the scene's light: beside the sets applied in the scene's light they
#: record the joint set with its N0 as an absolute radiance (``joint_absolute_n0``).
LIGHT_SWEEP_PARAMS = ("sun_elevation",)


#: Sweeps whose renders join the pixel atlas (they vary geometry, not the haze).
ATLAS_SWEEP_PARAMS = ("sun_azimuth", "sun_elevation")


def evaluation(ctx: Context) -> None:
    out_fig = paths.report_dir(ctx.out)
    ev_numbers, atlas_pixels = {}, []
    converged = converged_references(ctx)
    for job in [j for j in ctx.study.jobs if j.id in ctx.geometry and j.group in ("scene", "sweep")]:
        engine = "perturbation" if job.id in converged else job.engine
        (layers, meta) = read_exr(converged[job.id]) if job.id in converged else ctx.read(job.id)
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
        # every set as a user applies it in this scene (N0 follows the scene's light:
        # parameters.SET_RULES); the record names the parameters actually used
        entry = {"kind": job.kind, "group": job.group, "label": job.label, "calibration_key": base_key,
                 "sweep": job.sweep if job.group == "sweep" else None,
                 "sweep_value": job.value if job.group == "sweep" else None,
                 "reference": engine, "white": white.tolist(),
                 **{w: sets[w].as_dict() if w in sets else None for w in PARAMETER_SETS}, "shown": shown,
                 "parameters_used": sets_used(sets, white), "methods": {}}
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
        for method in model.ALL_METHODS:
            entry["methods"][method] = {}
            for which, p in method_sets(method, sets, meta["params"]).items():
                ev = evaluate_image(ref, noise["lum_var"], geom, p, white, method)
                entry["methods"][method][which] = {"all": summaries(ev, valid), "haze": summaries(ev, haze_mask)}
                if which == shown_for(method, shown):
                    images[method] = ev
        joint = ((ctx.numbers.get("calibration") or {}).get("joint") or {}).get(CAL_SHIPPED_SET)
        if joint and job.group == "sweep" and ctx.study.sweeps[job.sweep]["param"] in LIGHT_SWEEP_PARAMS:
            # the old evaluation beside it: the joint fit's N0 as an absolute radiance, as if
            # the scene's light were the fitted scenes' (how much of the error was that)
            p_abs = HazeParams.from_dict(joint)
            ev = evaluate_image(ref, noise["lum_var"], geom, p_abs, white, "paper")
            entry["joint_absolute_n0"] = {"params": p_abs.as_dict(), "haze": summaries(ev, haze_mask),
                                          "note": "the paper's method with the joint fit's N0 as an absolute "
                                                  "radiance (not scaled to this scene's white): the artefact "
                                                  "the evaluation no longer makes, for comparison"}
        ev_numbers[job.id] = entry
        if job.group == "scene":
            undecided = np.asarray(images["paper"]["labels"] == "reference too noisy")
            path = figures.side_by_side(
                out_fig / f"scene_{job.label}.png",
                f"{job.label}: {REFERENCE_NAMES[engine]} reference vs model ({shown} parameters; corrected: physics)",
                ref, {m: images[m]["image"] for m in images}, {m: images[m]["rel"] for m in images},
                {m: images[m]["de00"] for m in images}, undecided, excluded=~valid)
            ctx.figures[f"scene_{job.label}"] = (
                path, f"Scene {job.label} against its {REFERENCE_NAMES[engine]} reference. Row 1: images with one "
                      f"common exposure (Reinhard tone map x/(1+x) of radiance / its 90th percentile, sRGB); row 2: "
                      f"signed relative error of the linear radiance (blue: model too dark); row 3: CIEDE2000 of what "
                      f"the display shows (the paper's methods: their Weber-Fechner display, the haze colour (9) "
                      f"shown as the stray radiance it stands for; a corrected method: its radiance) against the "
                      f"reference, both as CIELAB relative to the scene white, on one logarithmic colour scale for "
                      f"every method (cyan line on the colour bar: 1, just noticeable). Grey crosses: pixels left "
                      f"out (edges, finite box).",
                "analysis.figures.side_by_side")
        if job.group == "scene" or (job.sweep and ctx.study.sweeps[job.sweep]["param"] in ATLAS_SWEEP_PARAMS):
            cases = pixel_cases(geom)
            phi = np.degrees(np.arcsin(np.clip(geom.sin_phi, -1, 1)))
            az = view_azimuth(ctx.specs[job.id], geom)
            sun_el = np.full(phi.shape, float(meta["params"]["sun_elevation"]))
            scatter = scattering_angle(ctx.specs[job.id], geom)
            # the image is its render file (named by the digest of everything that makes it),
            # so two jobs that render the same image count once in the atlas
            image = Path(ctx.renders[job.id]).name
            source = f"scene {job.label}" if job.group == "scene" else f"sweep {job.sweep}"
            for m, ev in images.items():
                atlas_pixels.append({"method": m, "case": cases, "d_over_mfp": d_over_mfp, "phi_deg": phi,
                                     "azimuth_deg": az, "scatter_deg": scatter, "sun_elevation_deg": sun_el,
                                     "de00": ev["de00"], "abs_rel": np.abs(np.nanmean(ev["rel"], -1)),
                                     "mask": haze_mask, "noise": noise, "group": job.group, "job": job.id,
                                     "image": image, "source": source})
    ctx.numbers["evaluation"] = ev_numbers
    ctx.numbers["atlas"] = {"pixels": pixel_atlas(ctx, atlas_pixels, out_fig), "sweeps": sweep_atlas(ctx, out_fig),
                            "map": verdict_map(ctx, atlas_pixels, out_fig), "overall": atlas_overall(atlas_pixels)}
    ctx.numbers["contrast"] = target_contrast(ctx, out_fig)
