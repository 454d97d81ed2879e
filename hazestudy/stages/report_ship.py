"""The report's last section: what to ship where, by a stated rule applied to the numbers.

For each method (the paper's with the shipped joint set, the paper's with the laws'
parameters where the laws were fitted, ``twostream``, ``table``, and ``simulator`` and
``exact`` for context): its CIEDE2000 over the atlas (all cases and per eye regime), its
cost per pixel as a shader on the machine's OpenGL (section 8), its memory (the exported
shader's uniforms and tables) and what it recomputes when the sun moves
(:mod:`hazestudy.stages.ship`). :func:`recommend` applies the rule of :data:`RULE`; the
section quotes only what these numbers hold and says "not computed" where one is absent.
"""

from __future__ import annotations

import numpy as np

from analysis import metrics, report as R

from .atlas import HOLDS_DE00
from .context import Context
from .report_panel import panel_limits
from .report_patchy import patchy_limits

#: The deciding percentile of the rule (the atlas's) [%] and its threshold [CIEDE2000].
QUANTILE, THRESHOLD = metrics.DECIDE_PERCENTILE, HOLDS_DE00
#: Keys under which the laws' stage may record a state's error of the paper's method with
#: its parameters from the laws, the held-out law (refitted without the state) first: the
#: error a new haze state can expect (the first present in a state is read).
LAW_ERROR_KEYS = ("paper_law_heldout", "paper_law", "law", "paper_laws")
#: The uses the recommendation answers: (name, eye regime of the atlas or None for all).
USES = (("eye inside the layer", "inside"), ("eye above the layer", "above"), ("a moving sun", None))
RULE = (f"for each use, the method cheapest per pixel as a shader (section 8) among those whose "
        f"{QUANTILE:g}th-percentile CIEDE2000 over the atlas pixels of that use is at most {THRESHOLD:g} (the "
        f"atlas's threshold); under a moving sun, every method over all atlas pixels, with the table method's "
        f"percentile increased by that of blending tables between sun elevations at the coarsest grid spacing "
        f"measured that keeps the sum within the threshold (the sum bounds the two errors as if they added). "
        f"Where no method qualifies, none is recommended and the closest is named.")


def _laws_error(n: dict) -> dict | None:
    """Per regime (and ``all``) the paper's method with its parameters from the laws over the
    laws' haze states: median of the states' medians, and the median of their p90 (or, where a
    state gives one number, the 90th percentile over states); None without laws."""
    laws = n.get("laws")
    if not isinstance(laws, dict) or not isinstance(laws.get("regimes"), dict):
        return None
    med, p90, keys = {}, {}, set()

    def finite(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)

    for regime, entry in laws["regimes"].items():
        for state in (entry or {}).get("states") or [] if isinstance(entry, dict) else []:
            err = state.get("error_de00") if isinstance(state, dict) else None
            key = next((k for k in LAW_ERROR_KEYS if isinstance(err, dict) and err.get(k) is not None), None)
            v = err[key] if key else None
            if isinstance(v, dict):
                if finite(v.get("median")):
                    med.setdefault(regime, []).append(float(v["median"]))
                    keys.add(key)
                if finite(v.get("p90")):
                    p90.setdefault(regime, []).append(float(v["p90"]))
            elif finite(v):
                med.setdefault(regime, []).append(float(v))
                keys.add(key)
    if not med:
        return None

    def summary(meds, p90s):
        return {"median": float(np.median(meds)),
                "p90": float(np.median(p90s)) if p90s else float(np.percentile(meds, QUANTILE)), "states": len(meds)}

    out = {"regimes": {r: summary(med[r], p90.get(r, [])) for r in med}, "keys": sorted(keys)}
    out.update(summary(sum(med.values(), []), sum(p90.values(), [])))
    return out


def candidates(n: dict) -> list[dict]:
    """One record per shippable method: its errors, cost, memory and per-frame needs."""
    overall = (n.get("atlas") or {}).get("overall") or {}
    sc = (n.get("shader_cost") or {}).get("methods") or {}
    ship = n.get("ship") or {}
    mem, frame = ship.get("memory") or {}, ship.get("per_frame") or {}
    rows = []
    for name, method, source in (("paper (shipped joint set)", "paper", "atlas"), ("paper (laws)", "paper", "laws"),
                                 ("twostream", "twostream", "atlas"), ("table", "table", "atlas"),
                                 ("simulator", "simulator", "atlas"), ("exact", "exact", "atlas")):
        err = _laws_error(n) if source == "laws" else overall.get(method)
        cost = sc.get(method) or {}
        pt_rows = [r for r in n.get("corrected_vs_pathtraced") or []
                   if r.get("method") == method and "skipped" not in r and (r.get("de00") or {}).get("p90") is not None]
        pt = [r["de00"]["p90"] for r in pt_rows]
        pt_regime = {}
        for r in pt_rows:
            reg = _render_regime(n, r.get("case"))
            if reg:
                pt_regime.setdefault(reg, []).append(r["de00"]["p90"])
        rows.append({"name": name, "method": method, "source": source, "error": err or None,
                     "cost_vs_paper": cost.get("shader_cost_vs_paper"),
                     "ns_per_px": 1e9 / cost["shader_px_per_s"] if cost.get("shader_px_per_s") else None,
                     "memory": mem.get(method),
                     "per_frame": LAWS_FRAME if source == "laws" and frame.get(method) else frame.get(method),
                     "pathtraced_p90": [min(pt), max(pt), len(pt), sum(v > THRESHOLD for v in pt)] if pt else None,
                     "pathtraced_p90_by_regime": {k: [min(v), max(v), len(v), sum(x > THRESHOLD for x in v)]
                                                  for k, v in pt_regime.items()}})
    return rows


