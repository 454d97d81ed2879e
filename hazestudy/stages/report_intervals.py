"""Report section 2c: what the calibration's intervals mean (the correlated misfit, the
coverage check), the held-out errors, the fits per viewing regime, and the path-traced
per-scene fits beside the discrete-ordinates ones. Every number is the pipeline's."""

from __future__ import annotations

import math

import numpy as np

from analysis import figures, report as R
from analysis.calibration.coverage import verdict as coverage_verdict
from analysis.calibration.recalibration import minimum_passing, nominal, score
from analysis.calibration.settings import CAL_MAX_STEPS, CAL_N_TAU

from hazestudy.infra import paths
from .context import Context
from .coverage import held_out_levels, miss_chance, outside_domain, study_fits
from .parameters import near_prior_bound


def _mfp_name(params: dict) -> str | None:
    return "mfp" if "mfp" in params else ("mfp_g" if "mfp_g" in params else None)


def _span(v: dict | None, lo: str = "p16", hi: str = "p84") -> str:
    return f"{R.fmt(v.get(lo))} – {R.fmt(v.get(hi))}" if v else "—"


def _rho(fit: dict, a: str, b: str):
    c = fit.get("correlation") or {}
    names = c.get("names") or []
    if a in names and b in names:
        return c["matrix"][names.index(a)][names.index(b)]
    return None


def misfit_html(cal: dict) -> str:
    """The tempering of each fit's terms (correlation length, n_eff, weight)."""
    rows = []
    fits = list((cal.get("scenes") or {}).items()) + ([("joint", cal["joint"])] if (cal.get("joint") or {}).get(
        "misfit") else [])
    for name, fit in fits:
        per = ((fit or {}).get("misfit") or {}).get("per_dataset") or {}
        for key, kinds in per.items():
            for kind, r in kinds.items():
                rows.append([name, key if name == "joint" else "", kind, r["n_used"], r["n_valid"],
                             r["correlation_length_px"], r["n_eff"], r["weight"]])
    if not rows:
        return "<p>The fits treat the pixels as independent (misfit model 'independent').</p>"
    note = next(((f or {}).get("misfit") or {}).get("note", "") for _, f in fits)
    return ("<h3>The correlated misfit: effective sample sizes</h3>"
            + R.table(["fit", "scene", "term", "pixels used", "valid pixels", "correlation length [px]", "n_eff",
                       "tempering n_eff / n_used"], rows, left=3)
            + f"<p class=small>{R.esc(note)}. A weight w widens every interval by 1/sqrt(w).</p>")


def coverage_html(cov: dict | None) -> str:
    """The coverage of the 68 % and 95 % intervals, old and new likelihood, with binomial errors."""
    if not cov:
        return "<p>No coverage check in this study (calibration setting coverage_replicates).</p>"
    rows, classes = [], []
    for model, label in (("independent", "independent pixels"), ("tempered", "tempered by n_eff")):
        for name, levels in cov["coverage"][model].items():
            rows.append([label, name, levels["68"]["p"], levels["68"]["se"], levels["95"]["p"], levels["95"]["se"],
                         cov["rms_error_over_sd"][model][name]])
            # the shipped intervals' rule: within two binomial standard errors of the nominal level
            ok = all(coverage_verdict(levels[k]["p"], nominal, cov["n_replicates"]) == "pass"
                     for k, nominal in cov["nominal"].items())
            classes.append("good" if ok else "bad")
    emc = cov.get("emcee_check") or []
    emc_txt = ""
    if emc:
        same = [e for e in emc if not e.get("fixed") and not e.get("not_identified")]
        ratios = [v for e in same for v in e["width_ratio"].values() if v is not None]
        emc_txt = (f" On {len(emc)} of the replicates the full emcee fit (tempered) was run as well"
                   + (f"; where it fitted all three parameters ({len(same)} of them) the half-width of its 16–84 % "
                      f"interval over the Laplace sd ranges {R.fmt(min(ratios))}–{R.fmt(max(ratios))} over lambda, "
                      f"delta, N0" if ratios else "")
                   + (f"; on {len(emc) - len(same)} the tempered Fisher information at the MAP left a parameter "
                      f"not identified (sampled, not fixed, and flagged; no comparable width): "
                      f"{R.esc(_unidentified_sets(emc))}" if len(same) < len(emc) else "")
                   + f". {_convergence(emc)}")
    src = (f"the real relative residual fields of the study's references at their MAP "
           f"({R.esc(', '.join(cov.get('fields_from') or []))}), decimated to the replicate's size, randomly "
           f"flipped, transposed and circularly shifted" if cov["mechanism"] == "study" else
           f"an exponential-kernel Gaussian random field of correlation length {R.fmt(cov['length_px'])} px")
    return ("<h3>Coverage of the intervals under a correlated misfit with a known answer</h3>"
            + f"<p>{cov['n_replicates']} synthetic {R.esc(cov['kind'])} images "
              f"({cov['shape'][0]}x{cov['shape'][1]} px, {cov['max_pixels']} pixels used) of the paper's model at "
              f"known parameters times (1 + {R.fmt(cov['amplitude'])} f), f {src}, plus "
              f"{R.fmt(cov['rel_noise'])} relative independent noise; MAP and Laplace intervals (sampled log "
              f"coordinates), independent pixels against the likelihood tempered by the effective sample size "
              f"measured at the MAP (median weight {R.fmt(cov['median_weight'])}, median correlation length "
              f"{R.fmt(cov['median_correlation_length_px'])} px). Coverage with its binomial standard error; "
              f"nominal {R.fmt(cov['nominal']['68'])} (MAP ± 1 sd) and {R.fmt(cov['nominal']['95'])}. The last column is the RMS of (MAP − truth) / sd (1 for honest "
              f"intervals). Cost {R.fmt(cov['wall_time_s'])} s.{emc_txt}</p>"
            + R.table(["likelihood", "parameter", "68 % coverage", "± (binomial)", "95 % coverage", "± (binomial)",
                       "RMS error / sd"], rows, classes=classes, left=2)
            + _per_source_html(cov) + _emcee_coverage_html(cov)
            + f"<p class=small>Which parameter is covered: {R.esc(cov['covered_parameter'])}"
            + (f"; here pseudo_true_offset = {R.fmt(cov['pseudo_true_offset'])}" if cov.get("pseudo_true_offset") is not None
               else "") + ".</p>")


