"""Coverage of the calibration's intervals under a correlated misfit with a known answer.

Each replicate is a synthetic image (:mod:`.synthetic`, the analytic ``inside``
geometry) whose reference is the paper's model at KNOWN parameters times
``1 + amplitude * f``, ``f`` a zero-mean unit-RMS misfit field made by a different
mechanism than the likelihood assumes (the likelihood: independent Gaussian pixels,
or those pixels counted by their effective sample size, :mod:`.correlation`), plus
small independent noise:

* ``"study"``: the real relative residual fields of the study's references at their
  MAP (``(m - model) / model``, one per image scene), each replicate one of them
  decimated to the synthetic image's scale (every k-th pixel, so the field keeps its
  size relative to the image), randomly flipped, transposed and circularly shifted,
  cropped to the synthetic image, re-centred and scaled to unit RMS (``amplitude``:
  the real fields' RMS; a field smaller than the image repeats periodically);
* ``"exponential"``: a Matern-1/2 Gaussian random field (correlation ``exp(-r / l)``,
  long tails) of correlation length ``length_px``.

The covered parameter. Under a misspecified model an interval covers the pseudo-true
parameter: the minimiser of the expected (tempered) negative log-likelihood given the
pixels and their weights. Here the misfit has zero expectation at every pixel over the
check's ensemble (uniform shifts and flips of a re-centred field; a stationary zero-mean
random field), and with the discrepancy scale ``s`` at the misfit's amplitude the expected
likelihood is stationary at the generating set (:func:`pseudo_true` finds it numerically;
the result's ``pseudo_true_offset`` is the largest |log ratio| to the generating set), so
the known answer IS the pseudo-true parameter and coverage is measured against it; each
replicate's own fit scatters around it. For the study's real references the covered
parameter is the pseudo-true one of the real misfit, set by the pixels and their
likelihood weights (the subsample, the variances, the linear and perceptual terms), not
the scene's physics.

Per replicate: the MAP (:func:`~.sampling.find_map`, started at the truth: coverage is
a property of the interval, not of the search) and the Laplace covariance (Hessian at
the MAP plus the priors' precision), once with independent pixels and once tempered by
the effective sample size measured at that MAP; with one term the MAP is the same and
only the curvature changes. The interval of lambda, delta and N0 is the MAP +- z sd
in the sampled (log) coordinate; coverage is the fraction of replicates whose interval
holds the truth, with its binomial standard error ``sqrt(p (1 - p) / n)``. The first
``emcee_checks`` replicates are also fitted with the full emcee pipeline (:func:`~.fit.fit`):
the widths of its intervals against the Laplace ones, the truth's place in each posterior
(:func:`pit`, from which :mod:`.recalibration` sets the levels of the intervals the
calibration ships), and the coverage of the posterior's own intervals
(:func:`emcee_coverage`: emcee's quantiles; a parameter the Fisher rule finds
not identified is sampled over its prior, so its interval is prior-wide), with each chain's
convergence and a verdict per parameter and level (:func:`verdict`). Where the study's fields
come named, the coverage is also split by the field each replicate's misfit came from
(``per_source``, for the Laplace and the shipped intervals).

What it found (the report quotes the numbers): under the exponential field the tempered
intervals cover near their nominal level where the independent ones cover about half
as often; under the study's own fields the tempered Laplace ones still under-cover (delta and
N0 most). The effective sample size is measured on the residual at the MAP, and the
parameters absorb the part of the misfit that lies along the model's own gradients (a
large-scale ramp the real fields carry): that part biases the parameters but is missing
from the residual, so its correlation is underestimated. The window of the correlation
sum (``NEFF_WINDOW_NOISE``) does not change this, nor does the image size, and a block
sandwich (Godambe) estimate with 16 blocks covered worse (one-off measurements outside
the pipeline: windows of 0, 1 and 2 standard errors, 48x48 against 24x24 images).
The posterior's own (emcee, equal-tailed) intervals, measured outside the pipeline on 120 replicates under the
full study's four fields (two seeds; 115 chains converged to 50 tau, 5 stopped at the cap,
none fixed, N0 not identified in 26, delta in 15): lambda 68 % .883 +- .029, 95 % .983 +-
.012 (passes; wider than needed at 68 %); delta .500 +- .046 and .900 +- .027, N0 .492 +-
.046 and .900 +- .027 (both under-cover). Before sampling the not-identified parameters
and the ridge shear (40 replicates, 10 chains converged): delta .40 / .65, N0 .325 / .525.
delta and N0 miss together: the misfit moves the fit along their ridge (the light at the
ridge's depth is measured, the position along the ridge is biased beyond its width). A
misfit scale inflation does not mend it: the tempering weight divided by 1.5^2 (24 of those
replicates, paired; not calibrated on held-out fields, a probe only) raised the 95 % coverage
of delta and N0 from .833 to .958 but lowered the 68 % from .58 / .54 to .33, because the wider
posterior runs further along the ridge towards the prior's bound (N0 to 1e3) and its central
interval moves with the prior's extent rather than the data. What mends it is measured on the
check itself: :mod:`.recalibration` widens (or narrows) the posterior's own interval about the MAP to
the level at which the check's fits cover at nominal, and scores that held out.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
from scipy import optimize

from ..model import radiance
from .correlation import effective_size, gaussian_field
from .datasets import Dataset
from .errors import CalibrationInputError, CalibrationWarning
from .fit import fit
from .identifiability import hessian, laplace
from .likelihood import Posterior, Term, subsample
from .parameters import Space
from .sampling import find_map
from .synthetic import scene_params, synthetic_geometry, true_params

#: The replicates' image [px], kind, pixels used per fit, independent noise (relative sd) [1].
COVERAGE_SHAPE = (24, 24)
COVERAGE_KIND = "inside"
COVERAGE_MAX_PIXELS = 240
COVERAGE_REL_NOISE = 0.01
#: The exponential field's amplitude (relative RMS) and correlation length [1], [px].
COVERAGE_GRF_AMPLITUDE = 0.2
COVERAGE_GRF_LENGTH_PX = 3.0
#: The checked intervals: their nominal probability, two-sided normal (68.27 % = +-1 sd; 95 %).
COVERAGE_LEVELS = {"68": 1.0, "95": 1.959963984540054}
#: The parameters whose coverage is checked (sampled in log).
COVERAGE_PARAMS = ("mfp", "delta", "n0")
#: The emcee intervals of the replicates fitted in full (the calibration's quantiles):
#: level -> (lower, upper) quantile key of :data:`~.summary.QUANTILES`.
EMCEE_INTERVALS = {"68": ("p16", "p84"), "95": ("p2.5", "p97.5")}


def relative_residual(ds: Dataset, model_image: np.ndarray) -> np.ndarray:
    """``(m - model) / model`` (H, W), channel mean, NaN outside the valid pixels."""
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.mean((ds.radiance - model_image) / model_image, axis=2)
    return np.where(ds.valid_mask() & np.isfinite(rel), rel, np.nan)


def _study_field(fields: list, shape, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """One replicate's misfit from the study's fields (module docstring) and the index of the
    field it came from."""
    source = int(rng.integers(len(fields)))
    f = np.array(fields[source], dtype=np.float64)
    # keep the field's structure at the scale of the image: every k-th pixel of a larger field
    k = max(1, min(f.shape[0] // shape[0], f.shape[1] // shape[1]))
    f = f[::k, ::k]
    if rng.random() < 0.5:
        f = f[::-1]
    if rng.random() < 0.5:
        f = f[:, ::-1]
    if rng.random() < 0.5:
        f = f.T
    f = np.roll(f, (int(rng.integers(f.shape[0])), int(rng.integers(f.shape[1]))), axis=(0, 1))
    h, w = shape
    f = np.tile(f, (-(-h // f.shape[0]), -(-w // f.shape[1])))[:h, :w]  # a smaller field repeats (periodic)
    f = np.where(np.isfinite(f), f, np.nanmean(f))
    f = f - f.mean()
    rms = float(np.sqrt(np.mean(f**2)))
    return (f / rms if rms > 0 else f), source


def _replicate(truth, geo, clean, field, amplitude, rng, key="synthetic"):
    mean = clean * (1.0 + amplitude * field[..., None])
    var = (COVERAGE_REL_NOISE * clean) ** 2
    mean = mean + np.sqrt(var) * rng.standard_normal(clean.shape[:2])[..., None]  # grey: one noise per pixel
    return Dataset(key, COVERAGE_KIND, scene_params(truth), mean, var, geometry=geo, perceptual=False)


def _point(ds, truth, rng, method, model):
    """MAP and Laplace sd (independent, tempered) of lambda, delta, N0 in log: one replicate."""
    space = Space([ds], False, lin_groups={ds.key: ds.key}, perc_groups={}, grey=True)
    term = Term(ds, subsample(ds.valid_mask(), COVERAGE_MAX_PIXELS, rng), space, method, model)
    theta0 = space.reference_theta()
    for n, v in (("mfp", truth.mfp.mean()), ("delta", truth.delta), ("n0", truth.n0.mean())):
        theta0[space.index[n]] = space.params[space.index[n]].to_theta(float(v))
    post = Posterior([term], space, {"a": space.params[space.index["a"]].to_theta(truth.a)})
    x = find_map(post, theta0[post.free])
    prior_sd = np.array([space.params[i].prior_sd for i in post.free])
    idx = [post.free.index(space.index[n]) for n in COVERAGE_PARAMS]
    out = {"map": x[idx], "true": theta0[[space.index[n] for n in COVERAGE_PARAMS]]}
    out["sd_independent"] = np.sqrt(np.diag(laplace(hessian(post, x), prior_sd)))[idx]
    full = Term(ds, np.flatnonzero(ds.valid_mask().ravel()), space, method, model)
    rec = effective_size(full.standardized_fields(post.full(x)[0])["linear"], ds.valid_mask(), int(term.flat.size))
    term.weights["linear"] = rec["weight"]
    out["sd_tempered"] = np.sqrt(np.diag(laplace(hessian(post, x), prior_sd)))[idx]
    out["neff"] = rec
    return out


def pseudo_true(truth, geo, clean: np.ndarray, amplitude: float, method: str, model) -> dict:
    """The parameter the check's intervals cover: the minimiser of the EXPECTED negative
    log-likelihood over the check's ensemble of data, ``{"mfp", "delta", "n0", "s"}``.

    A replicate's datum is ``clean (1 + amplitude f) + e`` (``f`` unit RMS, zero mean at every
    pixel over the ensemble: uniform circular shifts and flips of a re-centred field, or a
    stationary zero-mean random field; ``e`` the independent noise of variance ``v``), so with
    the model ``mu`` and the likelihood's variance ``V = v + (s mu)^2`` the expected term per
    pixel is ``((mu - clean)^2 + amplitude^2 clean^2 + v) / V + log V``. The stratified
    subsample draws every valid pixel with the same probability and the tempering weight is
    one scalar, so neither moves the minimiser: it is found on every valid pixel, untempered.
    With ``s = amplitude`` the derivative in ``mu`` vanishes at ``mu = clean``
    (``V = v + amplitude^2 clean^2`` cancels the two variance terms), so the minimiser is the
    generating set with ``s = amplitude``: the check's known answer IS the pseudo-true
    parameter; this function finds it numerically, so the check says so from a number."""
    ds = Dataset("pseudo", COVERAGE_KIND, scene_params(truth), clean, (COVERAGE_REL_NOISE * clean) ** 2,
                 geometry=geo, perceptual=False)
    space = Space([ds], False, lin_groups={ds.key: ds.key}, perc_groups={}, grey=True)
    term = Term(ds, np.flatnonzero(ds.valid_mask().ravel()), space, method, model)
    post = Posterior([term], space, {"a": space.params[space.index["a"]].to_theta(truth.a)})
    theta0 = space.reference_theta()
    for n, v in (("mfp", truth.mfp.mean()), ("delta", truth.delta), ("n0", truth.n0.mean()),
                 (f"s[{ds.key}]", max(amplitude, space.params[space.index[f"s[{ds.key}]"]].lo))):
        theta0[space.index[n]] = space.params[space.index[n]].to_theta(float(v))

    def expected_nll(x):
        res, var = term.residuals(post.full(np.atleast_2d(x)))["linear"]
        v = np.sum((res**2 + (amplitude * term.m[None]) ** 2 + term.v[None]) / var + np.log(var), axis=(1, 2))
        return float(0.5 * v[0]) if np.isfinite(v[0]) else 1e300

    x = optimize.minimize(expected_nll, theta0[post.free], method="Powell",
                          options={"xtol": 1e-8, "ftol": 1e-12, "maxfev": 20000}).x
    nat = space.natural(post.full(x[None]))[0]
    return {"mfp": float(nat[space.index["mfp"]]), "delta": float(nat[space.index["delta"]]),
            "n0": float(nat[space.index["n0"]]), "s": float(nat[space.index[f"s[{ds.key}]"]])}


def coverage(n_replicates: int, seed: int, *, mechanism: str = "exponential", study_fields=None,
             amplitude: float | None = None, length_px: float = COVERAGE_GRF_LENGTH_PX, emcee_checks: int = 0,
             method: str = "paper", model=None, progress=None) -> dict:
    """The coverage check (module docstring): ``{"coverage": {misfit model: {param: {level:
    {"p", "se"}}}}, ...}``. ``study_fields``: the relative residual fields for
    ``mechanism="study"`` (a list, or a dict name -> field: the result then also splits the
    coverage by the field each replicate came from, ``"per_source"``); ``amplitude`` defaults
    to their RMS (study) or ``COVERAGE_GRF_AMPLITUDE``."""
    if model is None:
        from .. import model
    if n_replicates < 1:
        raise CalibrationInputError(f"coverage: {n_replicates} replicates: need at least 1", key="coverage")
    names = None
    if mechanism == "study":
        named = study_fields if isinstance(study_fields, dict) else dict(enumerate(study_fields or []))
        named = {k: np.asarray(f, float) for k, f in named.items() if np.isfinite(f).sum() > 16}
        names = list(named) if isinstance(study_fields, dict) else None
        study_fields = list(named.values())
        if not study_fields:
            raise CalibrationInputError("coverage: mechanism 'study' needs residual fields", key="coverage")
        if amplitude is None:
            amplitude = float(np.sqrt(np.nanmean(np.concatenate([(f - np.nanmean(f)).ravel() ** 2
                                                                  for f in study_fields]))))
    elif mechanism == "exponential":
        amplitude = COVERAGE_GRF_AMPLITUDE if amplitude is None else amplitude
    else:
        raise CalibrationInputError(f"coverage: mechanism {mechanism!r}: choose 'study' or 'exponential'",
                                    key="coverage")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    truth = true_params(mfp=(10.0,) * 3, n0=(0.3,) * 3)
    geo = synthetic_geometry(COVERAGE_KIND, COVERAGE_SHAPE)
    clean = radiance(geo, truth, method)
    pseudo = pseudo_true(truth, geo, clean, amplitude, method, model)
    reps, datasets, sources = [], [], []
    for i in range(n_replicates):
        field, source = (_study_field(study_fields, COVERAGE_SHAPE, rng) if mechanism == "study" else
                         (gaussian_field(COVERAGE_SHAPE, length_px, rng, "exponential"), None))
        sources.append(source)
        ds = _replicate(truth, geo, clean, field, amplitude, rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reps.append(_point(ds, truth, rng, method, model))
        if i < emcee_checks:
            datasets.append(ds)
        if progress and (i + 1) % max(1, n_replicates // 5) == 0:
            progress(f"  coverage: {i + 1}/{n_replicates} replicates")
    err = np.array([np.abs(r["map"] - r["true"]) for r in reps])
    cov = _coverage_table(reps, err, np.ones(len(reps), bool))
    out = {"mechanism": mechanism, "amplitude": float(amplitude), "n_replicates": int(n_replicates),
           "length_px": float(length_px) if mechanism == "exponential" else None,
           "shape": list(COVERAGE_SHAPE), "kind": COVERAGE_KIND, "max_pixels": COVERAGE_MAX_PIXELS,
           "rel_noise": COVERAGE_REL_NOISE, "seed": seed, "coverage": cov,
           "nominal": {level: math.erf(z / math.sqrt(2.0)) for level, z in COVERAGE_LEVELS.items()},
           "truth": {"mfp": float(truth.mfp.mean()), "delta": float(truth.delta), "n0": float(truth.n0.mean())},
           "median_weight": float(np.median([r["neff"]["weight"] for r in reps])),
           "median_correlation_length_px": float(np.median([r["neff"]["correlation_length_px"] for r in reps])),
           "sd_log_ratio": {n: float(np.median([r["sd_tempered"][j] / r["sd_independent"][j] for r in reps]))
                            for j, n in enumerate(COVERAGE_PARAMS)},
           "rms_error_over_sd": {m: {n: float(np.sqrt(np.mean((err[:, j] / np.array([r[f"sd_{m}"][j] for r in reps]))
                                                           ** 2)))
                                     for j, n in enumerate(COVERAGE_PARAMS)} for m in ("independent", "tempered")},
           "per_source": ({name: {"replicates": int(sum(np.array(sources) == k)),
                                  "coverage": _coverage_table(reps, err, np.array(sources) == k)}
                           for k, name in enumerate(names)} if names else None),
           "pseudo_true": pseudo,
           "pseudo_true_offset": max(abs(math.log(pseudo[n] / t)) for n, t in (("mfp", float(truth.mfp.mean())),
                                                                            ("delta", float(truth.delta)),
                                                                            ("n0", float(truth.n0.mean())))),
           "covered_parameter": "the pseudo-true parameter: the minimiser of the expected negative log-likelihood "
                                "over the check's ensemble of misfit fields given its pixels and weights "
                                "(pseudo_true); for this check it is the generating set (pseudo_true_offset: the "
                                "largest |log ratio| of the two), which the coverage is measured against. On the "
                                "study's references the intervals cover the pseudo-true parameter of the real "
                                "misfit, set by the pixels and their likelihood weights, not the scene's physics"}
    out["source_names"] = names  # the study fields a replicate's ``source`` indexes (None: unnamed)
    out["emcee_check"] = _emcee_check(datasets, reps, seed, method, model, sources) if datasets else []
    out["emcee_coverage"] = emcee_coverage(out["emcee_check"], names)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _coverage_table(reps: list, err: np.ndarray, keep: np.ndarray) -> dict:
    """``{misfit model: {param: {level: {"p", "se"}}}}`` over the replicates ``keep`` (bool)."""
    n = int(keep.sum())
    cov = {}
    for model_name in ("independent", "tempered"):
        sd = np.array([r[f"sd_{model_name}"] for r in reps])
        cov[model_name] = {}
        for j, name in enumerate(COVERAGE_PARAMS):
            cov[model_name][name] = {}
            for level, z in COVERAGE_LEVELS.items():
                p = float(np.mean(err[keep, j] <= z * sd[keep, j])) if n else float("nan")
                cov[model_name][name][level] = {"p": p, "se": float(np.sqrt(max(p * (1 - p), 1e-12) / max(n, 1)))}
    return cov


def pit(samples: np.ndarray, truth: float) -> float:
    """The probability integral transform of ``truth`` under the posterior ``samples``: the
    fraction of the samples below it (ties count half). Uniform on [0, 1] over replicates
    where the posterior is calibrated; the truth lies inside the central interval of
    probability ``c`` exactly where ``|2 u - 1| <= c``."""
    x = np.asarray(samples, dtype=np.float64)
    return float((np.count_nonzero(x < truth) + 0.5 * np.count_nonzero(x == truth)) / max(x.size, 1))


def _emcee_check(datasets, reps, seed, method, model, sources=None) -> list:
    """Per checked replicate: the full fit's (:func:`~.fit.fit`) intervals against the truth,
    the half-width of its 68 % interval (p16..p84, log) over the tempered Laplace sd (1: the
    same width), its convergence record and which parameters the Fisher rule found not
    identified (sampled with the others, not fixed), the places of the truth and of the MAP in
    each posterior (``pit``: ``{"truth", "map"}`` of :func:`pit`, None for a fixed parameter)
    and the coverage and PITs of the light at the ridge's depth (``ridge``: None without a ridge)."""
    out = []
    for i, ds in enumerate(datasets):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CalibrationWarning)
            res = fit([ds], method=method, seed=seed + 1000 + i, max_pixels=COVERAGE_MAX_PIXELS, model=model,
                      misfit="neff", name=f"coverage-{i}")
        ratios, covered, pits = {}, {}, {}
        samples = dict(zip(res["samples"]["names"], np.asarray(res["samples"]["values"]).T))
        for j, n in enumerate(COVERAGE_PARAMS):
            e = res["params"][n]
            ratios[n] = (None if e["fixed"] else
                         float(0.5 * (np.log(e["p84"]) - np.log(e["p16"])) / reps[i]["sd_tempered"][j]))
            truth = float(np.exp(reps[i]["true"][j]))  # lambda, delta, N0 are sampled in log
            # the posterior's own equal-tailed interval (a structurally fixed parameter's is its one value)
            covered[n] = {level: bool(float(np.mean(e[lo])) <= truth <= float(np.mean(e[hi])))
                          for level, (lo, hi) in EMCEE_INTERVALS.items()}
            pits[n] = (None if e["fixed"] or n not in samples else
                       {"truth": pit(samples[n], truth), "map": pit(samples[n], float(np.mean(e["map"])))})
        conv = res["convergence"]
        # the light at the ridge's depth D, N0 exp(-delta D): the combination the pixels fix
        ridge = (res.get("ridge_light") or {}).get("n0")
        if ridge is not None:
            d_true, n0_true = (float(np.exp(reps[i]["true"][COVERAGE_PARAMS.index(k)])) for k in ("delta", "n0"))
            truth = n0_true * math.exp(-d_true * ridge["depth_m"])
            light = samples["n0"] * np.exp(-samples["delta"] * ridge["depth_m"])
            ridge = {"depth_m": ridge["depth_m"], "pit": {"truth": pit(light, truth), "map": pit(light, ridge["map"])},
                     "covered": {level: bool(ridge[lo] <= truth <= ridge[hi])
                                 for level, (lo, hi) in EMCEE_INTERVALS.items()}}
        out.append({"width_ratio": ratios, "covered": covered, "pit": pits, "ridge": ridge,
                    "converged": conv["converged"],
                    "n_tau": conv["n_tau"], "n_steps": conv["n_steps"], "acceptance": conv["acceptance"],
                    "wall_time_s": res["wall_time_s"],
                    "fixed": [n for n in res["fixed"] if n != "a"],
                    "not_identified": [n for n in res.get("not_identified", []) if n in COVERAGE_PARAMS],
                    "source": None if sources is None else sources[i],
                    "weight": res["misfit"]["per_dataset"][ds.key]["linear"]["weight"]})
    return out