def _laws_vs_joint(n: dict) -> str:
    """``; on the same states ...``: the regimes where the laws' held-out parameters do worse
    than the one joint set (medians of the states' medians, section 8b), or ''."""
    worse = []
    for regime, r in (((n.get("laws") or {}).get("regimes")) or {}).items():
        e = r.get("error_summary") or {}
        law, joint = ((e.get("paper_law_heldout") or {}).get("median_of_medians"),
                      (e.get("paper_joint") or {}).get("median_of_medians"))
        if law is not None and joint is not None and law > joint:
            worse.append(f"eye {regime}: {R.fmt(law)} against {R.fmt(joint)}")
    return (f"; on the same states the laws, held out, do worse than the one joint set ({'; '.join(worse)}; "
            f"section 8b)" if worse else "")


def _render_regime(n: dict, case: str | None) -> str | None:
    """``inside`` or ``above`` for a render of the numbers (its eye below or above the layer top)."""
    p = ((n.get("renders") or {}).get(case) or {}).get("params") or {}
    if "eye_z" not in p or "h" not in p:
        return None
    return "inside" if float(p["eye_z"]) < float(p["h"]) else "above"


#: What the paper's shader with the laws recomputes when the sun (or the haze) moves.
LAWS_FRAME = {"what": "uniforms only: lambda, delta, N0 from the laws' function of the haze state", "host_s": None}


def _p90(row: dict, regime: str | None) -> tuple:
    """(p90, median, regime used) of a candidate in ``regime`` (None: all pixels); the pooled
    figure, marked, where the numbers have no per-regime breakdown at all (older numbers),
    none where they have one without this regime."""
    err = row["error"] or {}
    if regime is not None and "regimes" in err:
        r = err["regimes"].get(regime) or {}
        return r.get("p90"), r.get("median"), regime
    return err.get("p90"), err.get("median"), None


def sun_grid_choice(n: dict, base_p90: float) -> dict | None:
    """The coarsest measured grid spacing (either interpolation variable) whose blending p90
    added to ``base_p90`` stays within the threshold, or None."""
    pooled = (((n.get("ship") or {}).get("sun_grid") or {}).get("pooled")) or {}
    ok = [{"variable": v, **r} for v, rows in pooled.items() for r in rows
          if r.get("p90") is not None and base_p90 + r["p90"] <= THRESHOLD]
    return max(ok, key=lambda r: (r["spacing_deg"], -r["p90"])) if ok else None


def recommend(n: dict) -> dict:
    """Per use of :data:`USES`: the method :data:`RULE` picks (or None), the qualifying ones
    and the closest where none qualifies."""
    rows = candidates(n)
    out = {"rule": RULE, "threshold_de00": THRESHOLD, "quantile": QUANTILE, "uses": {}}
    for use, regime in USES:
        scored = []
        for r in rows:
            p90, median, used = _p90(r, regime)
            if p90 is None:
                continue
            grid = None
            if regime is None and r["method"] == "table":
                grid = sun_grid_choice(n, p90)
                if grid is None:  # scored with its finest measured blend added, if any
                    blends = [b["p90"] for rs in (((n.get("ship") or {}).get("sun_grid") or {}).get("pooled") or {}
                                                  ).values() for b in rs if b.get("p90") is not None]
                    scored.append({**r, "p90": p90 + min(blends, default=0.0), "median": median,
                                   "regime_used": used, "qualifies": False})
                    continue
                p90, median = p90 + grid["p90"], (median or 0.0) + (grid.get("median") or 0.0)
            scored.append({**r, "p90": p90, "median": median, "regime_used": used, "grid": grid,
                           "qualifies": p90 <= THRESHOLD})
        ok = [s for s in scored if s["qualifies"]]
        pick = min(ok, key=lambda s: (s["cost_vs_paper"] if s["cost_vs_paper"] is not None else np.inf, s["p90"]),
                   default=None)
        closest = min(scored, key=lambda s: s["p90"], default=None)
        out["uses"][use] = {"regime": regime, "choice": pick["name"] if pick else None,
                            "qualifying": [s["name"] for s in ok],
                            "closest": None if pick or not closest else closest["name"],
                            "scored": [{k: s.get(k) for k in ("name", "p90", "median", "regime_used", "qualifies",
                                                              "cost_vs_paper", "grid")} for s in scored]}
    return out