def _unidentified_sets(emc: list) -> str:
    """``"n0 in 5 fits, delta in 4, delta and mfp in 1"``: the sets of parameters the Fisher rule
    found not identified (sampled, not fixed), with how many of the fits had each set."""
    counts = {}
    for e in emc:
        if e.get("not_identified"):
            key = " and ".join(sorted(e["not_identified"]))
            counts[key] = counts.get(key, 0) + 1
    items = sorted(counts.items(), key=lambda kv: -kv[1])
    return ", ".join(f"{k} in {c}" + (" fits" if i == 0 else "") for i, (k, c) in enumerate(items))


def _convergence(emc: list) -> str:
    """How many of the emcee chains converged (each run to its stated number of
    autocorrelation times, extended up to a hard cap), and their median length in tau."""
    conv = sum(bool(e["converged"]) for e in emc)
    n_tau = [e["n_tau"] for e in emc if e.get("n_tau") is not None]
    return (f"{conv} of {len(emc)} chains converged (run to {CAL_N_TAU:g} autocorrelation times, at most "
            f"{CAL_MAX_STEPS} steps, in the coordinate log N0 − D delta that straightens the N0–delta ridge, D from "
            f"the Laplace covariance: analysis/calibration/sampling.py RidgeShear)"
            + (f" (median chain length {R.fmt(float(np.median(n_tau)))} autocorrelation times)" if n_tau else "")
            + ("; an unconverged chain's quantiles are those of the chain as it stopped." if conv < len(emc) else "."))


def _cell(level: dict, nominal: float, n: int) -> str:
    """A coverage cell: the coverage and its verdict (:func:`analysis.calibration.coverage.verdict`)."""
    v = coverage_verdict(level["p"], nominal, n)
    return f"{R.fmt(level['p'])} ({'pass' if v == 'pass' else v})"


def _identified_only(emc: dict) -> str:
    """The posterior's own intervals' coverage over the fits where each parameter was identified, with
    its verdict (``emcee_coverage.identified_only``, computed by the coverage check)."""
    return "; ".join(f"{name} " + ", ".join(f"{R.fmt(t[lv]['p'])} at {lv} % ({t[lv]['verdict']})" for lv in ("68", "95"))
                     + f" over {t['68']['n']} fits" for name, t in (emc.get("identified_only") or {}).items())


def _ridge_light(emc: dict) -> str:
    """The sentence on the coverage of the light at the ridge's depth (``emcee_coverage.ridge_light``)."""
    r = emc.get("ridge_light")
    if not r:
        return ""
    return (f" <b>The combination the pixels fix</b>, the light at the ridge's depth D, N0 exp(−delta D) (eq. (6) at "
            f"dz = D; D from the Laplace covariance of each fit, median {R.fmt(r['median_depth_m'])} m; in "
            f"calibration.json as <code>ridge_light</code>), its posterior's own 16–84 % and 2.5–97.5 % intervals "
            f"cover {R.fmt(r['68']['p'])} "
            f"({r['68']['verdict']}) and {R.fmt(r['95']['p'])} ({r['95']['verdict']}) over the "
            f"{r['68']['n']} fits that had a ridge (synthetic images of the inside scene: their D is not the joint "
            f"fit's, whose ridge light is in the recommended table).")


_VERDICT_TEXT = {"pass": "within two binomial errors of nominal", "under-covers": "UNDER-COVERS",
                 "over-covers": "over-covers"}


