"""The report's patchy-haze atlas (:mod:`hazestudy.stages.patchy_atlas`, numbers
``patchy_atlas``): a table per view and scope (per pixel, area means) of every method's rms
error net of the reference's noise with its verdict, the error-against-CV figure, the
realistic field's strip, the render cost, and the sentence at a glance; every figure read
from the numbers."""

from __future__ import annotations

import numpy as np

from analysis import report as R
from analysis.patchy_score import PATCHY

from hazestudy.study.patchy_atlas import REALISTIC
from .report_util import figure_html

#: The scopes in words.
SCOPES = {"pixel": "per pixel (what a viewer sees: the realisation rendered)",
          "area": "on block means (the realisation's own patchiness averaged over each block)"}


#: A row's reference engine as the tables name it.
_ENGINE_NAMES = {"mitsuba": "path tracer", "perturbation": "estimator"}


def _row(r: dict, scope: str, methods: list) -> list:
    li = r["length_in"]
    net = r["net"][scope]
    noise = r["noise_median"] if scope == "pixel" else next(
        (net[m]["noise_median"] for m in methods if net.get(m)), None)
    scored = r["score"]["pixels"] if scope == "pixel" else r["score"]["blocks"]
    return ([r["name"], _ENGINE_NAMES.get(r.get("reference_engine", "mitsuba"), "?"), r["cv"], r["length_m"], li["mfp"],
             li["diffusion_length"], li["h"], r["block_lengths"], r.get("box_periods"), scored, noise]
            + [net[m]["rms_excess"] if net.get(m) else None for m in methods]
            + [net[m]["verdict"] if net.get(m) else "no block" for m in methods])


def patchy_html(ctx, n: dict) -> str:
    """The section's body; nothing if the study has no patchy atlas."""
    if not n:
        return ""
    st, methods = n["settings"], n["methods"]
    body = ("<p>Patchy haze (issue 21; hazestudy/stages/patchy_atlas.py, docs/PHYSICS.md 14). Each view is the scene "
            "kind's default layer (" + "; ".join(
                f"{R.esc(k)}: mfp {R.fmt(sc['mfp'][0])} m, albedo {R.fmt(sc['albedo'][0])}, g {R.fmt(sc['g'])}, "
                f"h {R.fmt(sc['h'])} m, box half-width {R.fmt(sc['extent'])} m" for k, sc in n["scene"].items())
            + ")" + (" with " + ", ".join(f"{R.esc(k)} = {R.fmt(v)}" for k, v in st.get("set", {}).items())
                     + " (the preset's <code>set</code>"
                     + ("; no panels or targets, so a method's error at CV 0 is its own, not the panels'"
                        if st.get("set", {}).get("target_rows") == 0 else "") + ")" if st.get("set") else "")
            + ", the density field multiplying its extinction; its length scales: " + "; ".join(
                f"{R.esc(k)}: mfp {R.fmt(s['mfp'])} m, transport mfp {R.fmt(s['transport_mfp'])} m, diffusion length "
                f"1/σ_tr {R.fmt(s['diffusion_length'])} m, h {R.fmt(s['h'])} m" for k, s in n["scales"].items())
            + ". Fields: uniform (CV 0), lognormal at each CV and correlation length, and the realistic field (the "
              "exponential of a Gaussian field (lognormal) with a Kolmogorov k^−5/3 line spectrum between an outer scale of "
            + f"{R.fmt(st['realistic']['outer_scale_m'])} m and the grid, CV {R.fmt(st['realistic']['cv'])}); CV and "
              "ell are measured on each array (ell horizontally, 1/e of the autocorrelation). " + _reference_words(n)
            + " paper, table and twostream are fed the mean extinction (paper "
            + _paper_words(n.get("paper_params") or {}) + "); effective "
              "the field's CV and ell; column the realisation. Errors are on the channel-mean radiance, <b>net of "
              "the reference's noise</b>: the rms excess sqrt(max(0, mean((m − r)² − var_r)))/mean(r); a method "
              f"<b>holds</b> within {R.fmt(n['tolerance'])} where the squared excess is below "
              f"{R.fmt(n['tolerance'])}² by more than {R.fmt(n['verdict_z'])} of its noise standard errors, "
              "<b>breaks</b> where it is above by as much, and is <b>undecided</b> where the reference cannot tell "
              "(analysis/patchy_score.py). Area means: blocks of "
              f"{R.fmt(st['block_px'])} × {R.fmt(st['block_px'])} px, whose width at the scored pixels' median "
              "distance is given in correlation lengths: where it is not many, the block means are still the "
              "realisation, not the ensemble (only complete blocks of scored pixels count: their number is in the "
              "tables). 'box [periods]': the medium box's width in the field's periods (none for the uniform field); "
              "below 1 the medium holds part of one period, so the realisation rendered is not the field's "
              "statistics (CV and ell are measured on the whole array, not on the part in view), and a verdict "
              "there is one sample; the part in view is smaller still ('block [ell]' says how many correlation "
              "lengths a block spans). Every field is one realisation: a verdict is that realisation's, and at ell "
              "near the transport mean free path and beyond, the density around the eye sets much of the error, so "
              "the verdicts need not fall in CV (where a method breaks at one CV and holds at a higher one, the "
              "text says so). Median |rel| and CIEDE2000 per method are in numbers.json "
              "(<code>patchy_atlas.rows[].score</code>).</p>")
    head = ["field", "engine", "CV", "ell [m]", "ell / mfp", "ell σ_tr", "ell / h", "block [ell]", "box [periods]",
            "scored (px or blocks)", "ref. noise"] + \
        [f"{m} rms" for m in methods] + [f"{m}" for m in methods]
    for kind in st["kinds"]:
        rows = [r for r in n["rows"] if r["view"] == kind]
        for scope, words in SCOPES.items():
            body += f"<h3>{R.esc(kind)}: {R.esc(words)}</h3>"
            body += R.table(head, [_row(r, scope, methods) for r in rows], left=2)
        body += figure_html(ctx, f"patchy_{kind}") + figure_html(ctx, f"patchy_strip_{kind}")
    body += "<p>" + cost_text(n, (getattr(ctx, "numbers", None) or {}).get("shader_cost")) + "</p>"
    return body