def _bytes(b) -> str:
    return "—" if b is None else (f"{b / 1e6:.3g} MB" if b >= 1e5 else f"{b} B")


def _use_text(use: str, u: dict, rows: dict) -> str:
    if not u["scored"]:
        return f"<li><b>{R.esc(use)}</b>: not computed (no atlas errors in these numbers).</li>"
    by = {s["name"]: s for s in u["scored"]}
    shown = by[u["choice"] or u["closest"]]
    pooled = (" (all cases pooled: these numbers hold no per-regime atlas)"
              if u["regime"] and shown["regime_used"] is None else "")
    if u["choice"] is None:
        c = shown
        return (f"<li><b>{R.esc(use)}</b>: no method meets the rule{pooled}; the closest is "
                f"<b>{R.esc(c['name'])}</b> (p{QUANTILE:g} CIEDE2000 {R.fmt(c['p90'])} &gt; {THRESHOLD:g}).</li>")
    s, r = by[u["choice"]], rows[u["choice"]]
    pf = r["per_frame"] or {}
    frame = (pf.get("what") or "not computed") + (f" ({R.fmt(pf['host_s'])} s on the host here)"
                                                  if pf.get("host_s") is not None else "")
    grid = s.get("grid")
    if grid:
        frame = (f"tables at sun elevations {R.fmt(grid['spacing_deg'])} deg apart, blended linearly in "
                 f"{R.esc(grid['variable'])} (p{QUANTILE:g} CIEDE2000 of the blend {R.fmt(grid['p90'])}; "
                 f"{grid['tables_for_sun_range']} tables for the sun from the horizon to the zenith)")
    others = [q for q in u["qualifying"] if q != u["choice"]]
    bound = (" (the atlas's and the blend's percentiles added, over different pixels: an estimate, not a strict "
             "bound)") if grid else ""
    pt = (r.get("pathtraced_p90_by_regime") or {}).get(u["regime"]) or r.get("pathtraced_p90")
    over = f"its {pt[2]} path-traced scenes of this use" if u["regime"] and (r.get("pathtraced_p90_by_regime") or {}).get(
        u["regime"]) else f"{pt[2]} path-traced scenes" if pt else ""
    circular = (f" Its atlas references are discrete-ordinates solutions, which this method interpolates, but for the "
                f"scenes inside and above_down on 3-D references (section 1c); against "
                f"the path tracer (its noise and the panels' disturbance of the light included, section 8) its "
                f"p{QUANTILE:g} runs from {R.fmt(pt[0])} to {R.fmt(pt[1])} over {over}"
                + (f"; {pt[3]} of the {pt[2]} above the threshold {THRESHOLD:g}" if len(pt) > 3 and pt[3] else "")
                + "."
                if r["method"] == "table" and pt else "")
    return (f"<li><b>{R.esc(use)}</b>: ship <b>{R.esc(u['choice'])}</b>{pooled}: p{QUANTILE:g} CIEDE2000 "
            f"{R.fmt(s['p90'])} (median {R.fmt(s['median'])}){bound}, {R.fmt(s['cost_vs_paper'])} times the paper's "
            f"cost per pixel; when the sun moves: {frame}."
            + (f" Also within the threshold, at a higher cost: {R.esc(', '.join(others))}." if others else "")
            + circular + "</li>")


