"""Stage 6: the report page, its figures and its numbers (JSON and CSV)."""

from __future__ import annotations

import time
from pathlib import Path

from analysis import report as R
from analysis.jsonio import write_json

from hazestudy.infra import paths
from .colour import colour_section
from .context import Context
from .report_inputs import calibration_section, references_section, repro_section
from .report_intervals import intervals_section
from .report_laws import laws_section
from .report_results import (
    atlas_section,
    corrected_section,
    side_section,
    slips_section,
    stability_section,
    time_section,
)
from .report_panel import panel_reference_html
from .report_patchy import patchy_html
from .report_sections import glance_html, recommended_html
from .report_ship import ship_section
from .report_util import figure_html, write_csv


def report(ctx: Context) -> Path:
    """Stage: the report page ``index.html`` with its figures, ``numbers.json`` and CSV tables."""
    n = ctx.numbers
    n["wall_time_s"] = time.perf_counter() - ctx.started
    n["tasks"] = task_summary(ctx.runner.records, ctx.runner.name)
    # the rendering the study's images cost when they were made (their headers), each distinct
    # render once: unlike this run's wall time, it does not shrink when renders are reused
    n["study"]["render_seconds"] = sum({r["file"]: r.get("wall_time_s") or 0
                                        for r in n.get("renders", {}).values()}.values())
    out = paths.report_dir(ctx.out)
    sections = [section(ctx, n) for section in SECTIONS]
    write_json(out / "numbers.json", n)
    write_csv(out / "stability.csv", ["part", "case", "finite", "criterion", "time_s", "result"],
               [[r["part"], r["case"], r.get("finite"), r.get("criterion"), r.get("time_s"), r.get("result")]
                for r in n.get("stability", [])])
    write_csv(out / "errors.csv", ["render", "method", "params", "median_abs_rel", "median_de00", "model_error_share"],
               [[jid, m, w, s["haze"]["rel"]["median"], s["haze"]["de00"]["median"], s["haze"]["attribution"]["model error"]]
                for jid, e in n.get("evaluation", {}).items() for m, r in e["methods"].items() for w, s in r.items()])
    return R.write(out / "index.html", f"hazestudy: Renk (2011) haze model against path-traced and discrete-"
                                       f"ordinates ground truth ({ctx.study.name} study)", sections, n)


def task_summary(records: list[dict], where: str) -> dict:
    """The run's tasks (renders, geometry passes, calibrations): how many ran, and their
    CPU-hours (seconds x threads kept busy); work reused from disk costs (nearly) none."""
    done = [r for r in records if not r["failed"]]
    return {"where": where, "n": len(records), "failed": len(records) - len(done),
            "cpu_hours": sum(r["seconds"] * r["threads"] for r in done) / 3600.0, "records": records}


def glance_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """The page's opening: the verdict map, the verdicts in words, the targets' contrast."""
    return ("glance", "At a glance", figure_html(ctx, "glance_map") + glance_html(n)
            + "".join(figure_html(ctx, k) for k in ctx.figures if k.startswith("contrast_")))


def recommended_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """The parameter set a shader should ship, with its validity."""
    return ("recommended", "Recommended parameters for shaders", recommended_html(n))


def patchy_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Beside the atlas: where the methods break as the haze becomes patchy."""
    return ("patchy", "4b. Patchy haze in the atlas", patchy_html(ctx, n.get("patchy_atlas") or {})
            or "<p>No patchy_atlas block in the preset.</p>")


def panel_reference_section(ctx: Context, n: dict) -> tuple[str, str, str]:
    """Beside the references: the converged ones near the panels (perturbation estimator)."""
    return ("panel_reference", "1c. 3-D references near the panels (perturbation estimator)",
            panel_reference_html(ctx, n.get("panel_reference") or {}))


#: The report's sections, in the page's order.
SECTIONS = (glance_section, recommended_section, repro_section, references_section, panel_reference_section,
            calibration_section,
            intervals_section, side_section, atlas_section, patchy_section, time_section, stability_section, slips_section,
            corrected_section, laws_section, colour_section, ship_section)
