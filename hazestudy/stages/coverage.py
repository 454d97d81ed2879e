"""The coverage check of the calibration's intervals under exponential-kernel misfits,
beside the calibration's own check under the study's residual fields: the same synthetic
problem (:func:`analysis.calibration.coverage.coverage`) with a Gaussian random field of
another kernel and stated correlation lengths as the misfit, a mechanism unlike both the
likelihood's and the study's fields. With ``emcee_checks`` its first replicates are also
fitted by emcee, and the intervals the calibration ships (the posterior's at the levels
recalibrated on the study fields' check, :mod:`analysis.calibration.recalibration`) are
scored on them: held out by mechanism, since no level saw these fields."""

from __future__ import annotations

import math

from analysis.calibration.coverage import COVERAGE_PARAMS, coverage
from analysis.calibration.recalibration import coverage_at, levels, minimum_passing, nominal, own_about_map

from .context import Context

#: Offset of the check's seeds from the study's (one per correlation length, in order).
KERNEL_SEED_OFFSET = 3000


def held_out_levels(cov: dict | None) -> dict:
    """``{field: {quantity: {level: conformal_level}}}``: the levels the leave-one-field-out
    check scores each field's fits at, re-set from the stored check fits' PITs by the shipped
    rule (:func:`analysis.calibration.recalibration.levels`) on the other fields' fits."""
    checks, names = (cov or {}).get("emcee_check") or [], (cov or {}).get("source_names")
    sources = sorted({c.get("source") for c in checks if c.get("source") is not None})
    if not names or len(sources) < 2:
        return {}
    return {names[k]: levels([c for c in checks if c.get("source") != k]) for k in sources}


def miss_chance(level: str, n: int) -> float:
    """The chance that ``n`` fits that cover with exactly the nominal probability of ``level``
    are called under-covering by the verdict (binomial, exact)."""
    q, edge = nominal(level), minimum_passing(level, n)
    return float(sum(math.comb(n, x) * q ** x * (1 - q) ** (n - x) for x in range(n + 1) if x / n < edge))


def _near_bound(name: str, values) -> bool:
    from .parameters import near_prior_bound
    return near_prior_bound(name, values)


def outside_domain(key: str, fit: dict, cov: dict | None) -> list:
    """Why a study fit lies outside the problem the levels were set on (the coverage check's
    emcee fits): its geometry, being a joint fit or a depth profile, an unconverged chain, a
    parameter not identified that every check fit identified, a MAP or a 95 % posterior end on
    a prior bound, its likelihood weight or ridge depth outside the check fits' range. Empty
    where none applies."""
    checks = (cov or {}).get("emcee_check") or []
    if not checks:
        return []
    why = []
    kind = str(fit.get("kind") or key)
    if key == "joint" or "+" in kind:
        why.append("a joint fit over several scenes")
    elif kind == "probe":
        why.append("a depth profile, no image")
    elif kind != cov.get("kind"):
        why.append(f"the {kind} geometry (the check's: {cov.get('kind')})")
    if not (fit.get("convergence") or {}).get("converged", True):
        why.append("its chain stopped at the step cap")
    never = {q for q in COVERAGE_PARAMS if not any(q in (c.get("not_identified") or []) for c in checks)}
    words = {"mfp": "lambda", "delta": "delta", "n0": "N0"}
    unident = [q for q in fit.get("not_identified") or [] if q in never]
    if unident:
        why.append(f"{', '.join(words.get(q, q) for q in unident)} not identified (identified in every check fit)")
    params = fit.get("params") or {}
    base = {p: p.split("_")[0] for p in params}
    on_map = [p for p, v in params.items() if base[p] in ("mfp", "delta") and not v.get("fixed")
              and v.get("map") is not None and _near_bound(base[p], [v["map"]])]
    if on_map:
        why.append(f"MAP of {', '.join(on_map)} on a prior bound")
    tail = [p for p, v in params.items() if p not in on_map and base[p] in ("mfp", "delta") and not v.get("fixed")
            and (v.get("at_prior_bound") or v.get("interval_at_prior_bound")
                 or (v.get("p2.5") is not None and _near_bound(base[p], [v["p2.5"], v["p97.5"]])))]
    if tail:
        why.append(f"95 % posterior interval of {', '.join(tail)} reaching a prior bound")
    w = [float(c["weight"]) for c in checks if c.get("weight") is not None]
    fw = [float(d["linear"]["weight"]) for d in ((fit.get("misfit") or {}).get("per_dataset") or {}).values()
          if (d.get("linear") or {}).get("weight") is not None]
    if w and fw and (min(fw) < min(w) or max(fw) > max(w)):
        why.append(f"likelihood weight {min(fw):.3g}" + (f"–{max(fw):.3g}" if max(fw) != min(fw) else "")
                   + f" outside the check fits' {min(w):.3g}–{max(w):.3g}")
    depths = [c["ridge"]["depth_m"] for c in checks if c.get("ridge")]
    fd = [float(r["depth_m"]) for r in (fit.get("ridge_light") or {}).values() if r.get("depth_m") is not None]
    if depths and fd and (min(fd) < min(depths) or max(fd) > max(depths)):
        why.append(f"ridge depth {min(fd):.3g} m outside the check fits' {min(depths):.3g}–{max(depths):.3g} m")
    return why


