"""Report section 1c: the 3-D (converged) references near the panels (the ``panel_reference``
stage, :mod:`hazestudy.stages.panel_reference`), and the glance's sentence on them."""

from __future__ import annotations

from analysis import report as R

from .context import Context
from .report_util import figure_html


def _pct(v) -> str:
    return "—" if v is None else f"{100.0 * v:+.2f} %"


def _region_cells(reg: dict) -> list:
    if not reg.get("pixels"):
        return [0, "—", "—", "—"]
    return [reg["pixels"], f"{_pct(reg['mean'])} ± {R.fmt(100.0 * (reg.get('mean_se') or 0.0))} %",
            f"{_pct(reg['p5'])} … {_pct(reg['p95'])}", reg["frac_z_gt_3"]]


def _verdict_cell(entry: dict) -> str:
    return f"{R.fmt(entry['q'])} ({entry['verdict']})" if entry.get("n") else "—"


def changed(n: dict) -> list[tuple[str, str, str, str]]:
    """(scene, method, verdict on the plane-parallel reference, on the converged one) where
    the two references give a method's haze pixels different verdicts."""
    return [(r["scene"], m, v["plane_parallel"]["haze"]["verdict"], v["converged"]["haze"]["verdict"])
            for r in n["rows"] for m, v in r["methods"].items()
            if v["plane_parallel"]["haze"]["verdict"] != v["converged"]["haze"]["verdict"]]


def panel_reference_html(ctx: Context, n: dict) -> str:
    if not n or not n.get("rows"):
        return "<p>No panel_reference block in the preset (or none of its scenes in this run).</p>"
    s = n["settings"]
    body = ("<p>A discrete-ordinates reference is exact on the sky and ground rays of a plane-parallel slab, but "
            "the slab has no panels: the light the panels shadow and reflect around them is missing there, and on "
            "the panels the reference is the disort engine's panel formula. Each scene below is rendered again by "
            "the perturbation estimator (L = L0 + dL: the plane-parallel field plus a "
            "path-traced correction with sources only where the scene departs from the slab; docs/PHYSICS.md 15) "
            f"at the reference's film, {s['spp']} samples x {s['passes']} passes. It is checked per pixel against "
            f"the path tracer on the study's path-traced scene (its film; both engines at {s['check']['spp']} samples "
            f"x {s['check']['passes']} passes: the study's own render has too few samples a pass for z-tests on the "
            "panels, where a pass of few samples is skewed; both images' variances in the z-scores, panels "
            "included), then set beside the "
            f"plane-parallel reference: on the panels, on the sky and ground pixels within {s['near_px']} px of "
            "them ('near') and on all other sky and ground pixels ('far'). <b>The atlas scores these scenes' images "
            "against the 3-D references</b> (their figures in section 3, the atlas's pixels from them in section 4, and "
            "so sections 8 and 9's atlas errors, where the image counts once, as the scene's); the sweeps, their value "
            "that renders the scene's own image included (one reference along a sweep), the sweep images (those of inside have panels too), the above scene (its panels stand above the layer, where "
            "the estimator does not go), the calibration (section 2), the slip tests, the targets' contrast and the "
            "tables under a moving sun stay on the plane-parallel references. On their sky and ground pixels the 3-D "
            "reference differs from the plane-parallel one by "
            + "; ".join(f"{_pct(r['plane_parallel']['test_off_panels']['mean_rel_diff'])} ({R.esc(r['scene'])})"
                        for r in n["rows"])
            + ": what the calibration, fitted to the plane-parallel references of these scenes, does not see.</p>")
    body += "<h3>The estimator against the path tracer</h3>" + R.table(
        ["scene", "film", "pixels", "passes", "χ²/dof ÷ ν/(ν−2)", "mean rel. diff.", "± s.e.", "|z| > 3",
         "panel pixels: χ²/dof ÷ ν/(ν−2)", "panel pixels: mean rel. diff.", "verdict"],
        [[r["scene"], "x".join(map(str, c["film"])), c["pixels"], c["passes"], c["chi2_dof"], c["mean_rel_diff"],
          c["mean_rel_diff_se"], c["frac_z_gt_3"], c["panels_only"]["chi2_dof"], c["panels_only"]["mean_rel_diff"],
          c["verdict"]] for r in n["rows"] if (c := r.get("check"))],
        classes=["good" if (r.get("check") or {}).get("verdict") == "agree" else "bad" for r in n["rows"]
                 if r.get("check")], left=1)
    body += "<h3>The plane-parallel reference against the 3-D one</h3>" + R.table(
        ["scene", "film", "median noise (relative)", "passes' wall s (all)", "table build s", "panels: pixels", "mean ± s.e.",
         "p5 … p95", "|z| > 3 (fraction)", "near: pixels", "mean ± s.e.", "p5 … p95", "|z| > 3 (fraction)", "far: pixels",
         "mean ± s.e.", "p5 … p95", "|z| > 3 (fraction)", "sky and ground: χ²/dof ÷ ν/(ν−2)", "verdict"],
        [[r["scene"], "x".join(map(str, r["film"])), r["noise_median"], r["pass_wall_s"], r["table_build_s"]]
         + _region_cells(r["plane_parallel"]["panels"]) + _region_cells(r["plane_parallel"]["near"])
         + _region_cells(r["plane_parallel"]["far"])
         + [r["plane_parallel"]["test_off_panels"]["chi2_dof"], r["plane_parallel"]["test_off_panels"]["verdict"]]
         for r in n["rows"]], left=2)
    body += ("<p class=small>Mean, percentiles: 3-D / plane-parallel − 1 per pixel (positive: the plane-parallel "
             "reference too dark); |z| > 3: the fraction of pixels where the difference exceeds three standard "
             "errors of the 3-D reference (the plane-parallel one has no noise); the χ² test over every sky "
             "and ground pixel (verdict 'DISAGREE': the plane-parallel reference is measurably wrong there). Pass "
             "wall s: the estimator's passes on this machine's cores, from the render's header; table build: L0 "
             "and its source function tabulated once per haze.</p>")
    body += figure_html(ctx, "panel_reference")
    rows, classes = [], []
    for r in n["rows"]:
        for m, v in r["methods"].items():
            a, b = v["plane_parallel"], v["converged"]
            rows.append([r["scene"], m, v["set"], _verdict_cell(a["haze"]), _verdict_cell(b["haze"]),
                         _verdict_cell(a["near"]), _verdict_cell(b["near"])])
            classes.append("bad" if a["haze"]["verdict"] != b["haze"]["verdict"] else "good")
    body += (f"<h3>Every method against both references</h3><p>p{R.fmt(n['percentile'])} CIEDE2000 of what each "
             "method's display shows (the parameter set of the scene figures; corrected methods: physics) over the "
             "haze pixels and over the haze pixels near the panels, with the image verdict of the atlas's rule (holds "
             f"at most {R.fmt(n['threshold_de00'])}, the percentile moved by ± {R.fmt(n['noise_z'])} reference "
             "standard errors: 'undecided' where that straddles it). A row is marked where the two references give "
             "the haze pixels different verdicts.</p>")
    body += R.table(["scene", "method", "set", "haze: plane-parallel", "haze: 3-D", "near: plane-parallel",
                     "near: 3-D"], rows, classes=classes, left=3)
    ch = changed(n)
    body += ("<p>" + (f"<b>The 3-D reference changes {len(ch)} verdict(s)</b>: "
                      + "; ".join(f"{R.esc(sc)} / {R.esc(m)}: {a} → {b}" for sc, m, a, b in ch)
                      if ch else "No method's verdict on the haze pixels changes with the 3-D reference")
             + ".</p>")
    return body