def _emcee_coverage_html(cov: dict) -> str:
    """The coverage of the posterior's own intervals (emcee quantiles) over the replicates
    fitted in full, beside the Laplace check, with each cell's verdict (the rule of
    :func:`analysis.calibration.coverage.verdict`), overall and per source field."""
    emc = cov.get("emcee_coverage")
    if not emc:
        return ""
    rows, classes = [], []
    for name, levels in emc["coverage"].items():
        lap = cov["coverage"]["tempered"][name]
        rows.append([name, (emc.get("not_identified") or {}).get(name, 0),
                     levels["68"]["p"], levels["68"]["se"], lap["68"]["p"], levels["95"]["p"], levels["95"]["se"],
                     lap["95"]["p"], "; ".join(f"{lv} %: {_VERDICT_TEXT.get(levels[lv].get('verdict'), '—')}"
                                               for lv in ("68", "95"))])
        classes.append("bad" if any(levels[lv].get("verdict") == "under-covers" for lv in levels) else "good")
    low = [f"{name} ({', '.join(lv + ' %' for lv, v in emc['coverage'][name].items() if v.get('verdict') == 'under-covers')})"
           for name in emc["coverage"] if any(v.get("verdict") == "under-covers" for v in emc["coverage"][name].values())]
    high = [f"{name} ({', '.join(lv + ' %' for lv, v in emc['coverage'][name].items() if v.get('verdict') == 'over-covers')})"
            for name in emc["coverage"] if any(v.get("verdict") == "over-covers" for v in emc["coverage"][name].values())]
    checks = cov.get("emcee_check") or []
    unident = _unidentified_sets(checks)
    per = emc.get("per_source") or {}
    per_rows = [[src, t["n"], t["converged"]] + [_cell(t["coverage"][n][lv], cov["nominal"][lv], t["n"])
                                                 for lv in ("68", "95") for n in t["coverage"]]
                for src, t in per.items()]
    per_cls = ["bad" if any(coverage_verdict(v["p"], cov["nominal"][lv], t["n"]) == "under-covers"
                            for d in t["coverage"].values() for lv, v in d.items()) else "good" for t in per.values()]
    ships = ("what it ships is recalibrated on these fits: below the exponential-kernel check"
             if cov.get("mechanism") == "study" else
             "the intervals it ships, recalibrated on the study fields' check, are scored on these fits below")
    return ("<p><b>The posterior's own intervals.</b> The check above scores MAP ± Laplace sd; the "
            f"calibration's posterior has emcee's 16–84 % and 2.5–97.5 % quantiles ({ships}). On the first "
            f"{emc['n']} replicates the "
            "full fit was run. A parameter whose Laplace sd at the MAP exceeds half its prior's is not fixed but "
            "flagged not identified and sampled with the others"
            + (f" ({R.esc(unident)})" if unident else " (none here)")
            + "; the flag says the curvature at the MAP is weak, not that the interval is the prior's: emcee's "
              "interval can still be much narrower than the prior"
            + (f". Over the fits where each parameter was identified: {R.esc(_identified_only(emc))}"
               if unident else "") + f". {_convergence(checks) if checks else ''}" + _ridge_light(emc) + " "
            + "Verdict per parameter and level: the nominal level within two binomial standard errors of it "
              "(sqrt(q (1 − q) / n), q nominal) passes. "
            + (f"<b>The posterior's own intervals under-cover (over all the fits): {R.esc('; '.join(low))}.</b>"
               if low else "<b>No posterior interval under-covers.</b>")
            + (f" Over-covering (wider than needed): {R.esc('; '.join(high))}." if high else "")
            + f" The Laplace columns are over all {cov['n_replicates']} replicates, the emcee ones over the first "
              f"{emc['n']}.</p>"
            + R.table(["parameter", "fits where not identified", "emcee 68 %", "± (binomial, at the observed p)", "Laplace 68 % (all)",
                       "emcee 95 %", "± (binomial, at the observed p)", "Laplace 95 % (all)", "verdict"], rows, classes=classes, left=1)
            + (("<p class=small>The posterior's own intervals split by the study field each replicate's misfit came from "
                "(coverage, and in brackets its verdict by the same rule with that field's replicates; few "
                "replicates per field).</p>"
                + R.table(["misfit from", "replicates", "converged"]
                          + [f"{n} {lv} %" for lv in ("68", "95") for n in emc["coverage"]], per_rows,
                          classes=per_cls, left=1)) if per_rows else ""))


_QUANTITY = {"mfp": "lambda", "delta": "delta", "n0": "N0", "ridge": "ridge light N0 exp(−delta D)"}


def _confidence(own: dict) -> str:
    """Where the check finds the posterior's own interval about the MAP overconfident or
    underconfident: its coverage at the nominal probability over the check's fits
    (``recalibrated.own_about_map``), by the coverage verdict, per quantity and level."""
    said = {"under-covers": [], "over-covers": [], "pass": []}
    for q, t in own.items():
        for lv in ("68", "95"):
            said.setdefault(t[lv]["verdict"], []).append(f"{_QUANTITY.get(q, q)} at {lv} % ({R.fmt(t[lv]['p'])})")
    return ("Over the check's fits the posterior's own interval about the MAP at the nominal probability covers "
            "less than nominal by more than two binomial errors (overconfident) for "
            + (", ".join(said["under-covers"]) or "nothing") + "; more (underconfident) for "
            + (", ".join(said["over-covers"]) or "nothing") + "; within them for "
            + (", ".join(said["pass"]) or "nothing") + ".")