def _pt_check(st: dict) -> str:
    c = st["perturbation"].get("check", st)
    return f"{R.fmt(c['passes'])} passes of {R.fmt(c['spp'])} spp"


def _reference_words(n: dict) -> str:
    """Which engine made the references, at what samples, and how it was checked."""
    st = n["settings"]
    film = f"{R.fmt(st['film'])} × {R.fmt(st['film'])} px"
    pt = f"{R.fmt(st['passes'])} passes of {R.fmt(st['spp'])} spp"
    if n.get("reference_engine", "mitsuba") == "mitsuba":
        return f"Each reference is the study's path tracer at {film}, {pt}."
    ps, ck = st["perturbation"], n["check"]
    which = ("every field" if n["reference_engine"] == "perturbation" else
             f"the fields up to CV {R.fmt(ps['max_cv'])} ({ck['n']} of {len(n['rows'])}; the others the study's path "
             f"tracer at {film}, {pt}: the estimator's majorant is the field's maximum, so its cost grows with "
             "the field's peaks; docs/PHYSICS.md 15.13)")
    return (f"References: for {which}, the perturbation estimator (L = L0 + dL, docs/PHYSICS.md 15: the field's mean "
            f"slab plus a walk in the true field; section 1c) at {film}, {R.fmt(ps['passes'])} passes of "
            f"{R.fmt(ps['spp'])} spp, each checked per pixel against the study's path tracer on the same field "
            f"({_pt_check(st)}; z-tests with both images' variances, analysis/agreement.py): of the {ck['n']} checks "
            + ", ".join(f"{R.fmt(c)} {R.esc(v)}" for v, c in ck["verdicts"].items())
            + f" (median χ²/dof ÷ its expectation {R.fmt(ck['chi2_dof_median'])}"
            + ("; disagreeing: " + "; ".join(f"{R.esc(d['view'])} / {R.esc(d['field'])} (χ² {R.fmt(d['chi2_dof'])}, "
                                             f"mean rel. diff. {R.fmt(d['mean_rel_diff'])} ± {R.fmt(d['mean_rel_diff_se'])})"
                                             for d in ck["disagree"]) if ck["disagree"] else "") + ")"
            + _undecided_checks(n) + ". The checks' power is the path tracer's: a mean bias beyond "
            f"{R.fmt(_median_bias_limit(n))} (the median over the checks of the accepted limit) is rejected, a per-pixel "
            "error well below the path tracer's per-pixel noise is not. The 'engine' column says which made each "
            "row's reference.")


def _undecided_checks(n: dict) -> str:
    """The checks that decided nothing (``too few pixels`` or passes), named, with their bias."""
    rows = [r for r in n["rows"] if (r.get("pathtraced") or {}).get("agreement", {}).get("verdict") not in
            (None, "agree", "DISAGREE")]
    out = [f"{R.esc(r['view'])} / {R.esc(r['name'])}: {R.esc(a['verdict'])}, mean rel. diff. {R.fmt(a['mean_rel_diff'])} ± "
           f"{R.fmt(a['mean_rel_diff_se'])}" for r in rows if (a := r["pathtraced"]["agreement"])]
    why = (" (at CV 0 the estimator has almost no noise, so the test's degrees of freedom are the path tracer's alone)"
           if rows and all(r["cv"] < 1e-6 for r in rows) else "")
    return ("; not decided: " + "; ".join(out) + why) if out else ""