def panel_sentence(n: dict) -> str:
    """The glance's sentence: the estimator's check and the panels' effect near them."""
    parts = []
    for r in n["rows"]:
        near = r["plane_parallel"]["near"]
        chk = (r.get("check") or {}).get("verdict", "not checked")
        parts.append(f"{R.esc(r['scene'])} {_pct(r['plane_parallel']['panels'].get('mean'))} on the panels, "
                     f"{_pct(near.get('mean'))} near them, {_pct(r['plane_parallel']['far'].get('mean'))} on the other "
                     f"sky and ground pixels (estimator vs path tracer: {R.esc(chk)})")
    ch = changed(n)
    return ("3-D references near the panels (perturbation estimator, section 1c; the atlas scores these scenes "
            "against them): 3-D / plane-parallel − 1 is " + "; ".join(parts)
            + (f"; against them {len(ch)} verdict(s) change: "
               + "; ".join(f"{R.esc(sc)} / {R.esc(m)} {a} → {b}" for sc, m, a, b in ch) + "." if ch else
               "; no method's verdict changes with it."))


def panel_limits(n: dict | None) -> str:
    """Section 9's pointer: where a method's verdict on a scene with panels turns with its
    3-D reference, and how far the plane-parallel references of such scenes are off (the
    sweeps with panels stand on them); empty without a change."""
    if not n or not changed(n):
        return ""
    by = {r["scene"]: r for r in n["rows"]}
    parts = [f"{R.esc(sc)} / {R.esc(m)}: {a} on the plane-parallel reference, {b} on the 3-D one "
             f"(p{R.fmt(n['percentile'])} {R.fmt(by[sc]['methods'][m]['converged']['haze']['q'])})" for sc, m, a, b in changed(n)]
    far = "; ".join(f"{_pct(r['plane_parallel']['far'].get('mean'))} ({R.esc(r['scene'])})" for r in n["rows"])
    return ("<p><b>Limits where objects shadow the field.</b> Against the 3-D references of section 1c: "
            + "; ".join(parts) + f". Their 3-D / plane-parallel − 1 away from the panels is {far}; the sun sweeps of "
            "inside have panels too, as has the above scene, and they stand on plane-parallel references, so the uses "
            "above are not validated where panels or other objects shadow the light around them.</p>")

