"""Report sections on the study's inputs: reproducibility, the two references and the
calibration (each a function of the run's context and numbers returning
``(anchor, title, html)``)."""

from __future__ import annotations

import numpy as np

from analysis import report as R

from hazestudy.infra import paths
from .context import Context
from .coverage import outside_domain
from .parameters import REFERENCE_NAMES
from .report_grid3d import grid3d_html
from .report_sections import calibrations_compared
from .report_util import figure_html


def repro_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 1: reproducibility."""
    env_rows = [[k, str(v)] for k, v in n["environment"].items()]
    st = n["study"]
    body = R.table(["item", "value"], env_rows, left=2)
    body += (f"<p>Study <b>{R.esc(st['name'])}</b> ({R.esc(st['source'])}): {R.esc(st['description'])} "
             f"Base seed {st['seed']}; {st['n_renders']} renders taking "
             f"{R.fmt(st.get('render_seconds'))} s "
             f"of rendering in all (each distinct render once); "
             f"this run's wall time {R.fmt(n.get('wall_time_s'))} s (work already on disk is reused). "
             + _tasks_text(n.get("tasks") or {}) + "</p>")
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
        pool = n["validation"].get("pooled") or {}
        if pool:
            body += ("<p>A bias shared by the cases, per quantity (z of the cases pooled, sum z / sqrt(n); the cases' "
                     "seeds are disjoint, so under no bias it is standard normal): "
                     + "; ".join(f"{q}: {R.fmt(p['z_pooled'])} over {p['n']} cases, {p['negative']} of them below "
                                 f"adding-doubling ({'no bias shown' if p['pass'] else 'BIASED'})"
                                 for q, p in pool.items()) + ".</p>")
    body += grid3d_html(n.get("grid3d") or {})
    if n.get("render_failures"):
        body += "<p>Renders that failed or were refused: " + R.esc(n["render_failures"]) + "</p>"
    return ("repro", "1. Reproducibility and validation of the references", body)


def _tasks_text(t: dict) -> str:
    """The run's tasks in words: where they ran, how many, their CPU-hours."""
    if not t:
        return ""
    return (f"Tasks (renders, geometry passes, calibrations) ran {R.esc(t['where'])}: {t['n']} of them, "
            f"{t['failed']} failed, {R.fmt(t['cpu_hours'])} CPU-hours in this run.")


def references_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 1b: the two references."""
    agr = n.get("agreement") or {}
    body = ("<p>Every plane-parallel scene (no density noise) has a second, noise-free reference: the discrete-"
            "ordinates solution of the same slab (analysis/disort.py), one per channel, evaluated on the path tracer's "
            "own camera rays. Per pixel the path tracer's mean is compared with it through the z-score of its "
            "per-pass variance, on the pixels where the solution is exact (the probe, and rays that end on sky or "
            "ground; target panels carry the panel approximation, measured below; pixels the finite medium box "
            "cuts short are left out and counted).</p>")
    body += figure_html(ctx, "agreement")
    body += R.table(["case", "tau", "albedo", "g", "sun [deg]", "eye", "view", "pixels", "passes",
                     "χ²/dof ÷ ν/(ν−2)", "median z² ÷ its expectation", "|z| > 3", "mean rel. diff.", "± s.e.",
                     "χ²: half the passes", "… of twice the spp", "pass skewness", "box-cut pixels", "verdict"],
                    [[r["case"], r["tau"], r["albedo"], r["g"], r["sun_elevation"], r["eye"], r["view"], r["pixels"],
                      r["passes"], r["chi2_dof"], r["robust_chi2"], r["frac_z_gt_3"], r["mean_rel_diff"],
                      r["mean_rel_diff_se"], (r.get("passes_test") or {}).get("chi2_half"),
                      (r.get("passes_test") or {}).get("chi2_half_double_spp"),
                      (r.get("passes_test") or {}).get("pass_skewness_median"),
                      r["excluded_box"], r["verdict"]] for r in agr.get("rows", [])],
                    classes=["good" if r["verdict"] == "agree" else "bad" for r in agr.get("rows", [])], left=1)
    body += ("<p class=small>χ²: half the passes / … of twice the spp: chi²/dof ÷ its expectation over K/2 passes "
             "(mean of the two halves) and over K/2 passes made of two consecutive passes each. A bias adds K b²/σ² "
             "and so doubles the excess when passes are merged; skewed per-pass estimates (pass skewness: the median "
             "over the pixels) make the Student-t expectation too low, an excess that shrinks when passes are "
             "merged.</p>")
    causes = [f"<li><b>{R.esc(r['case'])}</b>: {R.esc(r['cause'])}</li>" for r in agr.get("rows", []) if r.get("cause")]
    if causes:
        body += "<p>Why the disagreeing cases disagree:</p><ul>" + "".join(causes) + "</ul>"
    effects = agr.get("panel_effect") or []
    if effects:
        body += ("<p>The panels' effect on the field around them, measured: the same view path traced with its "
                 "panels and without them (<code>target_rows = 0</code>), same seeds and settings, each against its "
                 "discrete-ordinates twin on the sky and ground pixels off the panels, and the with-minus-without "
                 "difference on those pixels (relative to discrete ordinates).</p>")
        body += R.table(["with", "without", "pixels", "passes", "with − DISORT", "± s.e.", "χ²/dof ÷ ν/(ν−2)",
                         "without − DISORT", "± s.e.", "χ²/dof ÷ ν/(ν−2)", "without: verdict",
                         "with − without", "± s.e.", "share of the path tracer's difference"],
                        [[e["with"], e["without"], e["pixels"], e["passes"], e["with_vs_disort"]["mean_rel_diff"],
                          e["with_vs_disort"]["mean_rel_diff_se"], e["with_vs_disort"]["chi2_dof"],
                          e["without_vs_disort"]["mean_rel_diff"], e["without_vs_disort"]["mean_rel_diff_se"],
                          e["without_vs_disort"]["chi2_dof"], e["without_vs_disort"]["verdict"],
                          e["with_minus_without_rel"], e["with_minus_without_rel_se"], e["share_of_deficit"]]
                         for e in effects], left=2)
    body += figure_html(ctx, "panel_effect")
    body += figure_html(ctx, "panel_approximation")
    return ("references", "1b. The path tracer against the discrete-ordinates solution", body)


def _untested(key: str, fit: dict, cov: dict | None) -> str:
    """`` Shipped intervals: ...``: whether a fit's recalibrated intervals are applied outside
    the coverage check's problem (:func:`.coverage.outside_domain`)."""
    away = outside_domain(key, fit, cov)
    return (" <b>Shipped intervals applied untested</b>: this fit differs from the coverage check's problem ("
            + R.esc("; ".join(away)) + ")." if away else
            " Shipped intervals: within the coverage check's problem on the counts of section 2c.")