def recalibrated_html(cov: dict | None, kernels: list | None, fits: dict | None = None) -> str:
    """The intervals the calibration ships: the posterior's at the levels recalibrated on the
    coverage check's emcee fits (``emcee_coverage.recalibrated``); the procedure scored held
    out by field (levels re-set without each field's fits), the shipped levels on the
    exponential-kernel fits no level saw (``coverage_kernels``' ``recalibrated_coverage``), each
    cell with its verdict; and which of the study's ``fits`` ({key: fit}) lie outside the
    domain the levels were set on (:func:`outside_domain`)."""
    rec = ((cov or {}).get("emcee_coverage") or {}).get("recalibrated")
    if not rec:
        return ("<p><b>No recalibration</b>: this study's coverage check fitted no replicate by emcee "
                "(calibration setting coverage_emcee_checks), so the calibration ships the posterior's own "
                "quantiles.</p>")
    held = (rec.get("held_out") or {}).get("pooled") or {}
    kern = [k for k in kernels or [] if k.get("recalibrated_coverage")]
    field_levels = held_out_levels(cov)
    rows, classes = [], []
    for q, t in rec["levels"].items():
        cells = [_QUANTITY.get(q, q), t["68"]["n"]]
        cells += [R.fmt(t[lv]["c"]) + ("" if t[lv]["reachable"] else " (too few fits: the whole sampled range)")
                  for lv in ("68", "95")]
        verdicts = []
        for table in [held] + [k["recalibrated_coverage"] for k in kern]:
            for lv in ("68", "95"):
                c = (table.get(q) or {}).get(lv)
                cells.append((f"{R.fmt(c['p'])}" + (f" ± {R.fmt(c['se'])}" if 0 < c["p"] < 1 else "")
                              + f" ({c['verdict']}, {c['n']} fits)") if c else "—")
                if c:
                    verdicts.append(c["verdict"])
        rows.append(cells)
        classes.append("bad" if "under-covers" in verdicts else "warn" if "over-covers" in verdicts else "good")
    heads = ["quantity", "check fits", "level shipped as 68 %", "level shipped as 95 %",
             "procedure held out by field: 68 %", "procedure held out by field: 95 %"]
    heads += [f"shipped levels, exponential kernel {R.fmt(k['length_px'])} px: {lv} %" for k in kern for lv in ("68", "95")]
    bad = [r[0] for r, c in zip(rows, classes) if c == "bad"]
    per_field, field_low, cells, expected = _held_out_per_field((rec.get("held_out") or {}).get("per_source") or {},
                                                                field_levels)
    whole = _whole_range(cov, field_levels)
    return ("<h3>The intervals the calibration ships: recalibrated on the check</h3>"
            "<p>The emcee fits of the check above know the answer, so they measure how often the posterior's own "
            "intervals hold it. " + _confidence(rec.get("own_about_map") or {}) + " The "
            "interval a fit ships holds its MAP and splits its posterior probability c on either side in "
            "proportion to the posterior's mass there: with m the MAP's place in the posterior (its CDF), from "
            "the quantile m (1 − c) to the quantile m + c (1 − m) (for a symmetric posterior the central "
            "interval; a skewed one's central interval can leave out its own mode). For each quantity and fit, "
            "its score is the smallest c whose interval holds the known answer. The level shipped for a nominal "
            "probability q is the split-conformal quantile of those scores, the ceil(q (n + 1))-th smallest of "
            "the n fits' (for a new fit exchangeable with the check's it covers with probability at least q; of the "
            "study's fits only those within the check's problem, listed below, can be taken as such); "
            "every fit of the discrete-ordinates calibration then ships its interval of that probability "
            "(<code>calibrated</code> beside each parameter's posterior quantiles in calibration.json, and "
            "recommended.json; the path-traced calibration runs no check and ships none). In-sample the "
            "coverage at the levels is at least q by construction, so two checks are held out. The procedure, "
            "by field: each study field's fits scored at levels re-set, by the same rule, on the other fields' "
            "fits (these re-set levels are not the shipped ones). The shipped levels themselves: on "
            + (f"the first {len(kern[0]['emcee_check'])} replicates of each "
               "exponential-kernel check above fitted by emcee, a mechanism no level saw. " if kern else
               "no fits (no exponential-kernel check fitted by emcee in this study). ")
            + "The assumption: the study's fits are as over- or under-confident as the check's synthetic inside "
              "fits; the held-out scores test that across fields and mechanisms, not across geometries. "
            + (f"<b>Pooled over the fields, and on the kernels, the intervals under-cover for "
               f"{R.esc(', '.join(bad))}.</b>" if bad else
               "<b>Pooled over the fields, and on the kernels, no interval under-covers.</b>")
            + (f" <b>Each field on its own</b> (few fits each): under-covered in {len(field_low)} of {cells} cells, "
               f"{R.esc('; '.join(field_low))} (cells covering at exactly the nominal probability would be called "
               f"under-covering {R.fmt(expected)} times in {cells} by chance: binomial, the cells taken as independent, "
               "though delta's and N0's move together)." if field_low else
               f" Each field on its own: none of {cells} cells under-covers (few fits each).")
            + whole + _kernel_over(kern)
            + f" {_power(rec, kern)} Rule: {R.esc(rec['rule'])}.</p>"
            + R.table(heads, rows, classes=classes, left=1)
            + "<p class=small>± : the binomial standard error at the observed coverage; the verdict uses the one at "
              "the nominal probability.</p>"
            + per_field
            + _domain(cov, fits or {}))





def _whole_range(cov: dict, field_levels: dict) -> str:
    """A sentence on the held-out cells whose re-set level is 1 (the whole sampled range: a
    fit's truth below or above every sample sets it): they cover by construction, no test."""
    hits = []
    for field, table in field_levels.items():
        for q, per in table.items():
            for lv, c in per.items():
                if c["c"] >= 1.0:
                    n = sum(1 for x in cov["emcee_check"] if cov["source_names"][x["source"]] == field
                            and score(x, q) is not None)
                    hits.append(f"{_QUANTITY.get(q, q)} {lv} % with the {field} field held out ({n} fits)")
    return (" <b>Not a test</b>: where the re-set level is 1, the whole sampled range, its held-out fits cover "
            "by construction (" + "; ".join(hits) + "); they are counted in the pooled column."
            if hits else "")


