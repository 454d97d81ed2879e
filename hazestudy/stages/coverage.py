"""The coverage check of the calibration's intervals under exponential-kernel misfits,
beside the calibration's own check under the study's residual fields: the same synthetic
problem (:func:`analysis.calibration.coverage.coverage`) with a Gaussian random field of
another kernel and stated correlation lengths as the misfit, a mechanism unlike both the
likelihood's and the study's fields."""

from __future__ import annotations

from analysis.calibration.coverage import coverage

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
    out = []
    for i, length in enumerate(cfg["lengths_px"]):
        ctx.progress.info(f"coverage check: {n} replicates, exponential-kernel misfit of length {length:g} px")
        out.append(coverage(n, ctx.study.seed + KERNEL_SEED_OFFSET + i, mechanism="exponential",
                            length_px=float(length), method=method, progress=ctx.progress.info))
    ctx.numbers["coverage_kernels"] = out
