"""Intervals recalibrated on the coverage check: the posterior interval about the MAP whose
probability is set so that, over the check's emcee fits, it covers the known answer as often as
it claims.

Why. The coverage check (:mod:`.coverage`) fits synthetic images whose misfit is one of the
study's own residual fields and finds that emcee's equal-tailed 16-84 % interval of delta and
of N0 holds the known answer in about half the fits (the report quotes the figures). Two
causes: on the N0-delta ridge the posterior is skewed and its mode, where the answer tends to
lie, sits off-centre, so the equal-tailed interval can leave both out; and the part of the
misfit along the model's gradients moves the fit along the ridge but is absorbed by the
parameters, so the residual the tempering measures cannot see it (:mod:`.coverage`, "What it
found"). The first is mended by the interval's shape (about the MAP, below); for the second no
estimate from one image's residual suffices, but the check's ensemble measures it, and the
level of the interval is set there.

What. The interval a fit ships holds the shipped value, the MAP, and splits its posterior
probability ``c`` on either side of it in proportion to the posterior's mass there: with ``m``
the MAP's place in the posterior (its CDF), the interval runs from the quantile ``m (1 - c)``
to the quantile ``m + c (1 - m)`` (for a symmetric posterior, ``m = 1/2``, the central
interval). For each checked parameter (lambda, delta, N0, and the light at the ridge's depth)
and fit ``i`` of the check, ``u_i`` is where the known answer falls in the fit's posterior and
``m_i`` where its MAP falls (:func:`~.coverage.pit`); the truth lies inside the interval of
probability ``c`` exactly where the score ``s_i = (m_i - u_i) / m_i`` (below the MAP) or
``(u_i - m_i) / (1 - m_i)`` (above it) is at most ``c``. The recalibrated level for a nominal
probability ``q`` is the split-conformal quantile of the scores (Vovk, Gammerman & Shafer
2005; Angelopoulos & Bates 2023, sec. 1): ``c = s_(k)``, the ``k``-th smallest of the ``n``
scores, ``k = ceil(q (n + 1))``. For a new fit exchangeable with the check's, its interval of
probability ``c`` then covers with probability at least ``q``. Where ``k > n`` the check has
too few fits to set the level and ``c`` is 1 (the whole sampled range, ``reachable:
false``). ``c > q`` widens the posterior's interval, ``c < q`` narrows it; the rule asks
for in-sample coverage ``k / n``, at least ``q``, so a level a little above ``q`` can come
from the rule alone, and whether the posterior's own interval is over- or underconfident is
read from its coverage at ``q`` (``own_about_map``). Why about the MAP, not central: a
skewed posterior's central interval of a small probability can leave out its own mode, the
value the calibration ships.

Validated on what set it not. In-sample the recalibrated intervals cover ``q`` by
construction, so the check that can fail is held out: leave-one-field-out (the level set on
the fits whose misfit came from the other study fields, scored on the fits of the field left
out; :func:`held_out`) and, in the study's coverage stage, fits under exponential-kernel
misfits, a mechanism none of the levels saw (:func:`coverage_at`).

The assumption stated. The levels are measured on the check's synthetic problem (the
analytic ``inside`` geometry, its pixels and the study's residual fields) and applied to the
study's fits; they transfer as far as those fits' posteriors are as over- or under-confident
as the check's, which the held-out scores test across fields and mechanisms, not across
geometries. The covered parameter is the check's pseudo-true one (:mod:`.coverage`).
"""

from __future__ import annotations

import math

import numpy as np

from .coverage import COVERAGE_LEVELS, COVERAGE_PARAMS, VERDICT_SIGMAS, pit, verdict

#: The quantities recalibrated: the coverage check's parameters and the ridge light.
RECALIBRATED = COVERAGE_PARAMS + ("ridge",)


