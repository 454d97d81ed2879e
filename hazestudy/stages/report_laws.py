"""The report's section on the laws across haze states (issue 20), from ``numbers["laws"]``
only (written by :mod:`hazestudy.stages.laws`)."""

from __future__ import annotations

from analysis import report as R

from .context import Context
from .report_util import figure_html

#: The methods of the per-state error table, in its order, with their names in the report.
METHOD_NAMES = {"paper_fit": "paper, its own per-state fit", "paper_law": "paper, parameters from the laws (in sample)",
                "paper_law_heldout": "paper, parameters from the laws fitted without the state (held out)",
                "paper_physical": "paper, its own guess (λ = 1/σ_t, δ = 1/λ, N0 = W)",
                "paper_joint": "paper, the joint calibration's set (λ, δ as fitted; N0 by the white)",
                "table": "table (corrected, no parameters)", "twostream": "twostream (corrected, no parameters)"}
TARGET_NAMES = {"log_mfp_ratio": "log(λ_fit / λ)", "log_delta_lambda": "log(δ λ)",
                "log_n0_over_white": "log(N0 / W)", "log_n_eye_over_white": "log(N(z_eye) / W)"}


def _compare_html(regime: str, summary: dict) -> str:
    """One sentence: the laws' held-out error on this regime's states against the one joint
    set and the paper's own guess on the same states (medians of the per-state medians)."""
    med = {k: (summary.get(k) or {}).get("median_of_medians") for k in ("paper_law_heldout", "paper_joint",
                                                                          "paper_physical", "twostream")}
    if med["paper_law_heldout"] is None or med["paper_joint"] is None:
        return ""
    law, joint, guess = med["paper_law_heldout"], med["paper_joint"], med["paper_physical"]
    worse = [name for name, v in (("the one joint set", joint), ("the paper's own guess", guess))
             if v is not None and law > v]
    text = (f"<p>On these states the laws' parameters, held out, give the paper's method a median CIEDE2000 of "
            f"{R.fmt(law)}, against {R.fmt(joint)} with the one joint set"
            + (f" and {R.fmt(guess)} with the paper's own guess" if guess is not None else "") + ": ")
    text += (f"<b>the laws do worse than {' and than '.join(worse)}</b> for the eye {R.esc(regime)}; they are no "
             f"basis for a shipped rule here" if worse else "the laws do better than both")
    if med["twostream"] is not None:
        text += f" (twostream, which needs no parameters: {R.fmt(med['twostream'])})"
    return text + ".</p>"


def _law_text(law: dict) -> str:
    if law.get("form") == "loglinear":
        return " ".join(f"{c:+.3g}" + ("" if f == "one" else f"·{f}") for f, c in zip(law["features"], law["coef"]))
    if law.get("form") == "table":
        return "table over " + " × ".join(f"{a['feature']} ({len(a['values'])} nodes)" for a in law["axes"])
    if law.get("form") == "derived":
        return law["expression"]
    return law.get("note", "no law")


