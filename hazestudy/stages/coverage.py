"""The coverage check of the calibration's intervals under exponential-kernel misfits,
beside the calibration's own check under the study's residual fields: the same synthetic
problem (:func:`analysis.calibration.coverage.coverage`) with a Gaussian random field of
another kernel and stated correlation lengths as the misfit, a mechanism unlike both the
likelihood's and the study's fields. With ``emcee_checks`` its first replicates are also
fitted by emcee, and the intervals the calibration ships (the posterior's at the levels
recalibrated on the study fields' check, :mod:`analysis.calibration.recalibration`) are
scored on them: held out by mechanism, since no level saw these fields."""

from __future__ import annotations

from analysis.calibration.coverage import coverage
from analysis.calibration.recalibration import coverage_at, own_about_map

from .context import Context

#: Offset of the check's seeds from the study's (one per correlation length, in order).
KERNEL_SEED_OFFSET = 3000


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
