"""The validation report: one HTML page (its figures linked as PNG files beside it) generated
from the numbers the pipeline computed. No number is typed here: every figure in the text
is read from ``numbers`` (also written beside the page as ``numbers.json``)."""

from __future__ import annotations

import html
import math
import os
from datetime import datetime, timezone
from pathlib import Path

from .atomic import atomic_path

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1150px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.8em 0;font-size:.86em}
td,th{border:1px solid #ccc;padding:.25em .55em;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}.bad{background:#fde2e1}.good{background:#e3f4e1}.warn{background:#fff4d6}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.82em;color:#555}.small{font-size:.82em;color:#555}
code{background:#f5f5f5;padding:0 .2em}nav a{margin-right:.8em}
"""


def esc(x) -> str:
    return html.escape(str(x))


def fmt(x, digits: int = 3) -> str:
    """Format a number for a table: significant digits, NaN/None as an em dash."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    try:
        v = float(x)
    except (TypeError, ValueError):
        return esc(x)
    if not math.isfinite(v):
        return "—" if math.isnan(v) else ("∞" if v > 0 else "−∞")
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def table(header: list, rows: list, classes: list | None = None, left: int = 1) -> str:
    """HTML table; the first ``left`` columns are left-aligned text."""
    def cell(tag, i, v, cls=""):
        c = " ".join(filter(None, ["l" if i < left else "", cls]))
        return f"<{tag}{f' class={chr(34)}{c}{chr(34)}' if c else ''}>{v}</{tag}>"

    out = ["<table><tr>" + "".join(cell("th", i, esc(h)) for i, h in enumerate(header)) + "</tr>"]
    for r, row in enumerate(rows):
        cls = classes[r] if classes else ""
        out.append("<tr>" + "".join(cell("td", i, v if isinstance(v, str) else fmt(v), cls if i == len(row) - 1 else "")
                                    for i, v in enumerate(row)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def figure(path, caption: str, made_by: str, base, width: str = "100%") -> str:
    """A PNG with a caption naming the function that made it, linked by its path relative to
    ``base``, the folder of the page that shows it (the figures are files beside the page,
    committed with it: embedding them as well doubled the page's size); ``width`` is its
    largest display width (CSS)."""
    src = Path(os.path.relpath(Path(path).resolve(), Path(base).resolve())).as_posix()
    return (f'<figure><img style="max-width:{esc(width)}" alt="{esc(caption)}" src="{esc(src)}">'
            f"<figcaption>{esc(caption)} <span class=small>[{esc(Path(path).name)}, made by "
            f"<code>{esc(made_by)}</code>]</span></figcaption></figure>")


def page(title: str, sections: list[tuple[str, str, str]], numbers: dict) -> str:
    """``sections``: (anchor, heading, html body)."""
    env = numbers.get("environment", {})
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    nav = "".join(f'<a href="#{a}">{esc(h)}</a>' for a, h, _ in sections)
    body = "\n".join(f'<h2 id="{a}">{esc(h)}</h2>\n{b}' for a, h, b in sections)
    return (f"<!doctype html><html lang=en><head><meta charset=utf-8><title>{esc(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{esc(title)}</h1>"
            f"<p class=small>Generated {stamp} by <code>hazestudy run</code> from code commit "
            f"<code>{esc(env.get('commit', 'unknown'))}</code>. Every number and figure on this page was computed "
            f"by the pipeline; every number in its tables is in <code>numbers.json</code> beside this page, and a "
            f"few in the text are derived from them as the text says (a difference, a visibility 3.912 lambda).</p>"
            f"<nav>{nav}</nav>{body}</body></html>")


def write(path, title: str, sections, numbers) -> Path:
    path = Path(path)
    text = page(title, sections, numbers)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