def _domain(cov: dict, fits: dict) -> str:
    """Where the levels were set (the check's emcee fits: how many, their problem, converged,
    where each parameter was not identified) and which of the study's fits lie outside that."""
    emc = cov.get("emcee_coverage") or {}
    n, conv, ni = emc.get("n", 0), emc.get("converged", 0), emc.get("not_identified") or {}
    truth = cov.get("truth") or {}
    shape = cov.get("shape") or []
    out = [(k, outside_domain(k, f, cov)) for k, f in fits.items()]
    return ("<p class=small><b>Where the levels were set, and where they are untested.</b> On "
            f"{n} single-scene emcee fits of the check's synthetic {R.esc(str(cov.get('kind')))} images"
            + (f" ({'x'.join(str(x) for x in shape)} px, at most {cov.get('max_pixels')} pixels fitted)" if shape else "")
            + (", one true set (" + ", ".join(f"{_QUANTITY.get(q, q)} {R.fmt(v)}" for q, v in truth.items()) + ")"
               if truth else "")
            + f"; {conv} of their chains converged; "
            + ("not identified: " + ", ".join(f"{_QUANTITY.get(q, q)} in {k}" for q, k in ni.items() if k) + ". "
               if any(ni.values()) else "every parameter identified in every fit. ")
            + "Every study fit ships intervals at these levels; where it differs from that problem they are "
              "applied, untested: "
            + ("; ".join(f"<b>{R.esc(k)}</b> ({R.esc(', '.join(w))})" for k, w in out if w) or "none")
            + (" (within it on these counts: " + ", ".join(R.esc(k) for k, w in out if not w) + ")"
               if any(not w for _, w in out) else "")
            + ". Not compared: the image size and the true parameters, one set in the check.</p>")


def _held_out_per_field(per_source: dict, field_levels: dict) -> tuple[str, list, int, float]:
    """The leave-one-field-out coverage split by the field left out (a table, each cell with
    the re-set level it was scored at), the ``field (quantity level %)`` entries that
    under-cover, the number of cells that test anything, and how many of them would be called
    under-covering by chance (:func:`.coverage.miss_chance`)."""
    if not per_source:
        return "", [], 0, 0.0
    rows, classes, low, cells_n, expected = [], [], [], 0, 0.0
    quantities = list(next(iter(per_source.values())))
    for field, t in per_source.items():
        cells, verdicts = [field], []
        for q in quantities:
            for lv in ("68", "95"):
                c = (t.get(q) or {}).get(lv)
                c_lv = ((field_levels.get(field) or {}).get(q) or {}).get(lv)
                whole = c_lv is not None and c_lv["c"] >= 1.0
                top = c_lv is not None and c_lv["k"] == c_lv["n"]
                cells.append((f"{R.fmt(c['p'])} (" + ("not a test: level 1" if whole else
                                                     f"{c['verdict']}, level {R.fmt(c_lv['c'])}"
                                                     + (" = the largest score" if top else "") if c_lv else c["verdict"])
                              + f", {c['n']})") if c else "—")
                if c and not whole:
                    cells_n += 1
                    expected += miss_chance(lv, c["n"])
                    verdicts.append(c["verdict"])
                    if c["verdict"] == "under-covers":
                        low.append(f"{_QUANTITY.get(q, q)} {lv} % with the {field} field's misfit held out: "
                                   f"{R.fmt(c['p'])} of {c['n']} fits at the re-set level {R.fmt(c_lv['c']) if c_lv else '?'}")
        rows.append(cells)
        classes.append("bad" if "under-covers" in verdicts else "warn" if "over-covers" in verdicts else "good")
    heads = ["misfit field held out"] + [f"{_QUANTITY.get(q, q)} {lv} %" for q in quantities for lv in ("68", "95")]
    return ("<p class=small>The procedure held out by field, each field alone: the synthetic inside images "
            "whose misfit came from that study field's residual, scored at levels re-set on the other fields' "
            "(coverage; verdict and the re-set level, marked where it is the largest of the other fields' scores, "
            "set by one extreme fit; fits). A row names a residual field, not a scene fit. The re-set levels are "
            "in numbers.json, <code>recalibration_scope.held_out_levels</code>; a cell at level 1 is stored there "
            "with the verdict its coverage gets, here called no test.</p>"
            + R.table(heads, rows, classes=classes, left=1)), low, cells_n, expected


def _kernel_over(kern: list) -> str:
    """A sentence naming where the shipped intervals over-cover on the exponential-kernel fits
    (wider than needed there), beside the coverage of the posterior's own interval about the
    MAP at the nominal probability on the same fits."""
    parts = []
    for k in kern:
        own = k.get("own_about_map") or {}
        for q, t in k["recalibrated_coverage"].items():
            for lv in ("68", "95"):
                if t[lv]["verdict"] == "over-covers":
                    o = (own.get(q) or {}).get(lv)
                    parts.append(f"{_QUANTITY.get(q, q)} {lv} % under the {R.fmt(k['length_px'])} px kernel "
                                 f"({R.fmt(t[lv]['p'])}"
                                 + (f"; the posterior's own interval about the MAP at the nominal probability "
                                    f"{R.fmt(o['p'])}" if o else "")
                                 + ")")
    return (" <b>On the kernels the shipped intervals over-cover</b> (conservative: wider than needed under that "
            "mechanism) for " + "; ".join(parts) + "." if parts else "")


