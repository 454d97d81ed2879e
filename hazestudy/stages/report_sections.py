"""HTML sections of the report that are more than a table: the glance, the recommended
set, the two calibrations compared."""

from __future__ import annotations

import numpy as np

from analysis import constants as C, model, report as R
from analysis.calibration.settings import CAL_SHIPPED_SET

from .context import Context
from .contrast import KOSCHMIEDER
from .parameters import PARAMETER_SETS, REFERENCE_NAMES, SHIPPED_SET_NAME
from .recommended import interval_basis, shipped
from .report_grid3d import grid3d_sentence
from .report_panel import panel_sentence
from .report_patchy import patchy_sentence


def edge_text(edges) -> str:
    """A bin or range ``[low, high]`` as text ("8–∞"; the closing 180.0001 of an angle as 180)."""
    f = lambda v: "∞" if not np.isfinite(v) else f"{round(v, 3):g}"  # noqa: E731
    return f"{f(edges[0])}–{f(edges[1])}"


def holds_table(ctx: Context, quantity: str = "d_over_mfp") -> list[list]:
    """'The approximation holds within HOLDS_DE00 where ..., fails where ...', per case and
    method, from the bins' decisions over their images (analysis.metrics.bin_decision),
    with the ranges of the bins' weighted median, p90 and p95 and their image counts."""
    rows = []
    atlas = ctx.numbers.get("atlas", {}).get("pixels", {}).get(f"atlas_de00_vs_{quantity}", {})
    for key, b in atlas.items():
        case, method = key.split(" | ")
        by = {"holds": [], "fails": [], "undecided": []}
        for e, v in zip(b.get("edges") or [[x, x] for x in b["x"]], b.get("verdict", [])):
            by[v["verdict"]].append(edge_text(e))
        rng = lambda xs: ", ".join(xs) if xs else "nowhere"  # noqa: E731
        span = lambda k: f"{min(b[k]):.2g}–{max(b[k]):.2g}" if b.get(k) else "—"  # noqa: E731
        rows.append([method, case, span("images"), span("median"), span("p90"), span("p95"), span("noise_median"),
                     rng(by["holds"]), rng(by["fails"]), rng(by["undecided"])])
    return sorted(rows)


def bin_rows(ctx: Context, quantity: str, key: str = "all cases | paper") -> list[list]:
    """One row per bin of ``key``'s CIEDE2000 atlas table: edges, images, pixels, weighted
    median, p90, p95, the spread of the images' own deciding percentiles, the verdict and why."""
    b = ctx.numbers.get("atlas", {}).get("pixels", {}).get(f"atlas_de00_vs_{quantity}", {}).get(key)
    if not b:
        return []
    return [[edge_text(e), v["images"], v["n"], b["median"][i], b["p90"][i], b["p95"][i],
             f"{v['image_q_min']:.3g}–{v['image_q_max']:.3g}" if v["images"] else "—", v["verdict"], v["reason"]]
            for i, (e, v) in enumerate(zip(b["edges"], b["verdict"]))]


def _ridge_row(ridge: dict | None, cov: dict | None) -> list:
    """The recommended table's row for the light at the joint fit's ridge depth (none without a
    ridge), with the depths of the coverage check's fits its levels were set on."""
    if not ridge:
        return []
    ow = ridge["over_white"]
    depths = [c["ridge"]["depth_m"] for c in (cov or {}).get("emcee_check") or [] if c.get("ridge")]
    d = float(np.mean(ridge["depth_m"]))
    where = (f"; {R.esc(ridge.get('interval_basis', ''))}, set on check fits with D from {R.fmt(min(depths))} to "
             f"{R.fmt(max(depths))} m" + (": applied at this D untested" if not min(depths) <= d <= max(depths) else "")
             if depths else "")
    return [[f"N0 exp(−delta D) / white, D = {R.fmt(d)} m",
             "the light at depth D below the layer top, (6): the combination of N0 and delta best fixed where the "
             "two are correlated (D from the fit's Laplace covariance; its posterior 16–84 % half-width "
             f"{R.fmt(ridge['half_width'])} of its median against N0's {R.fmt(ridge['n0_half_width'])}{where}; "
             "coverage: section 2c, on synthetic inside images)", "", float(np.mean(ow[CAL_SHIPPED_SET])),
             f"{R.fmt(float(np.mean(ow['68_lo'])))} – {R.fmt(float(np.mean(ow['68_hi'])))}",
             f"{R.fmt(float(np.mean(ow['95_lo'])))} – {R.fmt(float(np.mean(ow['95_hi'])))}"]]