def nominal(level: str) -> float:
    """The probability of a checked level (``"68"``: 0.6827, ``"95"``: 0.95)."""
    return math.erf(COVERAGE_LEVELS[level] / math.sqrt(2.0))


def anchored_score(u: float, m: float) -> float:
    """The score of a truth at posterior CDF ``u`` about a MAP at ``m``: the smallest posterior
    probability ``c`` whose interval about the MAP (module docstring) holds it."""
    if u < m:
        return (m - u) / m
    return (u - m) / (1.0 - m) if m < 1.0 else 0.0


def score(check: dict, name: str) -> float | None:
    """One check fit's score (:func:`anchored_score`) for ``name`` (a parameter or ``"ridge"``;
    None where the fit has no PIT for it: a fixed parameter, no ridge)."""
    p = (check.get("ridge") or {}).get("pit") if name == "ridge" else (check.get("pit") or {}).get(name)
    return None if p is None else anchored_score(float(p["truth"]), float(p["map"]))


def conformal_level(scores, q: float) -> dict:
    """``{"c", "k", "n", "reachable"}``: the split-conformal level of nominal probability ``q``
    from the fits' scores (:func:`score`, module docstring)."""
    s = np.sort(np.asarray([x for x in scores if x is not None], dtype=np.float64))
    n = int(s.size)
    k = int(math.ceil(q * (n + 1) - 1e-12))
    if n == 0 or k > n:
        return {"c": 1.0, "k": k, "n": n, "reachable": False}
    return {"c": float(s[k - 1]), "k": k, "n": n, "reachable": True}


def levels(checks: list) -> dict:
    """``{quantity: {level: conformal_level}}`` over all the checks' fits."""
    return {name: {lv: conformal_level([score(c, name) for c in checks], nominal(lv)) for lv in COVERAGE_LEVELS}
            for name in RECALIBRATED if any(score(c, name) is not None for c in checks)}


def _table(hits: dict) -> dict:
    """``{level: {"p", "se", "n", "nominal", "verdict"}}`` of per-level lists of covered flags."""
    out = {}
    for lv, h in hits.items():
        n = len(h)
        p = float(np.mean(h)) if n else float("nan")
        out[lv] = {"p": p, "se": float(math.sqrt(max(p * (1 - p), 1e-12) / max(n, 1))), "n": n,
                   "nominal": nominal(lv), "verdict": verdict(p, nominal(lv), n) if n else "no fits"}
    return out


def coverage_at(checks: list, lv_table: dict) -> dict:
    """The coverage of the intervals at the levels ``lv_table`` (:func:`levels`) over ``checks``
    (fits the levels were not set on): ``{quantity: {level: {"p", "se", "n", "nominal",
    "verdict"}}}``."""
    out = {}
    for name, per in lv_table.items():
        hits = {lv: [score(c, name) <= per[lv]["c"] for c in checks if score(c, name) is not None]
                for lv in per}
        if any(hits.values()):
            out[name] = _table(hits)
    return out


def held_out(checks: list, names: list | None) -> dict | None:
    """Leave-one-field-out: each study field's fits scored at the levels set on the other
    fields' fits, pooled (``{"pooled": {quantity: level table}, "per_source": {field:
    {quantity: level table}}}``); None where the fits' fields are not named or fewer than two."""
    sources = sorted({c.get("source") for c in checks if c.get("source") is not None})
    if not names or len(sources) < 2:
        return None
    pooled: dict = {}
    per_source = {}
    for k in sources:
        inside = [c for c in checks if c.get("source") == k]
        table = levels([c for c in checks if c.get("source") != k])
        per_source[names[k]] = coverage_at(inside, table)
        for name, per in table.items():
            for lv in per:
                pooled.setdefault(name, {}).setdefault(lv, []).extend(
                    score(c, name) <= per[lv]["c"] for c in inside if score(c, name) is not None)
    return {"pooled": {name: _table(h) for name, h in pooled.items()}, "per_source": per_source}