def emcee_coverage(checks: list, names=None) -> dict | None:
    """Coverage of the posterior's own intervals (emcee's 16-84 % and 2.5-97.5 %) over
    the replicates fitted by emcee: ``{"n", "fixed", "not_identified": {param: count},
    "converged", "coverage": {param: {level: {"p", "se", "nominal", "verdict"}}},
    "per_source": {field: the same} | None}``. ``verdict`` (:func:`verdict`) is the rule
    applied to the numbers, never typed."""
    if not checks:
        return None
    out = _emcee_table(checks)
    if names and any(c.get("source") is not None for c in checks):
        out["per_source"] = {name: _emcee_table([c for c in checks if c.get("source") == k])
                             for k, name in enumerate(names) if any(c.get("source") == k for c in checks)}
    else:
        out["per_source"] = None
    return out


#: The coverage verdict: the nominal level within this many binomial standard errors (of the
#: nominal level, sqrt(q (1 - q) / n)) of the measured fraction passes [1].
VERDICT_SIGMAS = 2.0


def verdict(p: float, nominal: float, n: int) -> str:
    """``"pass"`` where ``|p - nominal| <= VERDICT_SIGMAS sqrt(nominal (1 - nominal) / n)``, else
    ``"under-covers"`` or ``"over-covers"`` (the standard error of the nominal level: it is not
    zero where every replicate covered)."""
    tol = VERDICT_SIGMAS * math.sqrt(nominal * (1.0 - nominal) / max(n, 1))
    return "pass" if abs(p - nominal) <= tol else ("under-covers" if p < nominal else "over-covers")