def recommended_html(n: dict) -> str:
    rec = n.get("recommended") or {}
    if not rec:
        return "<p>No joint calibration: no recommended set.</p>"
    p = rec["params"]
    iv = rec.get("params_interval") or {}

    def span(key, level):
        lo, hi = (iv.get(f"{level}_{end}", {}).get(key) for end in ("lo", "hi"))
        return (f"{R.fmt(float(np.mean(lo)))} – {R.fmt(float(np.mean(hi)))}" if lo is not None and hi is not None
                else "—")

    def row(name, meaning, unit, value, key):
        return [name, meaning, unit, value, span(key, "68"), span(key, "95")]

    body = R.table(["parameter", "meaning", "unit", f"value ({SHIPPED_SET_NAME})", "68 % interval", "95 % interval"], [
        row("lambda", "mean free path of the transmission (2)", "m", float(np.mean(p["mfp_m"])), "mfp_m"),
        row("delta", "decay of the light profile (6)", "1/m", p["delta_per_m"], "delta_per_m"),
        row("a", "Weber-Fechner parameter (9): a display preference, held, not fitted", "", p["a"], "a"),
        row("N0 / white", "light at the layer top as a ratio to the white (a white Lambertian surface under sun and "
                          "sky)", "", float(np.mean(p["n0_over_white"])), "n0_over_white"),
    ] + _ridge_row(rec.get("ridge_light"), (n.get("calibration") or {}).get("coverage")), left=3)
    caveat = coverage_caveat(n)
    bounded = rec.get("interval_at_prior_bound") or []
    body += (f"<p class=small>Intervals: the joint posterior's under the tempered likelihood, "
             f"{R.esc(iv.get('basis', ''))} (section 2c){R.esc(caveat)}."
             + (f" <b>The 95 % interval of {R.esc(', '.join(bounded))} reaches its prior bound</b>: its lower tail is "
                f"the prior's, not a measurement (section 2)." if bounded else "") + "</p>")
    body += R.table(["atlas axis", "case", f"ranges where the paper's method holds ({rec['threshold_de00']:g} "
                                           f"CIEDE2000, decided bins only)", "undecided bins", "failing bins"],
                    [[v["axis"], case, ", ".join(edge_text(r) for r in c["holds_ranges"]) or "nowhere",
                      ", ".join(edge_text(r) for r in c["undecided_bins"]) or "none",
                      ", ".join(edge_text(r) for r in c["fails_bins"]) or "none"]
                     for v in rec["validity"].values() for case, c in v["by_case"].items()], left=5)
    body += f"<p class=small>Decision rule: {R.esc(rec.get('validity_rule', ''))}.</p>"
    law = rec["laws"]
    lam = float(np.mean(p["mfp_m"]))
    nowhere = not any(c["holds_ranges"] for v in rec["validity"].values() for c in v["by_case"].values())
    verdict = ("<p><b>With these parameters the paper's method holds in no decided bin of any atlas axis or case</b> "
               "(a bin holds where the 90th percentile CIEDE2000 of every one of its images is at most the threshold): "
               "this study validates it nowhere; the table below lists where it fails and where its images "
               "disagree.</p>" if nowhere else "")
    body = verdict + (f"<p>For the paper's method (8), scored under the study's one display model (docs/PHYSICS.md "
            f"3.6: the display shows the stray radiance that the Weber-Fechner value (9)/(10) stands for, read back "
            f"on the log scale it was written on; a shader that shows the value (9) directly as a colour was not "
            f"scored); the simulator's variant hard-codes "
            f"a = 0.1 and is not what these values were fitted for. Read before use: the fitted lambda is not the "
            f"haze's mean free path (it gives a Koschmieder visibility of {KOSCHMIEDER:g} lambda = {R.fmt(KOSCHMIEDER * lam)} m, "
            f"where the medium's 1/sigma_t gives {R.fmt(KOSCHMIEDER * lam / law['lambda_over_inv_sigma_t'])} m: targets "
            f"fade far too fast, see the contrast figure); the one joint set is a compromise over scenes whose own fits "
            f"differ widely (section 2)" + _joint_vs_guess(n) + "; a is "
            f"not fitted: under the one display model it cancels wherever the radiances agree, so it is a display "
            f"preference, held at the simulator's {C.SIMULATOR_A:g} (section 3). N0 ships as a fraction of the "
            f"scene white: multiply N0 / white by the white of the scene it is used in.</p>") + body
    body += (f"<p>Measured relations, from this study's medium only (one optical thickness, albedo and g for lambda; "
             f"the probes for delta), not laws: the fitted lambda is {R.fmt(law['lambda_over_inv_sigma_t'])} x the "
             f"physical mean free path 1/sigma_t"
             + (" (its interval reaching the prior bound: a mode, not a tight measurement)"
                if any(k.startswith("mfp") for k in rec.get("interval_at_prior_bound") or []) else "")
             + "; the light-profile decay of each probe against diffusion theory's "
             "sigma_tr, delta from the exponential fit of the discrete-ordinates diffuse N in the asymptotic regime "
             "(section 7, fit (iii); it fits there only to the residuals shown in section 7):</p>"
             + R.table(["probe", "albedo", "g", "delta [1/m]", "delta / sigma_tr"],
                       [[x["probe"], str(x["albedo"]), x["g"], x.get("delta"), x["delta_over_sigma_tr"]]
                        for x in law["delta_over_sigma_tr_by_probe"]], left=2)
             + "<p class=small>Machine-readable in <code>results/recommended.json</code>; "
               f"{R.esc(rec['source'])}.</p>")
    return body


