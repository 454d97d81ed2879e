"""The calibration of a study: every scene on its own and all jointly (:func:`~.fit.fit`),
with the held-out validation (:mod:`.validation`) and the coverage check
(:mod:`.coverage`) on request; the result file."""

from __future__ import annotations

import time
from pathlib import Path

from ..jsonio import write_json
from . import settings as S
from .corner import corner_plot
from .coverage import coverage
from .datasets import joint_compatible
from .errors import MixedScenesError
from .fit import fit
from .recalibration import apply as apply_levels, recalibration
from .validation import validate


def calibrate(datasets, *, method: str = "paper", seed: int, joint: bool = True, progress=None,
              max_pixels: int | None = None, figures_dir=None, holdout_blocks: int = 0, coverage_replicates: int = 0,
              coverage_mechanism: str = "study", coverage_emcee_checks: int = 0, **kwargs) -> dict:
    """Fit every dataset on its own and (when they share the haze) all jointly.

    Returns the JSON-ready ``{"method", "seed", "scenes": {key: result}, "joint": result}``
    of ``calibration.json``. ``max_pixels``: pixels per scene (None: ``CAL_MAX_PIXELS``,
    0: all). ``figures_dir``: where corner plots go (``corner_<key>.png``; None: no
    plots). Per-scene fits use seeds ``seed + i``, the joint fit ``seed + len(datasets)``.
    ``holdout_blocks`` > 0: add the held-out validation (that many blocks per image side and
    folds) and the regime fits (:mod:`.validation`, ``"validation"``); ``coverage_replicates`` > 0: add the coverage check
    (:mod:`.coverage`, ``"coverage"``) with that many replicates, misfit ``coverage_mechanism``
    (``"study"``: the per-scene fits' own residual fields; ``"exponential"``) and
    ``coverage_emcee_checks`` replicates also fitted by emcee; with those, every fit's lambda,
    delta, N0 and ridge light also get the intervals recalibrated on them
    (:mod:`.recalibration`: ``"calibrated"`` beside the posterior quantiles, the check's
    ``emcee_coverage.recalibrated``). Other keywords go to :func:`fit`.
    """
    datasets = list(datasets)
    if max_pixels is None:
        max_pixels = S.CAL_MAX_PIXELS
    kwargs["max_pixels"] = max_pixels if max_pixels > 0 else None
    keys = [d.key for d in datasets]
    if len(set(keys)) != len(keys):
        raise MixedScenesError(f"duplicate dataset keys {keys}", keys=keys)
    out = {"method": method, "seed": seed, "scenes": {}, "joint": None}
    fields = {}  # the per-scene fits' relative residual fields (the coverage check's misfit)
    for i, d in enumerate(datasets):
        if progress:
            progress(f"calibrate {d.key} ({d.kind}, {i + 1}/{len(datasets)})")
        out["scenes"][d.key] = fit([d], method=method, seed=seed + i, progress=progress, name=d.key,
                                   residual_fields=fields, **kwargs)
    if joint and len(datasets) > 1:
        diff = joint_compatible(datasets)
        if diff:
            out["joint"] = {"skipped": f"scenes differ in {diff}: no shared lambda, delta, N0"}
        else:
            if progress:
                progress(f"calibrate jointly over {keys}")
            out["joint"] = fit(datasets, method=method, seed=seed + len(datasets), joint_groups=True,
                               progress=progress, name="joint", **kwargs)
    samples = {}
    for key, res in list(out["scenes"].items()) + [("joint", out["joint"])]:
        if res and "samples" in res:
            samples[key] = res.pop("samples")
            if figures_dir is not None:
                res["corner_plot"] = str(corner_plot(samples[key], Path(figures_dir) / f"corner_{key}.png", title=key))
    if holdout_blocks > 0:
        t0 = time.perf_counter()
        out["validation"] = validate(datasets, out, method=method, seed=seed + 1000, max_pixels=kwargs["max_pixels"],
                                     model=kwargs.get("model"), progress=progress, blocks=int(holdout_blocks))
        out["validation"]["wall_time_s"] = time.perf_counter() - t0
    if coverage_replicates > 0:
        if progress:
            progress(f"coverage check: {coverage_replicates} replicates, misfit {coverage_mechanism}")
        mech = coverage_mechanism if fields or coverage_mechanism != "study" else "exponential"
        out["coverage"] = coverage(int(coverage_replicates), seed + 2000, mechanism=mech,
                                   study_fields=dict(fields), emcee_checks=int(coverage_emcee_checks),
                                   method=method, model=kwargs.get("model"), progress=progress)
        out["coverage"]["fields_from"] = sorted(fields) if mech == "study" else []
        emc = out["coverage"].get("emcee_coverage")
        if emc is not None:
            emc["recalibrated"] = recalibration(out["coverage"]["emcee_check"], out["coverage"]["source_names"])
            # the intervals the calibration ships: the posterior's at the recalibrated levels
            for key, res in list(out["scenes"].items()) + [("joint", out["joint"])]:
                if key in samples:
                    apply_levels(res, samples[key], emc["recalibrated"]["levels"])
    return out


def write_calibration(result: dict, path) -> Path:
    """Write a calibration result (``calibration.json``) atomically to ``path``."""
    return write_json(Path(path), result)