def study_fits(cal: dict) -> dict:
    """``{key: fit}``: the calibration's per-scene fits and its joint fit (where made)."""
    return dict(cal.get("scenes") or {}) | ({"joint": cal["joint"]} if cal.get("joint") else {})


def recalibration_scope(ctx: Context) -> None:
    """Stage: where the recalibrated intervals are tested, into ``numbers["recalibration_scope"]``:
    the levels the by-field check re-set (``held_out_levels``) and each study fit's
    differences from the check's problem (``outside_check``, empty: within it on these counts).
    Absent without a recalibration."""
    cal = ctx.numbers.get("calibration") or {}
    cov = cal.get("coverage")
    if not ((cov or {}).get("emcee_coverage") or {}).get("recalibrated"):
        return
    fits = study_fits(cal)
    ctx.numbers["recalibration_scope"] = {"held_out_levels": held_out_levels(cov),
                                          "outside_check": {k: outside_domain(k, f, cov) for k, f in fits.items()}}


def coverage_kernels(ctx: Context) -> None:
    """Stage: one coverage check per correlation length of the preset's ``coverage_kernels``
    into ``numbers["coverage_kernels"]`` (absent without that block)."""
    cfg = ctx.study.coverage_kernels
    n = int(cfg.get("replicates", 0)) if cfg else 0
    if n <= 0 or not cfg.get("lengths_px"):
        return
    method = ctx.study.calibration.get("method", "paper")
    checks = min(int(cfg.get("emcee_checks", 0)), n)
    levels = ((((ctx.numbers.get("calibration") or {}).get("coverage") or {}).get("emcee_coverage") or {})
              .get("recalibrated") or {}).get("levels")
    out = []
    for i, length in enumerate(cfg["lengths_px"]):
        ctx.progress.info(f"coverage check: {n} replicates, exponential-kernel misfit of length {length:g} px"
                          + (f", {checks} of them fitted by emcee" if checks else ""))
        res = coverage(n, ctx.study.seed + KERNEL_SEED_OFFSET + i, mechanism="exponential",
                       length_px=float(length), method=method, emcee_checks=checks, progress=ctx.progress.info)
        # the shipped intervals (levels set on the study fields' check) on fits they were not set on
        res["recalibrated_coverage"] = coverage_at(res["emcee_check"], levels) if levels and checks else None
        # beside them, the posterior's own interval about the MAP at the nominal probability
        res["own_about_map"] = own_about_map(res["emcee_check"]) if checks else None
        out.append(res)
    ctx.numbers["coverage_kernels"] = out