def calibrations_compared(n: dict) -> str:
    """The fit on the converged references against the fit on the path-traced renders:
    the shipped parameters must not depend on which solver made the truth."""
    a, b = (n.get("calibration") or {}).get("joint"), (n.get("calibration_pathtraced") or {}).get("joint")
    if not a or not b:
        return ""
    rows = []
    for name, va in (a.get("params") or {}).items():
        vb = (b.get("params") or {}).get(name)
        if not vb or va.get("fixed") or vb.get("fixed") or name.startswith(("s[", "t[")):
            continue
        overlap = va["p2.5"] <= vb["p97.5"] and vb["p2.5"] <= va["p97.5"]
        bounded = va.get("interval_at_prior_bound") or vb.get("interval_at_prior_bound")
        rows.append([name, va[CAL_SHIPPED_SET], f"{R.fmt(va['p2.5'])} – {R.fmt(va['p97.5'])}", vb[CAL_SHIPPED_SET],
                     f"{R.fmt(vb['p2.5'])} – {R.fmt(vb['p97.5'])}",
                     ("yes (an interval reaches the prior bound: the overlap is the prior's)" if bounded else "yes")
                     if overlap else "NO"])
    apart = [r[0] for r in rows if r[-1] == "NO"]
    panels = [r["case"] for r in (n.get("agreement") or {}).get("rows", []) if "panels" in (r.get("cause") or "")]
    why = ""
    if apart:
        why = (f"<p>The fits differ beyond their posterior 95 % intervals in {R.esc(', '.join(apart))}. "
               + (f"A likely cause: the path-traced references are not the plane-parallel slab where target panels "
                  f"change the field around them ({R.esc(', '.join(panels))}; their effect on the radiance is measured "
                  f"in section 1b with a panel-free render); that the fit absorbs it is not tested by a separate fit."
                  if panels else "No cause is established.")
               + "</p>")
    return ("<h3>The joint fit on discrete-ordinates references against the joint fit on path-traced renders</h3>"
            + "<p class=small>Both sides with the posterior's own 2.5–97.5 % quantiles (the path-traced calibration "
              "runs no coverage check, so it has no recalibrated interval; section 2 shows the discrete-ordinates "
              "fit's shipped ones).</p>"
            + R.table(["parameter", f"{SHIPPED_SET_NAME} (discrete ordinates)", "posterior 95 %",
                       f"{SHIPPED_SET_NAME} (path traced)", "posterior 95 %", "posterior 95 % intervals overlap"], rows,
                      classes=["good" if r[-1] == "yes" else "bad" for r in rows],
                      left=1) + why)


