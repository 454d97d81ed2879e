"""Small pieces of the report page: a registered figure as HTML, a CSV table."""

from __future__ import annotations

import csv
from pathlib import Path

from analysis import report as R
from analysis.atomic import atomic_path

from hazestudy.infra import paths

from .context import Context


def figure_html(ctx: Context, name: str) -> str:
    """The figure registered as ``name`` in ``ctx.figures``, or nothing if none was made."""
    if name not in ctx.figures:
        return ""
    path, caption, made_by = ctx.figures[name]
    return R.figure(path, caption, made_by, paths.report_dir(ctx.out))


def write_csv(path: Path, header: list, rows: list) -> None:
    """``rows`` under ``header`` as CSV at ``path`` (folders made)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