def _power(rec: dict, kern: list) -> str:
    """What the held-out test can see: the band of coverage still called a pass at each level
    for the fewest fits scored (the verdict's edges, :func:`~analysis.calibration.recalibration.minimum_passing`),
    and where over-coverage cannot be seen at all (the band reaches 1)."""
    pooled = [((rec.get("held_out") or {}).get("pooled") or {})] + [k["recalibrated_coverage"] for k in kern]
    ns = [c[lv]["n"] for t in pooled for c in t.values() for lv in ("68", "95")]
    per = [c[lv]["n"] for t in ((rec.get("held_out") or {}).get("per_source") or {}).values() for c in t.values()
           for lv in ("68", "95")]
    if not ns:
        return ""

    def band(lv, m):
        hi = 2 * nominal(lv) - minimum_passing(lv, m)
        return f"{R.fmt(minimum_passing(lv, m))} to " + (R.fmt(hi) if hi < 1 else "1 (no over-coverage visible)")
    lo = min(ns)
    return (f"What the test can see: with {lo} fits a coverage from {band('68', lo)} passes at 68 % and from "
            f"{band('95', lo)} at 95 %" + (f"; with a field's {min(per)}, {band('68', min(per))} and "
                                          f"{band('95', min(per))}" if per else "")
            + ". A 95 % pass therefore says nothing of width below "
            + f"{math.floor(4 * nominal('95') / (1 - nominal('95')) + 1e-6) + 1} fits.")


def _per_source_html(cov: dict) -> str:
    """The tempered coverage split by the study field each replicate's misfit came from, and
    the fields under which the coverage falls more than two binomial standard errors below
    nominal, per level."""
    per = cov.get("per_source") or {}
    if not per:
        return ""
    rows, classes, low = [], [], []
    nominal = cov["nominal"]
    for source, entry in per.items():
        t = entry["coverage"]["tempered"]
        rows.append([source, entry["replicates"]]
                    + [_cell(t[n][lv], nominal[lv], entry["replicates"]) for lv in ("68", "95") for n in t])
        under = {lv: [n for n in t if coverage_verdict(t[n][lv]["p"], nominal[lv], entry["replicates"])
                      == "under-covers"] for lv in ("68", "95")}
        classes.append("bad" if under["68"] or under["95"] else "good")
        said = "; ".join(f"{lv} %: {', '.join(v)}" for lv, v in under.items() if v)
        if said:
            low.append(f"{source} ({said})")
    names = list(next(iter(per.values()))["coverage"]["tempered"])
    verdict = (f"The tempered intervals fall more than two binomial standard errors below nominal under the "
               f"fields of {R.esc('; '.join(low))}; under the others they do not." if low else
               "Under no single field do the tempered intervals fall more than two binomial standard errors "
               "below nominal.")
    return ("<p>Split by the study field each replicate's misfit came from (tempered intervals; coverage and, in "
            f"brackets, its verdict: the nominal level within two binomial standard errors of it). {verdict}</p>"
            + R.table(["misfit from", "replicates"] + [f"{n} {lv} %" for lv in ("68", "95") for n in names],
                      rows, classes=classes, left=1))


def kernel_coverage_html(checks: list | None) -> str:
    """The same coverage check under exponential-kernel misfits (``numbers["coverage_kernels"]``),
    one table per correlation length, and which of the tempered intervals keep their nominal
    coverage within two binomial standard errors."""
    if not checks:
        return ""
    held = []
    for cov in checks:
        t = cov["coverage"]["tempered"]
        ok = [name for name, levels in t.items()
              if all(coverage_verdict(levels[k]["p"], nominal, cov["n_replicates"]) == "pass"
                     for k, nominal in cov["nominal"].items())]
        held.append(f"length {R.fmt(cov['length_px'])} px: {R.esc(', '.join(ok)) if ok else 'none'} of "
                    f"{R.esc(', '.join(t))} within two binomial standard errors of nominal at 68 % and 95 %")
    return ("<h3>The same check under exponential-kernel misfits</h3>"
            + "<p>The misfit f of the check above replaced by an exponential-kernel Gaussian random field of each "
              "stated correlation length (a mechanism unlike the likelihood's tempering and unlike the study's own "
              "fields); everything else the same. Tempered intervals: " + "; ".join(held) + ".</p>"
            + "".join(coverage_html(cov).split("</h3>", 1)[1] for cov in checks))


def _score_row(label, scene, part_in, part_out) -> list:
    g = lambda p, k: (p or {}).get(k)  # noqa: E731
    return [label, scene, g(part_in, "log_like"), g(part_out, "log_like"), g(part_in, "rel_rms"),
            g(part_out, "rel_rms"), g(part_in, "de2000"), g(part_out, "de2000")]


def _bounded_folds(val: dict) -> str:
    """A sentence naming the held-out fits whose lambda or delta sits on a prior bound (their
    held-out error scores the prior's value, not a measured one), or ''."""
    hits = []
    for key, v in (val.get("per_scene") or {}).items():
        on = [n for n in ("mfp", "delta") if v.get(f"{n}_range") and near_prior_bound(n, v[f"{n}_range"])]
        if on:
            hits.append(f"{key}'s folds ({', '.join('lambda' if n == 'mfp' else n for n in on)})")
    for key, v in (val.get("joint") or {}).items():
        on = [n for n in ("mfp", "delta") if v.get(n) is not None and near_prior_bound(n, v[n])]
        if on:
            hits.append(f"the joint fit without {key} ({', '.join('lambda' if n == 'mfp' else n for n in on)})")
    return (f" <b>On a prior bound</b> (the held-out error then scores the prior's value): {R.esc('; '.join(hits))}."
            if hits else "")