def cross_text(c: dict) -> str:
    if c["status"] == "crossed":
        return f"the path tracer is as accurate after {R.fmt(c['time_s'])} s of rendering"
    if c["status"] == "before the first measured point":
        return f"the path tracer is more accurate already at its first pass ({R.fmt(c['time_s'])} s)"
    return c["status"]


def _joint_vs_guess(n: dict) -> str:
    """``, and it does worse than ... in ...`` where the paper's method with the joint set
    has a higher median CIEDE2000 than with the paper's guess in a study scene (section 3),
    else ``, and it does better than the paper's guess in every scene of section 3``."""
    worse = []
    for e in (n.get("evaluation") or {}).values():
        if e.get("group") != "scene":
            continue
        m = (e.get("methods") or {}).get("paper") or {}
        if "joint" in m and "physical" in m and m["joint"]["haze"]["de00"]["median"] > m["physical"]["haze"]["de00"]["median"]:
            worse.append(e.get("label") or e.get("scene") or "?")
    return (f", and it does worse than the paper's guess in {', '.join(worse)} (section 3)" if worse else
            ", and it does better than the paper's guess in every scene of section 3")


def coverage_caveat(n: dict) -> str:
    """``; ...``: the verdict of the calibration's coverage check (section 2c) on the intervals
    it ships, a rule applied to the numbers (:func:`analysis.calibration.coverage.verdict`:
    nominal within two binomial errors), with the coverage of what fails; or '' without a check.
    Where the calibration recalibrated its intervals (:mod:`analysis.calibration.recalibration`):
    the procedure held out by field (pooled, and each field alone, cells whose re-set level is
    the whole sampled range left out), the shipped levels on the exponential-kernel fits no
    level saw, and whether the joint fit lies inside the domain the levels were set on; else
    emcee's own quantiles over the replicates fitted in full, or without those the tempered
    MAP ± Laplace intervals."""
    cov = (n.get("calibration") or {}).get("coverage")
    if not cov:
        return ""
    from analysis.calibration.coverage import verdict

    from .coverage import held_out_levels, miss_chance, outside_domain

    nom = cov["nominal"]
    names = {"mfp": "lambda", "delta": "delta", "n0": "N0", "ridge": "the ridge light"}
    emc = cov.get("emcee_coverage")
    rec = (emc or {}).get("recalibrated")

    def said(f):
        return "; ".join(f"{lvl} intervals cover " + ", ".join(f"{k} {R.fmt(p)}" for k, p in sorted(v.items()))
                         + f" of the time (nominal {R.fmt(nom[lvl.split(' ')[0]])})" for lvl, v in f.items() if v)

    if rec and rec.get("held_out"):
        # (what was held out, its short name, its coverage table)
        tables = [("the procedure held out by field (each study field's fits at levels re-set on the other "
                   "fields')", "by field", rec["held_out"]["pooled"])]
        tables += [(f"the shipped levels on exponential-kernel fits of length {k['length_px']:g} px",
                    f"kernel {k['length_px']:g} px", k["recalibrated_coverage"])
                   for k in n.get("coverage_kernels") or [] if k.get("recalibrated_coverage")]
        what = "; ".join(f"{w} ({next(iter(t.values()))['68']['n']} fits)" for w, _, t in tables)

        def found(which):
            return {f"{lvl} % ({short})": {names.get(k, k): v[lvl]["p"] for k, v in t.items()
                                            if v[lvl]["verdict"] == which}
                    for _, short, t in tables for lvl in ("68", "95")}
        low, high = found("under-covers"), found("over-covers")
        wide = f" (wider than needed: {said(high)})" if any(high.values()) else ""
        head = (f"; in the coverage checks (section 2c), {what}: "
                + (f"UNDER-COVERS, {said(low)}" if any(low.values()) else
                   f"no 68 % or 95 % interval of {', '.join(names[k] for k in names if k in tables[0][2])} covers "
                   "less than nominal by more than two binomial errors (none under-covers)") + wide)
        lv = held_out_levels(cov)
        cells, fails, expected = 0, [], 0.0
        for field, t in (rec["held_out"].get("per_source") or {}).items():
            for q, per in t.items():
                for level, c in per.items():
                    if (((lv.get(field) or {}).get(q) or {}).get(level) or {}).get("c", 0.0) >= 1.0:
                        continue  # the whole sampled range: covers by construction, no test
                    cells += 1
                    expected += miss_chance(level, c["n"])
                    if c["verdict"] == "under-covers":
                        fails.append(f"{names.get(q, q)} {level} % with the {field} field's misfit held out, "
                                     f"{R.fmt(c['p'])} of {c['n']} fits (nominal {R.fmt(nom[level])})")
        head += (f"; each field alone, {len(fails)} of {cells} cells under-cover ({R.fmt(expected)} expected by "
                 f"chance at exactly nominal coverage): {'; '.join(fails)}" if fails else
                 f"; each field alone, none of {cells} cells under-covers" if cells else "")
        joint = (n.get("calibration") or {}).get("joint")
        away = outside_domain("joint", joint, cov) if joint else []
        return head + (f"; the joint fit lies outside the problem the levels were set on ({'; '.join(away)}): "
                       "its intervals carry them untested" if away else "")
    if emc:
        table, m = emc["coverage"], emc["n"]
        what = (f"the shipped (emcee) intervals, {m} synthetic images fitted in full as the calibration fits, "
                f"{emc['converged']} chains converged")
    else:
        table, m = cov["coverage"]["tempered"], cov["n_replicates"]
        what = f"the tempered MAP ± Laplace intervals, {m} synthetic images (none fitted in full)"

    def found(which):
        return {f"{lvl} %": {names.get(k, k): v[lvl]["p"] for k, v in table.items()
                             if (v[lvl].get("verdict") or verdict(v[lvl]["p"], nom[lvl], m)) == which}
                for lvl in ("68", "95")}
    where = "in the coverage check under the study's own residual fields (section 2c)"
    low, high = found("under-covers"), found("over-covers")
    wide = f" (wider than needed: {said(high)})" if any(high.values()) else ""
    if not any(low.values()):
        return (f"; {where} {what}: no 68 % or 95 % interval of {', '.join(names[k] for k in names if k in table)} "
                f"covers less than nominal by more than two binomial errors (none under-covers){wide}")
    return f"; {where} {what}: verdict UNDER-COVERS, {said(low)}{wide}"