def _emcee_table(checks: list) -> dict:
    n = len(checks)
    cov = {name: _level_table([c["covered"][name] for c in checks]) for name in COVERAGE_PARAMS}
    return {"n": n, "fixed": {name: int(sum(name in c["fixed"] for c in checks)) for name in COVERAGE_PARAMS},
            "not_identified": {name: int(sum(name in c.get("not_identified", []) for c in checks))
                               for name in COVERAGE_PARAMS},
            "converged": int(sum(bool(c["converged"]) for c in checks)),
            "median_n_tau": float(np.median([c.get("n_tau", float("nan")) for c in checks])),
            "coverage": cov, "identified_only": _identified_only(checks), "ridge_light": _ridge_table(checks)}


def _level_table(hits: list) -> dict:
    """``{level: {"p", "se", "n", "nominal", "verdict"}}`` of per-fit ``{level: covered}``."""
    n = len(hits)
    out = {}
    for level, z in COVERAGE_LEVELS.items():
        p = float(np.mean([h[level] for h in hits]))
        q = math.erf(z / math.sqrt(2.0))
        out[level] = {"p": p, "se": float(np.sqrt(max(p * (1 - p), 1e-12) / n)), "n": n, "nominal": q,
                      "verdict": verdict(p, q, n)}
    return out


def _identified_only(checks: list) -> dict:
    """The shipped intervals' coverage over the fits where each parameter was identified
    (``{param: level table}``; a parameter identified in no fit is left out)."""
    out = {}
    for name in COVERAGE_PARAMS:
        kept = [c["covered"][name] for c in checks if name not in (c.get("not_identified") or [])]
        if kept:
            out[name] = _level_table(kept)
    return out


def _ridge_table(checks: list) -> dict | None:
    """Coverage of the light at the ridge's depth, ``N0 exp(-delta D)``, over the fits that had
    a ridge (a free delta with a positive N0-delta slope), with the median ``D`` [m]; None
    where no fit had one."""
    kept = [c["ridge"] for c in checks if c.get("ridge")]
    if not kept:
        return None
    return {**_level_table([r["covered"] for r in kept]),
            "median_depth_m": float(np.median([r["depth_m"] for r in kept]))}