def holdout_html(val: dict | None) -> str:
    """Held-out against in-sample errors: spatial k-fold per scene, leave-one-scene-out jointly."""
    if not val:
        return "<p>No held-out validation in this study (calibration setting holdout_blocks).</p>"
    rows = []
    for key, v in (val.get("per_scene") or {}).items():
        how = (f"{v['folds']}-fold over its depths" if key == "probe" or v.get("probe") else
               f"{v['folds']}-fold over {v['blocks']}x{v['blocks']} blocks")
        rows.append(_score_row(f"{key}: {how}", key,
                               v["in_sample"], v["held_out"]))
    for key, v in (val.get("joint") or {}).items():
        rows.append(_score_row("joint: leave this scene out", key, v["in_sample"], v.get("held_out")))
    worse = [r[1] for r in rows if r[7] is not None and r[6] is not None and r[7] > r[6]]
    return ("<h3>Held-out against in-sample error</h3>"
            + R.table(["fit", "scene", "log-lik / px (in)", "log-lik / px (held out)", "rel. RMS (in)",
                       "rel. RMS (held out)", "CIEDE2000 (in)", "CIEDE2000 (held out)"], rows, left=2)
            + "<p class=small>Point fits (MAP) on the other folds (per scene: the scene's tempering, started at "
              "its MAP) or the other scenes (joint), scored per pixel on what they left out; in sample: the same "
              "fits on their own pixels (per scene) or the all-scene joint MAP on the scene (joint). Log-likelihood "
              "of the independent-pixel terms with the fit's own discrepancy scales (per scene only); relative RMS "
              "of the linear radiance; mean CIEDE2000 of the display model"
            + (f"; cost {R.fmt(val['wall_time_s'])} s (with the regime fits below). " if val.get("wall_time_s") else ". ")
            + (f"The held-out CIEDE2000 exceeds the in-sample one for {R.esc(', '.join(sorted(set(worse))))}."
               if worse else "No held-out CIEDE2000 exceeds its in-sample one.")
            + _bounded_folds(val)
            + " A held-out block of one image is surrounded by fitted blocks closer than the misfit's correlation "
              "length (the table above): the per-scene check tests interpolation within an image, not transfer; "
              "leaving a whole scene out (joint rows) is the test of transfer.</p>")


def regimes_html(val: dict | None) -> str:
    """The eye-inside and eye-above scenes fitted on their own beside the all-scene fit."""
    regs = (val or {}).get("regimes")
    if not regs:
        return ""
    rows, words = [], []
    for name, r in regs.items():
        s = r["summary"]
        rows.append([name, ", ".join(r["scenes"]), float(np.mean(r["map"]["mfp"])), r["map"]["delta"],
                     ", ".join(r.get("at_prior_bound") or []) or "none",
                     s["own_in_sample"]["de2000"], s["all_in_sample"]["de2000"], s["own_held_out"]["de2000"],
                     s["all_held_out"]["de2000"], s["own_in_sample"]["rel_rms"], s["all_in_sample"]["rel_rms"]])
        held = (s["own_held_out"]["de2000"], s["all_held_out"]["de2000"])
        own, alls = s["own_in_sample"]["de2000"], s["all_in_sample"]["de2000"]
        rms_own, rms_all = s["own_in_sample"]["rel_rms"], s["all_in_sample"]["rel_rms"]
        if own is not None and alls is not None:
            words.append(f"the {name.replace('_', '-')} scenes score mean CIEDE2000 {R.fmt(own)} under their own set "
                         f"and {R.fmt(alls)} under the all-scene set ({'worse' if alls > own else 'not worse'} by "
                         f"{R.fmt(abs(alls - own))})"
                         + (f", held out {R.fmt(held[0])} under their own regime's fit and {R.fmt(held[1])} under "
                            f"the all-scene fit" if None not in held else "")
                         + (f"; on the relative RMS of the radiance the own set is {'worse' if rms_own > rms_all else 'better'}"
                            f" ({R.fmt(rms_own)} against {R.fmt(rms_all)})" if None not in (rms_own, rms_all) else "")
                         + (f"; its MAP has {', '.join(r['at_prior_bound'])} on a prior bound"
                            if r.get("at_prior_bound") else ""))
    return ("<h3>The viewing regimes fitted separately</h3>"
            + R.table(["regime", "scenes", "lambda (MAP) [m]", "delta (MAP) [1/m]", "MAP on a prior bound",
                       "CIEDE2000, own set",
                       "CIEDE2000, all-scene set", "held out, own set", "held out, all-scene set",
                       "rel. RMS, own set", "rel. RMS, all-scene set"], rows, left=2)
            + "<p>" + ("; ".join(words)[:1].upper() + "; ".join(words)[1:] + "." if words else "") + " Held out: each scene left out of "
              "its regime's fit (own) or of the all-scene fit, scored on that scene (a regime of one scene has no "
              "held-out fit of its own).</p>"
            + _regime_verdict(regs))