def _median_bias_limit(n: dict) -> float:
    ag = [r["pathtraced"]["agreement"] for r in n["rows"] if r.get("pathtraced")]
    return float(np.median([a["bias_limit"] * a["mean_rel_diff_se"] for a in ag]))


def _paper_words(pp: dict) -> str:
    """Where the paper's parameters came from, per view, in words."""
    parts = []
    for kind, rec in pp.items():
        if rec.get("source") == "laws":
            parts.append(f"{R.esc(kind)}: from the study's laws at the mean state ({R.esc(rec['regime'])} regime; "
                         f"lambda {R.fmt(rec['mfp'][0])} m, delta {R.fmt(rec['delta'])} /m, N0 {R.fmt(rec['n0'][0])}"
                         + (f"; outside the laws' domain in {R.esc(', '.join(rec['outside']))}" if rec.get("outside")
                            else "") + "; N0 is the law's layer-top value; where the paper breaks already at CV 0, "
                         "its error is its parameters', and only a change from there would be a patchy signal)")
        else:
            parts.append(f"{R.esc(kind)}: its physical set, lambda the mean free path and delta = 1/lambda "
                         f"({R.esc(rec.get('why', ''))}), off already at CV 0, so only its change from there is "
                         "a patchy signal")
    return ("with " + "; ".join(parts)) if parts else "with its physical parameter set"


def cost_text(n: dict, shader: dict | None = None) -> str:
    """The render cost in words, from the numbers."""
    c = n["converged"]
    engine = {"perturbation": "perturbation estimator", "mixed": "each field's engine"}.get(n.get("reference_engine"),
                                                                                             "path tracer")
    return (f"Render cost of the references ({engine}; process CPU seconds on this machine's two shared cores): "
            + "; ".join(
        f"{R.esc(k)}: {R.fmt(v['cpu_s_median'])} s per reference (median), so a converged reference "
        f"({R.fmt(c['noise'])} median per-pixel noise, {R.fmt(c['side_px'])} × {R.fmt(c['side_px'])} px, noise ~ "
        f"1/sqrt(spp)) would cost {R.fmt(v['converged_cpu_s_median'])} CPU-s (median over the fields; at most "
        f"{R.fmt(v['converged_cpu_s_max'])})"
        + (f"; on the {v['checked']['n']} fields both engines rendered, the estimator {R.fmt(v['checked']['cpu_s'])} "
           f"s at median noise {R.fmt(v['checked']['noise_median'])} against the path tracer's "
           f"{R.fmt(v['checked']['pathtraced_cpu_s'])} s at {R.fmt(v['checked']['pathtraced_noise_median'])}: "
           f"converged, {R.fmt(v['checked']['converged_cpu_s'])} against "
           f"{R.fmt(v['checked']['pathtraced_converged_cpu_s'])} CPU-s (medians over those fields)"
           if v.get("checked") else "") for k, v in n["cost"].items())
        + f"; all {len(n['rows'])} references {R.fmt(n['render_cpu_s'])} CPU-s, {R.fmt(n['render_wall_s'])} s wall"
        + (f", and the {len(checks)} path-traced check renders another {R.fmt(sum(c['cpu_s'] for c in checks))} CPU-s"
           if (checks := [r["pathtraced"] for r in n["rows"] if r.get("pathtraced")]) else "") + ". "
          + ("Some references were reused from an older run without a kept measurement: their seconds are "
             "their headers' wall seconds × threads, more than their CPU seconds on a loaded machine. "
             if "header" in n.get("cost_sources", []) else "")
        + shader_text(shader or {}))


def shader_text(sc: dict) -> str:
    """The patchy methods' cost in a shader (the shader-cost stage, section 9), in words."""
    m = sc.get("methods") or {}
    if not all(k in m for k in PATCHY + ("twostream",)):
        return ("The shader cost of effective and column was not measured in this study (the shader-cost stage "
                "times them only on the patchy atlas's realistic field).")
    return ("In a shader (llvmpipe, section 'Cost in a shader', a trace of the inside view): " + ", ".join(
        f"{k} {R.fmt(m[k]['shader_cost_vs_paper'])} × the paper's cost per pixel" for k in ("twostream",) + PATCHY)
        + f"; effective and column on the realistic field "
          f"({R.esc(' x '.join(map(str, sc['patchy_field']['shape'])))} voxels).")


def _cvs(summ: dict, method: str) -> str:
    parts = []
    for cls, v in summ[method].items():
        if v["breaks_from_cv"] is not None:
            parts.append(f"the realistic field (CV {R.fmt(v['breaks_from_cv'])})" if cls == REALISTIC
                         else f"ell {R.esc(cls)} at CV {R.fmt(v['breaks_from_cv'])}"
                         + (f" (holds again at CV {R.fmt(v['holds_to_cv'])})"
                            if v.get("holds_to_cv") is not None and v["holds_to_cv"] > v["breaks_from_cv"] else ""))
    return ", ".join(parts)