def ship_html(n: dict) -> str:
    """The section's body: the methods side by side, the table method under a moving sun,
    and the recommendation per use."""
    rows = candidates(n)
    ship = n.get("ship") or {}
    grid = ship.get("sun_grid") or {}
    overall = (n.get("atlas") or {}).get("overall") or {}
    weighting = next((o.get("weighting") for o in overall.values() if isinstance(o, dict) and o.get("weighting")), "")

    def err(r, regime, key):
        e = r["error"] or {}
        e = (e.get("regimes") or {}).get(regime) or {} if regime else e
        return e.get(key)

    def nc(v):
        return "not computed" if v is None else v

    laws = next(r for r in rows if r["source"] == "laws")
    body = ("<p>Each method's error over the atlas, its cost, its memory and what it needs when the sun moves; "
            "then which to ship where, by a rule stated before its result.</p>")
    body += R.table(
        ["method", "median ΔE00", f"p{QUANTILE:g} ΔE00", f"eye inside p{QUANTILE:g}", f"eye above p{QUANTILE:g}",
         f"vs path tracer p{QUANTILE:g}", "ns per pixel", "cost ÷ paper's", "uniform bytes", "texture bytes",
         "when the sun moves", "host s"],
        [[R.esc(r["name"]), nc(err(r, None, "median")), nc(err(r, None, f"p{QUANTILE:g}")),
          nc(err(r, "inside", f"p{QUANTILE:g}")), nc(err(r, "above", f"p{QUANTILE:g}")),
          f"{R.fmt(r['pathtraced_p90'][0])}–{R.fmt(r['pathtraced_p90'][1])}" if r["pathtraced_p90"] else "—",
          nc(r["ns_per_px"]),
          nc(r["cost_vs_paper"]), nc((r["memory"] or {}).get("uniform_bytes")),
          _bytes((r["memory"] or {}).get("texture_bytes")) if r["memory"] else "not computed",
          R.esc((r["per_frame"] or {}).get("what") or "not computed"), nc((r["per_frame"] or {}).get("host_s"))]
         for r in rows], left=1)
    states = (laws["error"] or {}).get("states")
    body += (f"<p class=small>Errors: CIEDE2000 of what each method's display shows against the atlas's "
             f"references over its pixels (section 4; weighted: {R.esc(weighting)}); the "
             f"paper's method with the shipped joint set. <b>paper (laws)</b>: the same shader with its parameters "
             + (f"from the laws ({R.esc(', '.join(laws['error'].get('keys', [])))}: "
                f"'_heldout' is the law refitted without the state's fold), scored over the laws' {states} haze "
                f"states (each state equally: the median of their medians and of their p{QUANTILE:g}; in its eye inside and "
                f"eye above columns the median of its regime's states' p{QUANTILE:g}, where every other row has the "
                f"pooled atlas p{QUANTILE:g} of that regime's pixels), not over the atlas"
                + _laws_vs_joint(n) if states else "from the laws: not computed (no laws in these numbers)")
             + f". vs path tracer: the range over the path-traced scenes of the corrected methods' p{QUANTILE:g} "
             f"(section 8; it includes the path tracer's noise). Costs: section 8 ({R.esc((n.get('shader_cost') or {}).get('gl_renderer', 'not measured'))}, "
             f"a CPU rasterizer). Memory: the uniforms (float32 values) and tables (float32 RGBA textures) of each "
             f"shader as exported for the {R.esc(ship.get('memory_scene', '—'))} scene. Host s: median wall "
             f"seconds of what the host recomputes for a new sun ({(ship.get('per_frame') or {}).get('repeats', '—')} "
             f"repeats).</p>")
    if grid:
        tex = ((ship.get("memory") or {}).get("table") or {}).get("texture_bytes")
        rb = grid.get("rebuild_s") or {}
        body += "<h3>The table method under a moving sun</h3>" + R.table(
            ["interpolated in", "grid spacing [deg]", "median ΔE00", f"p{QUANTILE:g} ΔE00", "max ΔE00", "images",
             "pixels", "tables, horizon to zenith", "their texture bytes"],
            [[R.esc(v), r["spacing_deg"], r["median"], r["p90"], r["max"], r["images"], r["pixels"],
              r["tables_for_sun_range"], _bytes(tex * r["tables_for_sun_range"]) if tex else "not computed"]
             for v, rs in grid.get("pooled", {}).items() for r in rs], left=1)
        body += (f"<p class=small>{R.esc(grid.get('note', ''))}. Suns scored: "
                 f"{', '.join(R.fmt(c) for c in grid.get('centres_deg', []))} deg, each between the nodes at "
                 f"-/+ half a spacing; scenes {R.esc(', '.join(ship.get('scenes', [])))}; table resolution "
                 f"{R.esc(grid.get('resolution'))} ({_bytes(grid.get('table_bytes'))} as float32 RGB). Rebuilding one "
                 f"table for a new sun instead: {R.fmt(rb.get('median'))} s wall (median of {rb.get('n')} solves, "
                 f"{R.fmt(rb.get('min'))}–{R.fmt(rb.get('max'))} s, on this run's shared cores).</p>")
    else:
        body += "<p>The table method under a moving sun: not computed (no ship stage in these numbers).</p>"
    rec = recommend(n)
    by_name = {r["name"]: r for r in rows}
    body += (f"<h3>What to ship</h3><p>The rule: {R.esc(RULE)}</p><ul>"
             + "".join(_use_text(use, u, by_name) for use, u in rec["uses"].items()) + "</ul>")
    return body + patchy_limits(n.get("patchy_atlas")) + panel_limits(n.get("panel_reference"))


def ship_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Section 9; the recommendation is recorded beside the numbers it came from."""
    n.setdefault("ship", {})["recommendation"] = {**recommend(n), "methods": candidates(n)}
    return ("ship", "9. What to ship", ship_html(n))
