"""Stage 5 (evaluation): laws of the paper's parameters across haze states (issue 20).

The preset's ``laws:`` block designs ``states`` haze states per regime (scrambled Sobol,
:func:`hazestudy.study.plan.laws_design`), rendered by the references stage as
panel-free discrete-ordinates jobs (group ``laws``; exact and noise free). Per state, a
task (cached on disk by its inputs and code) fits the paper's model at its MAP with the
calibration's likelihood, says from the Fisher information what the state identifies
(:func:`analysis.laws.fit.state_fit`) and scores the image errors of that fit and of the
corrected methods. The laws are then fitted across states
(:func:`analysis.laws.fit.fit_regime`) and the paper's method is scored again with its
parameters from the laws, in sample and held out (each state's fold left out of the fit).
Writes ``results/laws.json`` and ``numbers["laws"]``.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from analysis import constants as C, figures, model
from analysis import calibration as cal
from analysis.calibration.settings import CAL_SHIPPED_SET
from analysis.jsonio import write_json
from analysis.laws import features as F
from analysis.laws import fit as LF
from analysis.laws.features import REGIMES

from hazestudy.infra import paths
from hazestudy.infra.digests import code_digest_of
from hazestudy.study.cluster import Task
from .cache import digest
from .context import Context
from .laws_states import image_errors, state_task
from .parameters import fitted_set

#: The scene parameters that make a laws state (the rest are the scene's defaults).
STATE_KEYS = ("h", "mfp", "albedo", "g", "sun_elevation", "eye_z", "angstrom")
#: The paper's method scored with the parameters from: its own per-state fit, the laws
#: fitted on every state (in sample), the laws fitted without the state's fold (held out).
PAPER_ROWS = ("paper_fit", "paper_law", "paper_law_heldout")


def laws_file(out) -> Path:
    return paths.results_dir(out) / "laws.json"


def _state_params(meta_params: dict) -> dict:
    return {k: meta_params[k] for k in STATE_KEYS if k in meta_params}


def laws(ctx: Context) -> None:
    """The stage (see the module docstring); nothing when the preset has no laws."""
    cfg = ctx.study.laws or {}
    jobs = [j for j in ctx.study.jobs if j.group == "laws" and j.id in ctx.geometry]
    if not cfg.get("states") or not jobs:
        return
    t_start = time.perf_counter()
    code = code_digest_of("hazestudy.stages.laws_states")
    folder = paths.cache_dir(ctx.out) / "laws"
    tasks = {}
    for j in jobs:
        mixed = ctx.geometry[j.id].mixed
        key = digest({"render": Path(ctx.renders[j.id]).name, "seed": ctx.study.seed, "code": code,
                      "max_pixels": cfg["max_pixels"], "corrected": cfg["corrected"],
                      "mixed": hashlib.sha256(np.packbits(np.asarray(mixed, bool)).tobytes()).hexdigest()
                      if mixed is not None else None})[:16]
        tasks[j.id] = Task(f"laws-{key}", state_task,
                           (str(ctx.renders[j.id]), ctx.geometry[j.id], ctx.study.seed, cfg["max_pixels"],
                            list(cfg["corrected"]), str(folder / f"{key}.json")), f"laws state {j.id}")
    results = ctx.runner.run(list(tasks.values()), ctx.progress)
    regimes = {}
    for regime in REGIMES:
        rj = sorted([j for j in jobs if j.value[0] == regime], key=lambda j: j.value[1])
        states = []
        for j in rj:
            meta = ctx.read(j.id)[1]
            rec = results[tasks[j.id].key]
            st = _state_params(meta["params"])
            states.append({"job": j.id, "state": st,
                           "variables": {k: np.asarray(v).tolist() for k, v in F.variables(st).items()},
                           "fit": rec["fit"], "error_de00": dict(rec["error_de00"]), "seconds": rec["seconds"]})
        if not states:
            continue
        ctx.progress.info(f"laws: fitting the {regime} regime's laws on {len(states)} states")
        res = LF.fit_regime(states, regime, int(cfg["folds"]), int(cfg["seed"]))
        for i, (j, s) in enumerate(zip(rj, states)):
            layers, meta = ctx.read(j.id)
            geom = ctx.geometry[j.id]
            phys = model.physical_params(meta["params"])
            guess = phys.as_dict()
            p_in = LF.law_params(res["laws"], s["state"], fallback=guess)
            p_out = LF.law_params(res["laws"], s["state"], fallback=guess, values=res["heldout"][i])
            s["law_params"], s["law_params_heldout"] = p_in, p_out
            p_in, p_out = ({k: v for k, v in p.items() if k != "clipped_to_prior"} for p in (p_in, p_out))
            s["error_de00"]["paper_law"] = image_errors(layers[""], geom, model.HazeParams.from_dict(p_in), phys.n0,
                                                   "paper")
            s["error_de00"]["paper_law_heldout"] = image_errors(layers[""], geom, model.HazeParams.from_dict(p_out),
                                                           phys.n0, "paper")
            s["heldout_fold"] = int(res["folds"][i])
            # baselines: the paper's own guess, and today's one shipped set applied by its rule
            s["error_de00"]["paper_physical"] = image_errors(layers[""], geom, phys, phys.n0, "paper")
            joint = (ctx.numbers.get("calibration") or {}).get("joint") or {}
            if joint.get(CAL_SHIPPED_SET):
                s["error_de00"]["paper_joint"] = image_errors(layers[""], geom, fitted_set(joint, phys.n0), phys.n0,
                                                              "paper")
        regimes[regime] = _regime_record(regime, states, res)
    doc = {"schema": 1, "regimes": regimes, "a": C.SIMULATOR_A,
           "a_note": "a is not a law: a display preference (the calibration holds it at the simulator's 0.1)",
           "design": _design_record(ctx, cfg, jobs),
           "cost": _cost(regimes, time.perf_counter() - t_start, ctx, jobs),
           "settings": {"id_sd": LF.LAW_ID_SD, "holds_rms": LF.LAW_HOLDS_RMS, "parsimony": LF.LAW_PARSIMONY,
                        "max_features": LF.LAW_MAX_FEATURES, "candidates": {k: list(v) for k, v in LF.CANDIDATES.items()},
                        "folds": int(cfg["folds"]), "max_pixels": cfg["max_pixels"],
                        "unconstrained_ratio": cal.settings.CAL_UNCONSTRAINED_RATIO,
                        "degenerate_rho": cal.settings.CAL_DEGENERATE_RHO}}
    write_json(laws_file(ctx.out), doc)
    ctx.numbers["laws"] = doc
    fig = law_figure(paths.report_dir(ctx.out) / "laws_residuals.png", doc)
    if fig:
        ctx.figures["laws_residuals"] = (
            fig, "Laws across haze states: each identified state's fitted target (dots) against the law's "
                 "value at that state (in sample), per regime and target; the line is equality, the grey band "
                 f"the stated held-out tolerance of a simple law (±{LF.LAW_HOLDS_RMS:g} in log units). Open "
                 "circles: the law refitted without the state's fold (held out).", "hazestudy.stages.laws.law_figure")


def _summary(states, method):
    vals = [s["error_de00"].get(method) for s in states if s["error_de00"].get(method)]
    med = [v["median"] for v in vals if v["median"] == v["median"]]
    p90 = [v["p90"] for v in vals if v["p90"] == v["p90"]]
    if not med:
        return None
    return {"median_of_medians": float(np.median(med)), "median_of_p90": float(np.median(p90)),
            "worst_p90": float(np.max(p90)), "n_states": len(med)}


def _regime_record(regime, states, res) -> dict:
    dom = {}
    for n in F.VARIABLES:
        vals = np.concatenate([np.asarray(s["variables"][n], float) for s in states])
        dom[n] = [float(vals.min()), float(vals.max())]
    targets = {}
    for t, law in res["laws"].items():
        rec = LF.public(law)
        if law.get("_rows") and law["_rows"]["state"]:
            rows = law["_rows"]
            rec["points"] = {"state": rows["state"], "channel": rows["channel"], "value": rows["y"],
                             "law": [float(LF.law_value(law, F.variables(states[i]["state"]))[c])
                                     for i, c in zip(rows["state"], rows["channel"])],
                             "heldout": [res["heldout"][i][t][c] if t in res["heldout"][i] else None
                                         for i, c in zip(rows["state"], rows["channel"])]}
        targets[t] = rec
    methods = [m for m in ("paper_fit", "paper_law", "paper_law_heldout", "paper_physical", "paper_joint", "table",
                           "twostream")
               if any(m in s["error_de00"] for s in states)]
    ident = {t: sum(bool(s["fit"]["identified"][t]) for s in states) for t in LF.TARGETS}
    return {"domain": dom, "targets": targets, "states": states,
            "n_states": len(states), "identified": ident,
            "degenerate_states": sum(bool(s["fit"].get("degenerate")) for s in states),
            "scatter_sd": res["scatter_sd"], "direction_rms": res["direction_rms"],
            "heldout_direction_rms": res["heldout_direction_rms"], "n_directions": res["n_directions"],
            "selection": res["selection"],
            "error_summary": {m: _summary(states, m) for m in methods},
            "delta_over_sigma_tr": _delta_over_sigma_tr(states)}


def _delta_over_sigma_tr(states) -> dict | None:
    """The per-state fitted delta / sigma_tr where delta is identified (today's per-case figure, as a range)."""
    vals = []
    for s in states:
        if not s["fit"]["identified"]["log_delta_lambda"]:
            continue
        v = F.variables(s["state"])
        st = np.exp(F.FEATURES["log_sigma_tr_lambda"].numpy(v))  # sigma_tr lambda
        dl = np.exp(np.asarray(s["fit"]["targets"]["log_delta_lambda"], float))
        vals.append(float(np.mean(dl / st[s["fit"]["channels"]])))
    if not vals:
        return None
    return {"min": min(vals), "median": float(np.median(vals)), "max": max(vals), "n": len(vals)}


def _design_record(ctx, cfg, jobs) -> dict:
    from hazestudy.study.plan import LAWS_DESIGN, LAWS_EYE_DEPTH_CAP, LAWS_VIEWS

    s = ctx.study.laws_settings
    return {"method": "scrambled Sobol (scipy.stats.qmc), one design per regime (seeds seed, seed + 1)",
            "seed": int(cfg["seed"]), "states_per_regime": int(cfg["states"]), "n_states": len(jobs),
            "box": {r: {k: list(v) for k, v in b.items()} for r, b in LAWS_DESIGN.items()},
            "eye_depth_cap_of_tau": LAWS_EYE_DEPTH_CAP,
            "views": {r: {"kind": k, **v} for r, (k, v) in LAWS_VIEWS.items()},
            "image": {"width": s.width, "height": s.height}, "reference": "discrete ordinates (plane-parallel, exact)",
            "layer_top_m": C.LAYER_TOP_M}


def _cost(regimes, stage_s, ctx, jobs) -> dict:
    states = [s for r in regimes.values() for s in r["states"]]
    render_s = 0.0
    for j in jobs:
        render_s += float((ctx.numbers.get("renders", {}).get(j.id) or {}).get("wall_time_s") or 0.0)
    tot = {}
    for s in states:
        for k, v in (s.get("seconds") or {}).items():
            tot[k] = tot.get(k, 0.0) + float(v)
    return {"n_states": len(states), "n_renders": len(jobs), "render_s": render_s, "task_s": tot,
            "stage_wall_s": stage_s,
            "note": "render_s: the discrete-ordinates renders when they were made (their headers); task_s: "
                    "the per-state fits and corrected-method images when they were computed (cached after); "
                    "stage_wall_s: this run's stage, reuse included"}


def law_figure(path: Path, doc: dict) -> Path | None:
    """Per regime (rows) and target (columns): fitted target vs the law's value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    regs = [r for r in REGIMES if r in doc["regimes"]]
    if not regs:
        return None
    cols = {r: [t for t, law in doc["regimes"][r]["targets"].items() if law.get("form") != "derived"] for r in regs}
    ncol = max(len(c) for c in cols.values())
    fig, axes = plt.subplots(len(regs), ncol, figsize=(4.0 * ncol, 3.6 * len(regs)), squeeze=False)
    for a, r in enumerate(regs):
        for b, t in enumerate(cols[r]):
            ax = axes[a, b]
            law = doc["regimes"][r]["targets"][t]
            pts = law.get("points")
            if not pts or not pts["value"]:
                ax.text(0.5, 0.5, law.get("note", "no state identifies it alone: nothing to plot"), ha="center", va="center", transform=ax.transAxes,
                        fontsize=8, wrap=True)
                ax.set_title(f"{r}: {t}", fontsize=9)
                continue
            x, y = np.asarray(pts["law"]), np.asarray(pts["value"])
            h = np.asarray([np.nan if v is None else v for v in pts["heldout"]], float)
            lo, hi = float(np.nanmin([x.min(), y.min(), np.nanmin(h) if np.isfinite(h).any() else x.min()])), \
                float(np.nanmax([x.max(), y.max(), np.nanmax(h) if np.isfinite(h).any() else x.max()]))
            pad = 0.05 * (hi - lo + 1e-9)
            g = np.array([lo - pad, hi + pad])
            ax.fill_between(g, g - LF.LAW_HOLDS_RMS, g + LF.LAW_HOLDS_RMS, color="0.88")
            ax.plot(g, g, "k-", lw=0.8)
            ax.plot(x, y, "o", ms=4, color="C0", label="in sample")
            ax.plot(h, y, "o", ms=6, mfc="none", color="C3", label="held out")
            desc = law["form"] + (f" ({', '.join(f for f in law.get('features', []) if f != 'one') or 'constant'})"
                                  if law["form"] == "loglinear" else "")
            ax.set_title(f"{r}: {t}\n{desc}; rms {law['residual_rms']:.3f}, held out {law['heldout_rms']:.3f}",
                         fontsize=8)
            ax.set_xlabel("law", fontsize=8)
            ax.set_ylabel("per-state fit", fontsize=8)
            ax.tick_params(labelsize=7)
            if a == 0 and b == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    return figures._save(fig, path)