def _counts(scope: dict, m: str) -> str:
    """``"2 below / 1 above of 10"``: fields where ``m`` is clearly below / above twostream."""
    b = scope["better_than_twostream"][m]
    return f"{R.fmt(b['n'])} below / {R.fmt(b['worse'])} above of {R.fmt(b['of'])}"


def patchy_sentence(n: dict) -> str:
    """The glance's sentence: where the mean-fed methods break per pixel (inside view, or the
    first), whether effective and column hold there, and the cost."""
    kind = "inside" if "inside" in n["settings"]["kinds"] else n["settings"]["kinds"][0]
    summ = n["summary"][kind]
    broke = {m: _cvs(summ["pixel"], m) for m in ("paper", "table", "twostream")}
    out = (f"Patchy haze ({R.esc(kind)}, per pixel, errors net of the reference's noise, tolerance "
           f"{R.fmt(n['tolerance'])}, mean extinction as input): ")
    out += "; ".join((f"{m} breaks already at CV 0 (its error there is its parameters', not patchiness': its "
                      "patchy verdicts say nothing)" if summ["uniform"].get(m) == "breaks" else
                      (f"{m} breaks {b}" if b else f"{m} breaks in no decided bin")
                      + (f" (at CV 0: {summ['uniform'][m]})" if summ["uniform"].get(m) else ""))
                     for m, b in broke.items())
    blocks = next((r["score"]["blocks"] for r in n["rows"] if r["view"] == kind), None)
    helped = []
    for m in PATCHY:
        b = summ["pixel"]["better_than_twostream"][m]
        worse = [cls for cls, v in summ["pixel"][m].items() if cls != "better_than_twostream"
                 and v["n_breaks"] > summ["pixel"]["twostream"][cls]["n_breaks"]]
        others = "; ".join(f"{R.esc(k)}: per pixel {_counts(t['pixel'], m)}, on block means {_counts(t['area'], m)}"
                           for k, t in n["summary"].items() if k != kind)
        helped.append(f"{m}'s error is clearly below twostream's on {R.fmt(b['n'])} and above it on "
                      f"{R.fmt(b['worse'])} of {R.fmt(b['of'])} patchy fields, the rest within the reference's "
                      f"noise (on block means, {R.fmt(blocks)} blocks a field, {_counts(summ['area'], m)}"
                      + (f"; {others}" if others else "") + ")"
                      + (f", and it breaks more often at ell {R.esc(', '.join(worse))}" if worse else ""))
    area = _cvs(summ["area"], "twostream")
    out += "; " + "; ".join(helped) + (f"; on block means twostream breaks {area}" if area else
                                       "; on block means twostream breaks in no decided bin")
    c = n["cost"][kind]
    ck = c.get("checked")
    out += (f". A reference here costs {R.fmt(c['cpu_s_median'])} CPU-s (median over the fields, each its engine's); "
            f"a converged one ({R.fmt(n['converged']['noise'])} noise, {R.fmt(n['converged']['side_px'])}² px) "
            f"{R.fmt(c['converged_cpu_s_median'])} CPU-s"
            + (f"; on the {ck['n']} fields up to CV {R.fmt(n['settings']['perturbation']['max_cv'])} the perturbation "
               f"estimator's converged reference costs {R.fmt(ck['converged_cpu_s'])} CPU-s against the path tracer's "
               f"{R.fmt(ck['pathtraced_converged_cpu_s'])}" if ck and "max_cv" in n["settings"].get("perturbation", {})
               else "") + " (section 4b).")
    return out


def patchy_limits(n: dict | None) -> str:
    """Section 9's pointer to where the shipped uses stop: per view, where table and twostream
    break per pixel in patchy haze and how often effective / column beat twostream (the
    patchy-haze atlas, section 4b); empty without the atlas."""
    if not n:
        return ""
    parts = []
    for kind, summ in n["summary"].items():
        px = summ["pixel"]
        breaks = "; ".join(f"{m} breaks {_cvs(px, m) or 'in no decided bin'}" for m in ("table", "twostream"))
        better = ", ".join(f"{m} {_counts(px, m)}" for m in PATCHY)
        parts.append(f"{R.esc(kind)}: {breaks} (clearly below / above twostream, of the patchy fields: {better})")
    return ("<p><b>Limits in patchy haze.</b> The uses above were chosen on horizontally uniform layers. With the "
            f"mean extinction as input, per pixel against the realisation rendered (tolerance "
            f"{R.fmt(n['tolerance'])}, net of the reference's noise; section 4b): " + "; ".join(parts)
            + ".</p>")