def _regime_verdict(regs: dict) -> str:
    """Whether one set serves both regimes, from the held-out display errors, and what the
    study ships."""
    worse = [name.replace("_", "-") for name, r in regs.items()
             if None not in (r["summary"]["own_held_out"]["de2000"], r["summary"]["all_held_out"]["de2000"])
             and r["summary"]["all_held_out"]["de2000"] > r["summary"]["own_held_out"]["de2000"]]
    if not worse:
        return "<p>On the held-out display error one all-scene set serves every regime here.</p>"
    bounded = [name.replace("_", "-") for name, r in regs.items() if r.get("at_prior_bound")]
    return (f"<p><b>One set does not serve both regimes on the held-out display error</b>: the "
            f"{' and '.join(worse)} scenes do worse under the all-scene set than under their own regime's. The study "
            f"still ships the one joint set (sections 2 and 9), because the regime sets are MAP point fits without "
            f"a posterior here" + (f" and the {' and '.join(bounded)} set has a parameter on a prior bound" if bounded
                                   else "") + "; a shader that knows where its eye is can take the regime's set "
            "(results/calibration.json, validation.regimes).</p>")


def pathtraced_html(n: dict) -> str:
    """The per-scene fits on the path-traced renders beside those on discrete ordinates,
    non-convergence and prior bounds included."""
    a = (n.get("calibration") or {}).get("scenes") or {}
    b = (n.get("calibration_pathtraced") or {}).get("scenes") or {}
    keys = [k for k in a if k in b]
    if not keys:
        return ""
    rows, classes = [], []
    for k in keys:
        for label, fit in (("discrete ordinates", a[k]), ("path traced", b[k])):
            p = fit.get("params") or {}
            m = _mfp_name(p)
            lam = p.get(m) or {}
            conv = fit.get("convergence") or {}
            bound = ([name for name, v in p.items() if v.get("at_prior_bound")]
                     + [f"{name} (95 % interval)" for name, v in p.items() if v.get("interval_at_prior_bound")])
            fixed = ([name for name, v in p.items() if v.get("fixed") and name != "a"]
                     + [f"{name} not identified (flagged)" for name, v in p.items()
                        if v.get("identified") is False and not v.get("fixed")])
            rows.append([k, label, lam.get("median"), _span(lam, "p2.5", "p97.5"), (p.get("delta") or {}).get("median"),
                         _span(p.get("delta"), "p2.5", "p97.5"), _rho(fit, m, "delta") if m else None,
                         conv.get("n_tau"), "yes" if conv.get("converged") else "NO",
                         ", ".join(bound) or "none", ", ".join(fixed) or "none"])
            classes.append("good" if conv.get("converged") and not bound else "bad")
    return ("<h3>Per-scene fits: path-traced renders beside discrete ordinates</h3>"
            + R.table(["scene", "reference", "lambda median [m]", "lambda posterior 95 %", "delta median [1/m]",
                       "delta posterior 95 %",
                       "rho(lambda, delta)", "chain length / tau", "converged", "at a prior bound",
                       "fixed or not identified"],
                      rows, classes=classes, left=2)
            + f"<p class=small>A chain shorter than {CAL_N_TAU:g} autocorrelation times after at most {CAL_MAX_STEPS} "
              "steps is not converged (its quantiles are the chain's as it stopped); "
              "a median on a prior bound is the prior's, not a measurement; |rho| near 1 means only a combination "
              "of lambda and delta is measured. lambda of a per-channel fit: the green channel.</p>")


def coverage_curves_figure(ctx: Context, cov: dict | None) -> str:
    """The coverage of the check's emcee fits against the probability of its interval about the MAP, per
    quantity, with the recalibrated levels marked (:func:`analysis.figures.coverage_curves`);
    nothing without a recalibration."""
    rec = ((cov or {}).get("emcee_coverage") or {}).get("recalibrated")
    if not rec:
        return ""
    checks = cov.get("emcee_check") or []

    curves = {_QUANTITY.get(q, q): [s for s in (score(c, q) for c in checks) if s is not None] for q in rec["levels"]}
    levels = {_QUANTITY.get(q, q): (t["68"]["c"], t["95"]["c"]) for q, t in rec["levels"].items()}
    path = figures.coverage_curves(paths.report_dir(ctx.out) / "coverage_curves.png",
                                   "Posterior intervals against the known answer (study fields)", curves, levels)
    return R.figure(path, "Coverage of the posterior's intervals about the MAP over the coverage check's emcee fits "
                          "(synthetic inside images under the study's residual fields), against the interval's "
                          "probability c: on the diagonal a posterior is calibrated, below it overconfident. Dots: "
                          "the levels shipped as 68 % and 95 %, drawn on the dotted nominal lines at the split-conformal "
                          "ceil(q (n + 1))-th smallest score (the in-sample coverage there is ceil(q (n + 1)) / n, at "
                          "least nominal). They are set on these fits: their test is the exponential-kernel columns "
                          "above (the by-field columns test the procedure at re-set levels).", "analysis.figures.coverage_curves", paths.report_dir(ctx.out),
                    width="50%")


def intervals_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 2c: the intervals, held-out errors, regimes, and the path-traced fits."""
    cal = n.get("calibration") or {}
    body = (misfit_html(cal) + coverage_html(cal.get("coverage")) + kernel_coverage_html(n.get("coverage_kernels"))
            + recalibrated_html(cal.get("coverage"), n.get("coverage_kernels"), study_fits(cal))
            + coverage_curves_figure(ctx, cal.get("coverage"))
            + holdout_html(cal.get("validation"))
            + regimes_html(cal.get("validation")) + pathtraced_html(n))
    return ("intervals", "2c. What the intervals mean: correlated misfit, coverage, held-out error", body)