def glance_html(n: dict) -> str:
    """The headline findings, each sentence built from the pipeline's numbers."""
    items = []
    val = n.get("validation") or {}
    if val.get("rows"):
        ok = sum(r["pass"] for r in val["rows"])
        items.append(f"Renderer against adding-doubling: {ok} of {len(val['rows'])} slab R/T values agree "
                     f"({R.esc(val.get('criterion', ''))}).")
    if (n.get("grid3d") or {}).get("rows"):
        items.append(grid3d_sentence(n["grid3d"]))
    joint = (n.get("calibration") or {}).get("joint") or {}
    jp, phys = joint.get("params") or {}, joint.get("physical") or {}
    if jp:
        def iv(name):
            v = jp.get(name, {})
            lo, hi = shipped(v, "68") if v else (None, None)
            return (f"{R.fmt(v.get(CAL_SHIPPED_SET))} [{R.fmt(lo)}, {R.fmt(hi)}]"
                    + (" (its 95 % interval reaches the prior bound: the lower end is the prior's)"
                       if v.get("interval_at_prior_bound") else ""))
        mfp_key = "mfp" if "mfp" in jp else next((k for k in jp if k.startswith("mfp")), None)
        conv = (joint.get("convergence") or {}).get("converged")
        items.append(
            f"Joint calibration ({'converged' if conv else 'NOT converged'}): lambda = {iv(mfp_key)} m against the "
            f"medium's 1/sigma_t = {R.fmt(np.mean(phys.get('inv_sigma_t', [np.nan])))} m; delta = {iv('delta')} /m, "
            f"{R.fmt(phys.get('ratio_delta_to_sigma_tr'))} x the diffusion sigma_tr "
            f"({R.fmt(phys.get('sigma_tr'))} /m) and "
            f"{R.fmt(phys.get('ratio_delta_to_sigma_t'))} x sigma_t, the physical 1/lambda (the paper suggests delta = 1/lambda); a held at "
            f"{C.SIMULATOR_A:g}, the simulator's (a display preference no image can pin: section 3). The "
            f"{SHIPPED_SET_NAME} with its shipped 68 % interval, as in the recommended set ("
            + R.esc(interval_basis({"lambda": jp.get(mfp_key) or {}, "delta": jp.get("delta") or {}})) + ")"
            + coverage_caveat(n) + ".")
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
    items += corrected_items(n)
    if (n.get("patchy_atlas") or {}).get("rows"):
        items.append(patchy_sentence(n["patchy_atlas"]))
    if (n.get("panel_reference") or {}).get("rows"):
        items.append(panel_sentence(n["panel_reference"]))
    prof = (n.get("light_profile") or {})
    for key, f0 in prof.items():
        # the shape test of (5)/(6) on the diffuse field where one shape can hold (section 7, fit iii)
        f = f0.get("asymptotic") or f0
        verdict = {"exponential": "only the exponential (6) fits", "linear": "only the linear profile fits",
                   "both fit": "both the exponential and the linear profile fit",
                   "neither fits": "neither the exponential nor the linear profile fits"}[f["better"]]
        where = (f"{R.esc(f['field'])} at {R.fmt(f['depth_min_m'])}-{R.fmt(f['depth_max_m'])} m, {R.esc(f['regime'])}"
                 if "field" in f else "the probe's N")
        ratio = (f"{R.fmt(f['delta_over_sigma_tr'])} sigma_tr = " if np.isfinite(f.get("delta_over_sigma_tr", np.nan))
                 else "(sigma_tr = 0 at albedo 1) ")
        items.append(f"Light profile ({R.esc(key)}, albedo {R.esc(f0['albedo'])}), on {where}: {verdict} "
                     f"({R.esc(f['fit_test'])}; largest relative residual {R.fmt(f['exp_max_rel_resid'])} exponential, "
                     f"{R.fmt(f['lin_max_rel_resid'])} linear); its exponential fit's delta = {R.fmt(f['delta'])} /m = "
                     f"{ratio}{R.fmt(f['delta_over_inv_mfp'])} / lambda (section 7 shows the other fits).")
    cross = [(scene, m["crossover"]) for scene, t in (n.get("error_vs_time") or {}).items()
             for name, m in t["models"].items() if name == "paper"]
    if cross:
        items.append("The path tracer against the paper's approximation (RMS relative error against the "
                     "discrete-ordinates reference, section 5): " + "; ".join(
                         f"{R.esc(sc)}: {cross_text(c)}" for sc, c in cross) + ".")
    agr = (n.get("agreement") or {}).get("rows") or []
    if agr:
        ok = [r for r in agr if r["verdict"] == "agree"]
        items.append(f"Path tracer against discrete ordinates, per pixel: {len(ok)} of {len(agr)} cases agree "
                     f"(chi^2/dof of the z-scores and the mean relative difference each within the range "
                     f"that two agreeing images leave at significance {n['agreement']['alpha']:g}, derived per case "
                     f"from its pixels and passes); the rest are listed in section 1b with their cause.")
    bad = [r for r in (n.get("stability") or []) if not r.get("finite")]
    items.append(f"Stability audit: {len(n.get('stability') or []) - len(bad)} of {len(n.get('stability') or [])} "
                 f"stiff or extreme cases pass" + (": failed: " + R.esc(", ".join(f"{r['part']} {r['case']}" for r in bad))
                                                   + " (section 6 says why)" if bad else "."))
    return "<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>"


