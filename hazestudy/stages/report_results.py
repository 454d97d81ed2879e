"""Report sections on the model's verdicts: side by side, the failure atlas, error against
run time, stability and the paper's slips (each ``(anchor, title, html)``)."""

from __future__ import annotations

import numpy as np

from analysis import constants as C, metrics as M, model, perception, report as R

from .atlas import ATLAS_AXES, HOLDS_DE00
from .context import Context
from .parameters import REFERENCE_NAMES
from .report_sections import bin_rows, cross_text, holds_table
from .report_util import figure_html


def side_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 3: side by side."""
    body = ("<p>Parameter sets: <b>physical</b> = the paper's guess (lambda = 1/sigma_t, delta = 1/lambda, "
            f"a = {C.SIMULATOR_A:g}, N0 = a white Lambertian surface under the sun and sky above the layer); <b>physics</b> = what "
            "physics alone predicts (lambda = 1/sigma_t, delta = diffusion theory's sigma_tr, N0 = the discrete-"
            f"ordinates mean radiance at the layer top, a = {C.SIMULATOR_A:g}); <b>calibrated</b> = this scene's own fit; "
            "<b>joint</b> = the joint fit over the study's scenes (one set for the whole layer, what a shader would "
            "use). Every set is applied as a user would apply it in each scene: N0 is light and follows the "
            "scene's white W per channel (the fits' N0 as their ratio to the white they were fitted under, times "
            "this scene's W; the physics set's N0 is the scene's own discrete-ordinates value); lambda, delta and a "
            "are used as they are. <code>numbers.json</code> records per case (<code>evaluation</code>, "
            "<code>maps</code>) the parameters used and the white. Figures show the joint set where it exists. "
            "Compared images: the linear radiance (relative error) and what the display shows against the "
            "reference (CIEDE2000, 'ΔE00'), both as CIELAB in one perceptual frame per scene: the white is a white "
            "Lambertian surface under the scene's sun and sky above the layer, fixed by the scene, never by a fit; "
            "'ΔE00 lin.' compares the model's linear radiance in the same frame. Each scene states its reference. Error "
            f"shares: a pixel's error is the model's where it exceeds {M.Z_SIGNIFICANT:g} standard errors of the reference (a "
            "noise-free reference counts as accurate to 1e-4 relative); 'undecided' pixels had references too noisy "
            "to tell.</p>") + display_model_html(n) + low_sun_html(ctx, n)
    for jid, e in n.get("evaluation", {}).items():
        if e["group"] != "scene":
            continue
        srows = []
        for method, r in e["methods"].items():
            for which, s in r.items():
                h = s["haze"]
                srows.append([method, which, h["rel"]["median"], h["rel"]["p90"], h["de00"]["median"], h["de00"]["p90"],
                              h["de00_linear"]["median"], h["de00_linear"]["p90"],
                              h["attribution"]["model error"], h["attribution"]["reference too noisy"]])
        body += figure_html(ctx, f"scene_{e['label']}") + R.table(
            ["method", "parameters", "median |rel|", "p90 |rel|", "median ΔE00", "p90 ΔE00", "median ΔE00 lin.",
             "p90 ΔE00 lin.", "model-error share", "undecided share"], srows, left=2)
        body += own_fit_worse_html(n, jid, e)
    return ("side", "3. Reference and model side by side", body)


def own_fit_worse_html(n: dict, jid: str, e: dict) -> str:
    """A warning where a scene's own calibration scores worse on that scene than a set not
    fitted to it (the paper's method): its fit did not reach the likelihood's maximum, for
    example with parameters the identifiability rule held fixed (section 2)."""
    paper = e["methods"].get("paper") or {}
    if "calibrated" not in paper:
        return ""
    own = paper["calibrated"]["haze"]["de00"]["median"]
    better = {w: s["haze"]["de00"]["median"] for w, s in paper.items() if w != "calibrated"
              and s["haze"]["de00"]["median"] < own}
    if not better:
        return ""
    fit = ((n.get("calibration") or {}).get("scenes") or {}).get(e["label"]) or {}
    held = [k for k, v in (fit.get("params") or {}).items() if v.get("fixed") and not k.startswith(("s[", "t[", "a"))]
    return (f"<p class=bad>{R.esc(e['label'])}: its own calibration scores median CIEDE2000 {R.fmt(own)} on this "
            f"scene, worse than " + ", ".join(f"the {R.esc(w)} set ({R.fmt(v)})" for w, v in better.items())
            + ": that fit is not the best the paper's method can do here"
            + (f" (it held {R.esc(', '.join(held))} at their reference values for lack of information, section 2)"
               if held else "")
            + "; do not read it as this scene's parameters.</p>")


def display_model_html(n: dict) -> str:
    """The one display model in words, with what it measured: where the display and the
    linear radiance differ (the clamp's floor), and what a is then."""
    rows = [(e["label"], m, w, s["haze"]) for e in n.get("evaluation", {}).values() if e["group"] == "scene"
            for m, r in e["methods"].items() if m in model.METHODS for w, s in r.items()]
    gap = max(rows, key=lambda r: abs(r[3]["de00"]["median"] - r[3]["de00_linear"]["median"]), default=None)
    floor = max(rows, key=lambda r: r[3].get("display_floor_fraction") or 0.0, default=None)
    joint = ((n.get("recommended") or {}).get("params") or {}).get("n0_over_white")
    y = float(np.mean(joint)) if joint else 1.0
    text = ("<p><b>One display model</b> (docs/PHYSICS.md 3.6). The paper's display value (9), "
            "N0 (1 + a ln(N_stray/N0)), encodes the lightness of the stray light on a Weber-Fechner (logarithmic) "
            "scale anchored at the light at the layer top; the transmitted direct term T x direct is a radiance. "
            "The display shows the stray radiance that value stands for on the same scale, N0 exp((factor - 1)/a), "
            "and the viewer perceives the pixel as CIELAB of that radiance relative to the scene white, as for the "
            "reference and the corrected methods. A method whose pixels equal the reference's radiance therefore "
            "scores 0, and a cancels wherever the factor (9) is not clamped: it acts only through the floor "
            "N0 e^((clamp - 1)/a) of the shown stray light (clamp 0 for exact and paper, "
            f"{C.SIMULATOR_WF_CLAMP:g} for the simulator). So ΔE00 and ΔE00 lin. coincide by the definition of "
            "this display model, except at the floor, and that a cancels follows from the definition, not from a "
            "measurement: read back on the scale it was written on, (9) leaves a no role that an image could pin. "
            "A shader that shows the factor (9) itself as a colour shows another image, which the study does not "
            "score.")
    if gap is not None:
        g = gap[3]
        text += (f" Measured: the largest gap between the medians of ΔE00 and ΔE00 lin. over the scenes' haze pixels "
                 f"is {R.fmt(abs(g['de00']['median'] - g['de00_linear']['median']))} ({R.esc(gap[1])}, "
                 f"{R.esc(gap[2])} parameters, {R.esc(gap[0])})")
        if floor is not None and floor[3].get("display_floor_fraction"):
            text += (f"; the most haze pixels at the floor: {R.fmt(100 * floor[3]['display_floor_fraction'])} % "
                     f"({R.esc(floor[1])}, {R.esc(floor[2])}, {R.esc(floor[0])})")
        else:
            text += "; no haze pixel of any scene reaches the floor"
        text += "."
    text += (" No image pins a, since a cancels wherever the radiances agree: a is a display preference, not a "
             f"property of the haze, and the calibration holds it at the simulator's a = {C.SIMULATOR_A:g} instead "
             "of fitting it. (Read instead as CIE lightness, L* = 100 x the value, the haze colour would make a "
             "fitted a follow CIELAB's own logarithmic slope, "
             f"{R.fmt(float(perception.cielab_log_slope(y)))} at the shipped N0 / W = {R.fmt(y)}: a property of "
             "CIELAB, again not of the haze.)</p>")
    return text


def low_sun_html(ctx: Context, n: dict) -> str:
    """The sun-elevation sweep with every set applied in each scene's light: how much of the
    low-sun failure is the paper's own once the N0 artefact is gone."""
    sweeps = [k for k, sw in ctx.study.sweeps.items() if sw.get("param") == "sun_elevation"]
    ev = [e for e in n.get("evaluation", {}).values() if e.get("sweep") in sweeps]
    if not ev:
        return ""
    ev.sort(key=lambda e: float(e["sweep_value"]))
    sets = [w for w in ("joint", "physics", "physical") if all(w in e["methods"]["paper"] for e in ev)]
    corrected = [m for m in model.CORRECTED_METHODS if all(m in e["methods"] for e in ev)]

    def de(e, w, key="de00", m="paper"):
        return e["methods"][m][w]["haze"][key]["median"]

    def ratio(e, w):
        return float(np.mean(e["parameters_used"][w]["n0_over_white"]))

    def corr(e, m):
        return next(iter(e["methods"][m].values()))["haze"]["de00"]["median"]

    head = ["sun elevation [deg]", "white W (mean)"]
    for w in sets:
        head += [f"paper ({w}): N0 / W", f"ΔE00 ({w})", f"ΔE00 lin. ({w})"]
    head += [f"ΔE00 {m} (physics)" for m in corrected]
    rows = [[e["sweep_value"], float(np.mean(e["white"]))]
            + [x for w in sets for x in (ratio(e, w), de(e, w), de(e, w, "de00_linear"))]
            + [corr(e, m) for m in corrected] for e in ev]
    lo, hi = ev[0], ev[-1]
    text = (f"<p><b>Low sun, with every set applied in the scene's light</b> (sweep "
            f"{R.esc(', '.join(sweeps))}, base scene {R.esc(ctx.study.sweeps[sweeps[0]]['base'])}; medians over the "
            "haze pixels). ")
    if "joint" in sets and "physics" in sets:
        best = min(ev, key=lambda e: de(e, "joint"))
        text += (f"The shipped (joint) set, its N0 now the same fraction {R.fmt(ratio(lo, 'joint'))} of each "
                 f"scene's white, scores {R.fmt(de(lo, 'joint'))} at {R.fmt(lo['sweep_value'])} deg and "
                 f"{R.fmt(de(hi, 'joint'))} at {R.fmt(hi['sweep_value'])} deg (best {R.fmt(de(best, 'joint'))} at "
                 f"{R.fmt(best['sweep_value'])} deg); the physics set scores {R.fmt(de(lo, 'physics'))} at "
                 f"{R.fmt(lo['sweep_value'])} deg and {R.fmt(de(hi, 'physics'))} at {R.fmt(hi['sweep_value'])} deg. ")
        old = (lo.get("joint_absolute_n0") or {}).get("haze")
        if old:
            o = old["de00"]["median"]
            text += (f"Evaluated as before, with the joint fit's N0 as an absolute radiance in every scene, the same "
                     f"display model gives {R.fmt(o)} at {R.fmt(lo['sweep_value'])} deg: ")
            text += (f"{R.fmt(o - de(lo, 'joint'))} of it was that artefact. " if o > de(lo, "joint") else
                     "the artefact did not raise it there. ")
        verdict = de(lo, "joint") > HOLDS_DE00
        text += ((f"What is left at {R.fmt(lo['sweep_value'])} deg ({R.fmt(de(lo, 'joint'))}, above the atlas's "
                  f"threshold {HOLDS_DE00:g}) is the paper's model with the shipped set, its N0 already in the scene's light: "
                  f"not the light it was given. ") if verdict
                 else (f"At {R.fmt(lo['sweep_value'])} deg the shipped set stays within the atlas's threshold "
                       f"{HOLDS_DE00:g}: the low-sun failure was the artefact. "))
        text += (f"The physics set's N0 (the discrete-ordinates mean radiance "
                 f"at the top, the direct sun's share included) is {R.fmt(ratio(lo, 'physics'))} W at "
                 f"{R.fmt(lo['sweep_value'])} deg against {R.fmt(ratio(hi, 'physics'))} W at "
                 f"{R.fmt(hi['sweep_value'])} deg")
        if ratio(lo, "physics") > ratio(hi, "physics"):
            text += (" (the mean radiance counts the low sun's direct beam, E/(4 pi), as light from every direction, "
                     "while the white, the light on a horizontal surface, falls with sin(elevation): the physics "
                     "set's N0 is too bright at low sun by its own definition)")
        if corrected:
            text += (", while the corrected methods, which carry the sun's direction, score "
                     + ", ".join(f"{R.fmt(corr(lo, m))} ({R.esc(m)})" for m in corrected)
                     + f" at {R.fmt(lo['sweep_value'])} deg")
        text += ".</p>"
    else:
        text += "</p>"
    return text + R.table(head, rows, left=0)


def atlas_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 4: atlas."""
    imgs = ((n.get("atlas") or {}).get("pixels") or {}).get("images") or {}
    body = ""
    if imgs:
        dup = imgs.get("duplicates_dropped") or {}
        body += (f"<p>The atlas's pixels come from {imgs['count']} distinct images (renders; two jobs that render "
                 f"the same image, detected by the digest that names the render file, count once"
                 + ("; dropped as repeats: " + R.esc(", ".join(f"{', '.join(js)} (= {imgs['jobs_by_image'][im][0]})"
                                                               for im, js in dup.items())) if dup else "")
                 + f") from {len(imgs['sources'])} sources ({R.esc(', '.join(imgs['sources']))}). Pooled figures and "
                 "tables weight every source equally and every image equally within its source, so the sun sweeps "
                 f"of one scene weigh as one source. Decision: {R.esc(imgs['rule']['text'])}.</p>")
    body += "".join(figure_html(ctx, k) for k in ctx.figures if k.startswith("atlas_"))
    body += "".join(figure_html(ctx, k) for k in ctx.figures if k.startswith("sweep_"))
    body += "".join(figure_html(ctx, k) for k in ctx.figures if k.startswith("map_"))
    notes, cover = imgs.get("axis_notes") or {}, imgs.get("coverage") or {}
    for quantity, label, *_ in ATLAS_AXES:
        body += f"<h3>Where the approximation holds and fails, by {R.esc(label)}</h3>"
        if quantity in notes:
            body += (f"<p class=small>This axis varies {R.esc(notes[quantity])}. Range per source: "
                     + R.esc("; ".join(f"{src} {lo:.3g}–{hi:.3g}" for src, (lo, hi) in cover.get(quantity, {}).items()))
                     + ".</p>")
        body += R.table(["method", "case", "images per bin", "median ΔE00", "p90 ΔE00", "p95 ΔE00",
                         "reference noise ΔE00 (1 s.e.)", "holds", "fails", "undecided"],
                        holds_table(ctx, quantity), left=10)
        body += "<p class=small>The paper's method, all cases, per bin:</p>" + R.table(
            ["bin", "images", "pixels", "median ΔE00", "p90 ΔE00", "p95 ΔE00",
             f"images' own p{M.DECIDE_PERCENTILE:g}", "verdict", "why"], bin_rows(ctx, quantity), left=1)
    body += (f"<p class=small>Bins are decided on the {M.DECIDE_PERCENTILE:g}th percentile, per image: a bin's "
             f"pixels come from a handful of designed images, not a sample of scenes, so no pixel bootstrap; "
             f"{HOLDS_DE00:g} is the threshold. Medians, p90 and p95 are weighted as above. References: "
             + R.esc(", ".join(sorted({REFERENCE_NAMES[e["reference"]] for e in n.get("evaluation", {}).values()})))
             + " (the discrete-ordinates ones are noise-free).</p>")
    return ("atlas", "4. Failure atlas", body)


def time_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 5: error vs time."""
    body = ("<p>Like with like: the RMS relative error against the converged discrete-ordinates reference, over the "
            "same pixels, of the path tracer after k passes (its bias and its noise together, measured) and of each "
            "model. A crossover is stated only inside the measured range of render times.</p>")
    trows = []
    for scene, t in n.get("error_vs_time", {}).items():
        body += figure_html(ctx, f"time_{scene}")
        for method, m in t["models"].items():
            trows.append([scene, method, "physics" if method in model.CORRECTED_METHODS else t["params"],
                          m["eval_time_s"], m["rms_rel_error"],
                          t["ref_rms_rel_error"][0], t["ref_rms_rel_error"][-1], cross_text(m["crossover"])])
    body += R.table(["scene", "method", "parameters", "model time [s]", "model RMS rel. error",
                     "path tracer, first pass", "path tracer, all passes", "path tracer vs model"], trows, left=3)
    return ("time", "5. Error against run time", body)


def stability_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 6: stability."""
    srows = [[r["part"], r["case"], "yes" if r.get("finite") else "NO", R.esc(r.get("criterion", "")), r.get("time_s"),
              R.esc(r.get("result", "")), R.esc(r.get("handling", ""))] for r in n.get("stability", [])]
    return ("stability", "6. Numerical stability on stiff and extreme cases", R.table(["part", "case", "passes", "pass criterion", "time [s]", "result", "what the code does"], srows, left=7,
                             classes=["good" if r.get("finite") else "bad" for r in n.get("stability", [])]))


def slips_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 7: slips, each form refitted to each scene (fits of equal freedom), the
    sign test across scenes, and the profile shape on the diffuse field."""
    sl = n.get("slips", {})
    body = R.table(["slip", "verdict", "evidence"], [[R.esc(v["slip"]), R.esc(v["verdict"]), R.esc(v["evidence"])]
                                                     for v in sl.get("verdicts", [])], left=3)
    if sl.get("method"):
        body += f"<p class=small>How: {R.esc(sl['method'])}.</p>"
    body += R.table(["scene", "variant", "max ln L (refit)", "median |rel| looking up", "median |rel| looking down",
                     "median |rel| in haze", "median |rel| in haze at the joint set"],
                    [[R.esc(r["scene"]), R.esc(r["variant"]), R.fmt((r.get('refit') or {}).get('log_like'), 5),
                      r["rel_median_up"], r["rel_median_down"], r["rel_median_haze"], r.get("rel_median_haze_shared")]
                     for r in sl.get("variants", [])], left=2)
    body += ("<p class=small>Each form refitted on its own to each scene (columns 3-6); the last column scores every "
             "form with the joint set fitted for the corrected paper form, as the study did before (not a fair test "
             "of a printed form).</p>")
    prof = n.get("light_profile", {})
    body += figure_html(ctx, "light_profile") + R.table(
        ["probe", "albedo", "g", "delta [1/m], N with sun, all depths", "delta [1/m], same, >= 2 lambda",
         "delta [1/m], diffuse N, asymptotic", "sigma_tr [1/m]", "delta·(1/sigma_t)", "delta/sigma_tr",
         "largest rel. residual exp / linear (asymptotic)", "verdict (asymptotic)", "direct sun / N at the top depth"],
        [[R.esc(k), str(v["albedo"]), v["g"], v["delta"], v.get("deep_delta"),
          (v.get("asymptotic") or {}).get("delta"), v["sigma_tr"],
          (v.get("asymptotic") or {}).get("delta_over_inv_mfp"), (v.get("asymptotic") or {}).get("delta_over_sigma_tr"),
          R.esc(f"{R.fmt((v.get('asymptotic') or {}).get('exp_max_rel_resid'))} / "
                f"{R.fmt((v.get('asymptotic') or {}).get('lin_max_rel_resid'))}"),
          R.esc((v.get("asymptotic") or {}).get("better", "—")),
          (v.get("direct_sun_fraction") or [None])[0]] for k, v in prof.items()], left=1)
    if prof:
        first = next(iter(prof.values()))
        a = first.get("asymptotic") or {}
        body += ("<p class=small>Three deltas per probe, each its own fit: (i) " + R.esc(first["delta_definition"])
                 + "; (ii) " + R.esc(first.get("deep_delta_definition", "")) + "; (iii) "
                 + R.esc(a.get("definition", "—")) + " in the asymptotic regime ("
                 + R.esc(a.get("regime", "")) + "), the one the profile-shape verdict uses, where a shape fits "
                 "when its " + R.esc(a.get("fit_test", "")) + ". The calibration's probe fit (section 2) is a fourth: "
                 "the posterior of (6) on the probe's N with the direct sun over all depths, weighted by its "
                 "discrepancy scale. Every ratio is against the scene's physical lambda = 1/sigma_t and the "
                 "diffusion sigma_tr, never a fitted lambda.</p>")
    return ("slips", "7. The paper's slips: confirmed or refuted", body)


def corrected_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 8: the corrected cheap method beside the paper's."""
    overall = (n.get("atlas") or {}).get("overall") or {}
    body = ("<p><b>table</b>: the scene's own discrete-ordinates field from a small precomputed table over "
            "(optical depth, view cosine, azimuth to the sun) and the irradiance on a surface's plane; a pixel is "
            "<code>T L_surface + I(tau_eye, w) - T I(tau_end, w)</code> (sky: <code>I(tau_eye, w)</code>), with "
            "the optical depth of the profile in closed form (analysis/corrected.py, docs/PHYSICS.md). It has no "
            "free parameter, so there is nothing to calibrate; it shows its linear radiance, without a "
            "Weber-Fechner stage, so its CIEDE2000 compares linear radiance in the scene's frame. Against the "
            "discrete-ordinates references it is exact by construction up to its table's interpolation: there "
            "the atlas measures the table, not the physics (the atlas's scenes inside and above_down stand on 3-D "
            "references, section 1c, where it is not exact). The path-traced renders below are the independent check. Its limits: one table per haze state (optical thickness, albedo, g, profile, sun elevation; "
            "about 1.4 MB, a few seconds to build, so a moving sun or a changing haze means rebuilding or "
            "interpolating between tables); plane-parallel haze only (no patchy haze); and no disturbance of the "
            "light by the objects themselves (the panels' effect, sections 1b and 1c).</p>"
            "<p><b>twostream</b>: a closed form, no table: the delta-Eddington two-stream diffuse field of the "
            "slab (its two exponentials in optical depth and the boundary conditions at the sky and the ground) "
            "plus the sun's light in two named terms, integrated along the ray in closed form "
            "(analysis/corrected/twostream.py, docs/PHYSICS.md 13.1): the exact single scattering of the unscaled "
            "beam with the full Henyey-Greenstein phase function and unscaled view extinction, and the "
            "forward-peak light (the delta-scaled beam minus the unscaled one) scattered once more as if still "
            "collimated. The two add up to the sun term of earlier versions, so its images are unchanged; the "
            "peak term is kept because without it the method is far darker against discrete ordinates near the "
            "top (a measurement in docs/PHYSICS.md 13.1, not repeated by this run). Its remaining deficit there (it reads dark against the path tracer "
            "looking up through the top, the table of section 8) is the Eddington field's angular shape, linear "
            "in the view cosine, which is not corrected: good for views into the layer from inside, poor for "
            "grazing views of the layer top and from above (the per-case atlas tables in section 4 show where).</p>")
    if overall:
        body += "<h3>Over the whole atlas</h3>" + R.table(
            ["method", "median CIEDE2000", "p90 CIEDE2000", "p95 CIEDE2000", "images", "pixels"],
            [[m, o["median"], o["p90"], o.get("p95"), o.get("images"), o["pixels"]] for m, o in overall.items()],
            left=1) + ("<p class=small>Weighted: " + R.esc(next(iter(overall.values())).get("weighting", ""))
                       + "; each render once.</p>")
    rows = [r for r in n.get("corrected_vs_pathtraced", []) if "skipped" not in r]
    if rows:
        body += "<h3>Against the path tracer (pixels whose path enters the haze)</h3>" + R.table(
            ["path-traced scene", "method", "density noise", "sky/ground pixels", "χ²/dof ÷ ν/(ν−2)",
             "mean rel. diff.", "± s.e.", "verdict", "panel pixels", "panel mean rel. diff.", "median ΔE00",
             "p90 ΔE00"],
            [[r["case"], r["method"], r["noise_amplitude"], r["sky_ground"]["pixels"], r["sky_ground"]["chi2_dof"],
              r["sky_ground"]["mean_rel_diff"], r["sky_ground"]["mean_rel_diff_se"], r["sky_ground"]["verdict"],
              r["panels"]["pixels"], r["panels"]["mean_rel_diff"], r["de00"]["median"], r["de00"]["p90"]]
             for r in rows], classes=["good" if r["sky_ground"]["verdict"] == "agree" else "bad" for r in rows],
            left=3)
        body += ("<p class=small>Same test as section 1b (the path tracer's z-scores against the method's "
                 "noise-free image); panels change the field around them in the path tracer (section 1b), which "
                 "neither the discrete-ordinates solution nor the table models.</p>")
    body += shader_cost_html(n.get("shader_cost") or {})
    return ("corrected", "8. A corrected cheap model", body)


def shader_cost_html(sc: dict) -> str:
    """The exported shaders' cost per pixel, executed here, beside numpy's."""
    if not sc:
        return ""
    if "skipped" in sc:
        return f"<h3>Cost in a shader</h3><p>Not measured here: {R.esc(sc['skipped'])}.</p>"
    rows = [[m, r["shader_px_per_s"], r["shader_cost_vs_paper"], r["numpy_px_per_s"], r["numpy_cost_vs_paper"],
             r["max_rel_vs_numpy"]] for m, r in sc["methods"].items()]
    return ("<h3>Cost in a shader</h3>" + R.table(
        ["method", "shader pixels/s", "cost per pixel ÷ paper's", "numpy pixels/s", "numpy cost ÷ paper's",
         "largest rel. diff. shader vs numpy"], rows, left=1)
        + f"<p class=small>Every method exported as GLSL 330 (hazestudy shader) and executed on "
          f"{R.esc(sc['gl_renderer'])} over a trace of the inside scene at {sc['px']}x{sc['px']} (median of "
          f"{sc['frames']} frames each, the shaders taking turns; numpy in float32, median of {sc['repeats']}). "
        + (f"effective and column are timed with the patchy-haze atlas's {R.esc(sc['patchy_field']['field'])} field "
           f"({R.esc(sc['patchy_field']['view'])} view: {R.esc(' x '.join(map(str, sc['patchy_field']['shape'])))} "
           f"voxels (z, y, x), tiled every {R.fmt(sc['patchy_field']['period_m'])} m) laid on the same scene; "
           f"column marches it and reads two 3-D textures. " if sc.get("patchy_field") else "")
        + "Shared CPU cores: absolute rates vary between runs; the ratios, measured in one run, are steadier. "
          "llvmpipe is a CPU rasterizer: on a GPU a texture fetch costs relatively less than here, and no GPU "
          "was timed.</p>")