def own_about_map(checks: list) -> dict:
    """The coverage of the posterior's own interval about the MAP at the nominal probability
    (no recalibration) over ``checks``, as :func:`coverage_at`."""
    return coverage_at(checks, {q: {lv: {"c": nominal(lv)} for lv in COVERAGE_LEVELS} for q in RECALIBRATED})


def minimum_passing(level: str, n: int) -> float:
    """The lowest coverage over ``n`` fits the verdict still calls a pass at ``level``
    (:func:`~.coverage.verdict`: nominal less two binomial standard errors of the nominal)."""
    q = nominal(level)
    return q - VERDICT_SIGMAS * math.sqrt(q * (1.0 - q) / max(n, 1))


def recalibration(checks: list, names: list | None) -> dict | None:
    """The recalibrated levels and their held-out check (``emcee_coverage.recalibrated`` of the
    coverage result): ``{"levels", "held_out", "own_about_map", "rule"}`` (``own_about_map``: the
    coverage of the posterior's own interval about the MAP at the nominal probability, the
    intervals before their level is set); None without emcee fits."""
    if not checks:
        return None
    lv_table = levels(checks)
    return {"levels": lv_table, "held_out": held_out(checks, names), "own_about_map": own_about_map(checks),
            "rule": "split-conformal level c = the ceil(q (n + 1))-th smallest score over the check's emcee fits "
                    "(score: the posterior probability of the smallest interval about the fit's MAP that holds the "
                    "known answer); shipped interval = posterior quantiles m (1 - c) and m + c (1 - m), m the MAP's "
                    "posterior CDF (analysis/calibration/recalibration.py)"}


def interval(values, c: float, anchor: float) -> list:
    """The interval of probability ``c`` of ``values`` about ``anchor`` (the MAP; module
    docstring): ``[lo, hi]``, widened to hold ``anchor`` where the samples' quantiles at
    ``c = 0`` (or a MAP beyond every sample) would miss it."""
    x = np.asarray(values, dtype=np.float64)
    m = pit(x, anchor)
    lo, hi = np.percentile(x, [100.0 * m * (1.0 - c), 100.0 * (m + c * (1.0 - m))])
    return [float(min(lo, anchor)), float(max(hi, anchor))]


def _quantity(param: str) -> str | None:
    """The recalibrated quantity a fit's parameter takes its level from (``mfp_g`` -> ``mfp``)."""
    base = param.split("_")[0]
    return base if base in COVERAGE_PARAMS else None


def apply(result: dict, samples: dict, lv_table: dict) -> None:
    """Put the recalibrated intervals into one fit's ``result`` (in place): each free lambda,
    delta and N0 entry of ``result["params"]`` gets ``"calibrated": {level: [lo, hi]}`` and
    ``"calibrated_level": {level: c}`` (a fixed one its one value), and each ``ridge_light``
    entry the same from the ridge's level. ``samples``: the fit's ``{"names", "values"}``
    (natural units)."""
    values = dict(zip(samples["names"], np.asarray(samples["values"], dtype=np.float64).T))
    for name, entry in result["params"].items():
        q = _quantity(name)
        if q is None or q not in lv_table:
            continue
        per = lv_table[q]
        entry["calibrated_level"] = {lv: per[lv]["c"] for lv in per}
        entry["calibrated"] = {lv: ([entry["map"], entry["map"]] if entry["fixed"] or name not in values
                                    else interval(values[name], per[lv]["c"], entry["map"])) for lv in per}
    per = lv_table.get("ridge")
    for name, entry in (result.get("ridge_light") or {}).items():
        if per is None or name not in values or "delta" not in values:
            continue
        light = values[name] * np.exp(-values["delta"] * entry["depth_m"])
        entry["calibrated_level"] = {lv: per[lv]["c"] for lv in per}
        entry["calibrated"] = {lv: interval(light, per[lv]["c"], entry["map"]) for lv in per}