def corrected_items(n: dict) -> list[str]:
    """Glance lines on the corrected methods: their whole-atlas CIEDE2000 beside the paper's
    method's, and how they fare against the path tracer (section 8)."""
    overall = (n.get("atlas") or {}).get("overall") or {}
    paper = overall.get("paper") or {}
    out = []
    for method in model.CORRECTED_METHODS:
        o = overall.get(method)
        if not o:
            continue
        pt = [r for r in n.get("corrected_vs_pathtraced", []) if r.get("method") == method and "skipped" not in r]
        agree = [r for r in pt if r["sky_ground"]["verdict"] == "agree"]
        worst = _worst_case_bin(n, method)
        out.append(f"Corrected method <b>{R.esc(method)}</b> (section 8, no free parameter): median CIEDE2000 "
                   f"{R.fmt(o['median'])} (p90 {R.fmt(o['p90'])}, p95 {R.fmt(o.get('p95'))}) over the whole atlas "
                   f"({o.get('images')} images, {o['pixels']} pixels, every source weighted equally), "
                   f"where the paper's method with the shipped parameters has {R.fmt(paper.get('median'))} "
                   f"(p90 {R.fmt(paper.get('p90'))})"
                   + (f"; its worst atlas bin: {R.fmt(worst[0])} ({R.esc(worst[1])}, against {R.esc(worst[2])})"
                      if worst else "")
                   + ("; on discrete-ordinates references it is exact by construction up to its table's "
                      "interpolation" if method == "table" else "; a closed form, not exact on any reference")
                   + ("; the atlas's scenes inside and above_down stand on their 3-D references (section 1c)"
                      if (n.get("panel_reference") or {}).get("rows") else "")
                   + f". Against the path tracer: {len(agree)} of {len(pt)} scenes agree "
                   f"on sky and ground pixels" + (", median CIEDE2000 " + ", ".join(
                       f"{R.esc(r['label'])} {R.fmt(r['de00']['median'])}" for r in pt) if pt else "") + "."
                   + _cost_text(n.get("shader_cost") or {}, method))
    return out


def _worst_case_bin(n: dict, method: str):
    """(median, case, axis) of ``method``'s largest bin median CIEDE2000 over every case
    and atlas axis, or None."""
    best = None
    for key, table in ((n.get("atlas") or {}).get("pixels") or {}).items():
        if not key.startswith("atlas_de00_vs_"):
            continue
        for label, b in table.items():
            case, m = label.split(" | ")
            if m == method and b.get("median"):
                v = max(b["median"])
                if best is None or v > best[0]:
                    best = (v, case, key.removeprefix("atlas_de00_vs_"))
    return best


def _cost_text(sc: dict, method: str) -> str:
    r = (sc.get("methods") or {}).get(method)
    return (f" In a shader it costs {R.fmt(r['shader_cost_vs_paper'])} times the paper's method per pixel "
            f"(measured on {R.esc(sc['gl_renderer'])})." if r else "")