def laws_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section: the laws, their residuals, and the model's error from them against per-state fits."""
    doc = n.get("laws")
    if not doc:
        return ("laws", "8b. Laws across haze states", "<p>This study has no <code>laws:</code> block: no laws were "
                                                   "fitted.</p>")
    d, cost, st = doc["design"], doc["cost"], doc["settings"]
    box = "; ".join(f"<b>{R.esc(r)}</b>: " + ", ".join(f"{R.esc(k)} {v[0]:g}–{v[1]:g} ({R.esc(v[2])})"
                                                       for k, v in b.items()) for r, b in d["box"].items())
    views = "; ".join(f"{R.esc(r)}: <code>{R.esc(v['kind'])}</code> at view elevation {v['view_elevation']:g}°, "
                      f"no panels" for r, v in d["views"].items())
    ts = cost.get("task_s") or {}
    body = (f"<p>{d['n_states']} haze states ({d['states_per_regime']} per regime), a {R.esc(d['method'])}, seed "
            f"{d['seed']}, over {box} (the inside eye depth capped at {d['eye_depth_cap_of_tau']:g} of the layer's "
            f"optical thickness; layer top {d['layer_top_m']:g} m, λ = h / τ). Views: {views}; "
            f"{d['image']['width']}×{d['image']['height']} px, {R.esc(d['reference'])}. Cost: "
            f"{R.fmt(cost['render_s'])} s of renders, {R.fmt(ts.get('fit_s'))} s of per-state MAP fits and Fisher "
            f"information ({st['max_pixels']} pixels a state)"
            + "".join(f", {R.fmt(v)} s for {R.esc(k[:-2])}" for k, v in ts.items() if k != "fit_s")
            + f"; this run's stage took {R.fmt(cost['stage_wall_s'])} s (cached work reused).</p>"
            f"<p>Each state is fitted at its MAP with the calibration's likelihood and display model; its Fisher "
            f"information there (Laplace, the priors' precision added) says which directions of (log λ_fit, "
            f"log δ, log N0) it pins: a direction with sd below {st['id_sd']:g} (log units) is identified; a "
            f"parameter at a prior bound counts as unidentified. The laws are fitted to those directions only "
            f"(generalised least squares, one scatter between states by maximum likelihood), so a state where λ "
            f"and δ are degenerate contributes their combination and no point estimate on a bound enters. "
            f"Features: forward selection over {', '.join(R.esc(c) for c in st['candidates']['inside'])} "
            f"(inside; above: eye height instead of depth), up to {st['max_features']} a target, by the "
            f"{st['folds']}-fold held-out rms over states. A law <i>holds</i> when its held-out rms is at most "
            f"{st['holds_rms']:g} (log units); where not, a table over its first one or two features is tried and "
            f"kept if it does better held out. {R.esc(doc['a_note'][0].upper() + doc['a_note'][1:])}.</p>")
    for regime, r in doc["regimes"].items():
        body += f"<h3>Eye {R.esc(regime)} ({r['n_states']} states)</h3>"
        body += ("<p>Identified alone: " + ", ".join(f"{TARGET_NAMES[t]} at {k}" for t, k in r["identified"].items())
                 + f" states; λ–δ degenerate (|ρ| > {st['degenerate_rho']:g}) at {r['degenerate_states']}; "
                 f"{r['n_directions']} identified directions in all. Scatter of the laws between states "
                 f"{R.fmt(r['scatter_sd'])}; rms over the identified directions {R.fmt(r['direction_rms'])} in "
                 f"sample, {R.fmt(r['heldout_direction_rms'])} held out.</p>")
        rows = []
        for t, law in r["targets"].items():
            alt = law.get("alternative") or {}
            rows.append([TARGET_NAMES.get(t, t), law.get("form"), R.esc(_law_text(law)), law.get("residual_rms"),
                         law.get("heldout_rms"), law.get("holds"), law.get("n_states"),
                         R.esc(f"{alt.get('form')}: {R.fmt(alt.get('heldout_rms'))}") if alt else "—"])
        body += R.table(["target", "form", "law", "rms in sample", "rms held out", "holds", "states identifying it",
                         "the other form, held out"], rows, left=3)
        er = [[METHOD_NAMES.get(m, m), s["median_of_medians"], s["median_of_p90"], s["worst_p90"], s["n_states"]]
              for m, s in r["error_summary"].items() if s]
        body += ("<p>CIEDE2000 of the displayed image over the pixels whose path enters the haze (the evaluation's "
                 "display model), per state; over the states:</p>"
                 + R.table(["method", "median of the per-state medians", "median of the per-state p90",
                            "worst p90", "states"], er))
        body += _compare_html(regime, r["error_summary"])
        q = r.get("delta_over_sigma_tr")
        if q:
            body += (f"<p>δ / σ_tr at the {q['n']} states that identify δ alone: {R.fmt(q['min'])} to "
                     f"{R.fmt(q['max'])} (median {R.fmt(q['median'])}).</p>")
    cal = ((n.get("calibration") or {}).get("joint") or {}).get("physical") or {}
    probes = [v.get("delta_over_sigma_tr") for v in (n.get("light_profile") or {}).values()
              if isinstance(v, dict) and v.get("delta_over_sigma_tr") is not None]
    if cal.get("ratio_delta_to_sigma_tr") is not None or probes:
        body += ("<p>Beside the per-case figures of this study: the joint calibration's δ / σ_tr "
                 f"{R.fmt(cal.get('ratio_delta_to_sigma_tr'))}"
                 + (f"; per probe {R.fmt(min(probes))} to {R.fmt(max(probes))} (fit (i) of section 7: the "
                    f"probe's radiance with the direct sun, all depths; the recommended section's per-probe "
                    f"figures are fit (iii), the diffuse field in the asymptotic regime)" if probes else "")
                 + ". Those are single cases; the laws above and their held-out errors say how far one δ / σ_tr "
                   "transfers across haze states.</p>")
    body += figure_html(ctx, "laws_residuals")
    body += "<p class=small>All of it, per state (scene parameters, variables, fit, errors): results/laws.json.</p>"
    return ("laws", "8b. Laws across haze states", body)