def calibration_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 2: calibration."""
    cal = n.get("calibration") or {}
    lv = ((((cal.get("coverage") or {}).get("emcee_coverage") or {}).get("recalibrated") or {}).get("levels") or {})
    names = {"mfp": "lambda", "delta": "delta", "n0": "N0", "ridge": "ridge light"}
    body = ("<p>Posterior columns: emcee's quantiles under the tempered likelihood. Shipped columns: the "
            "posterior's interval about the MAP (holding it, its probability split in proportion to the "
            "posterior's mass on either side) at the probability that covers at nominal in the coverage check "
            "(section 2c, recalibrated): "
            + "; ".join(f"{names.get(q, q)} {R.fmt(t['68']['c'])} for 68 % and {R.fmt(t['95']['c'])} for 95 %"
                        for q, t in lv.items())
            + ". A level below its nominal probability narrows the shipped interval against the posterior's own "
              "interval about the MAP of that probability, one above widens it. The in-sample coverage at a level "
              "is at least nominal by construction (the ceil(q (n + 1))-th smallest of n scores), so a level a "
              "little above nominal can come from that rule alone; section 2c gives the verdicts on the "
              "posterior's own intervals and the held-out scores. Below each fit: where it differs from the "
              "check's problem, so that its shipped intervals are applied untested.</p>") if lv else ""
    for key, entry in list((cal.get("scenes") or {}).items()) + ([("joint", cal["joint"])] if cal.get("joint") else []):
        prow, classes = [], []
        for pname, v in (entry.get("params") or {}).items():
            status = ("derived" if pname == "a_delta" else "fixed (not measured)" if v.get("fixed") else
                      "on a prior bound" if v.get("at_prior_bound") else
                      f"degenerate with {', '.join(v['degenerate_with'])}" if v.get("degenerate_with") else "fitted")
            cal_iv = v.get("calibrated") or {}
            prow.append([pname, v.get("median"), f"{R.fmt(v.get('p16'))} – {R.fmt(v.get('p84'))}",
                         f"{R.fmt(v.get('p2.5'))} – {R.fmt(v.get('p97.5'))}"]
                        + [f"{R.fmt(cal_iv[lv][0])} – {R.fmt(cal_iv[lv][1])}" if lv in cal_iv else "—"
                           for lv in ("68", "95")]
                        + [v.get("map"), R.esc(v.get("note", "")), status])
            classes.append("good" if status in ("fitted", "derived") else "warn")
        conv = entry.get("convergence", {})
        phys = entry.get("physical", {})
        measured = [f"{k} {R.fmt(np.mean(v)) if isinstance(v, list) else R.fmt(v)}" for k, v in phys.items()
                    if k.startswith(("ratio", "sigma_tr", "inv_sigma_t")) and not k.endswith("per_channel")
                    and v is not None]
        unmeasured = [f"{k}: {R.esc(why)}" for k, why in (phys.get("not_measured") or {}).items()]
        degenerate = [f"{d['params'][0]} and {d['params'][1]} (rho = {R.fmt(d['rho'])})"
                      for d in entry.get("degenerate") or []]
        body += (f"<h3>{R.esc(key)}</h3>" + R.table(["parameter", "median", "posterior 16–84 %", "posterior 2.5–97.5 %",
                                                     "shipped 68 % (recalibrated)", "shipped 95 % (recalibrated)",
                                                     "MAP", "note", "status"], prow, classes=classes, left=1)
                 + "<p class=small>Convergence: " + ", ".join(
                     f"{k} {R.fmt(conv.get(k))}" for k in ("converged", "n_steps", "n_tau", "acceptance") if k in conv)
                 + (". Against the physics (fitted parameters only): " + ", ".join(measured) + "."
                    if conv.get("converged", True) else
                    ". Against the physics, from a chain that did NOT converge (its MAP and quantiles are the chain's "
                    "as it stopped, not a measurement): " + ", ".join(measured) + ".")
                 + (" Not measured: " + "; ".join(unmeasured) + "." if unmeasured else "")
                 + (" Degenerate directions (only their combination is measured): " + "; ".join(degenerate) + "."
                    if degenerate else "")
                 + (_untested(key, entry, cal.get("coverage")) if lv else "") + "</p>")
        cp = paths.results_dir(ctx.out) / "calibration" / f"corner_{key}.png"
        if cp.exists():
            body += R.figure(cp, f"Posterior of the {key} calibration", "analysis.calibration.corner.corner_plot",
                             paths.report_dir(ctx.out), width="55%")
    body += calibrations_compared(n)
    return ("calibration", "2. Calibrated parameters against their physical counterparts", body or "<p>No calibration.</p>")
