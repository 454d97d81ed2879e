"""Fill the README's marked numbers from the report's ``numbers.json``, so the README
quotes what the pipeline computed and cannot drift from it.

A marked number is ``<!-- n:EXPR -->TEXT<!-- /n -->``; the script replaces TEXT with
EXPR evaluated on ``numbers.json``:

* a path of keys separated by ``.``; a key with dots, spaces or ``|`` in double quotes
  (``atlas.pixels.atlas_de00_vs_phi_deg."all cases | table".median``); a list of dicts
  is indexed by a filter ``[key=value,key=value]`` (the one element that matches) or by
  a position ``[0]``; ``*`` in a key and ``[?key=value]`` select every match (the
  values of a dict too), for the functions below;
* optionally wrapped in one function: ``max(PATH)``, ``min(PATH)``, ``len(PATH)``;
* optionally followed by `` *FACTOR`` (a unit change: `` *1e-6`` for Mpx/s) and
  by `` @SPEC``, a Python format spec (``@.2g``, ``@,d``, ``@+.1%``);
  without it ``.3g``.

    python scripts/readme_numbers.py [--numbers results/report/numbers.json] [--readme README.md] [--check]

``--check`` writes nothing and exits 1 when any marked number differs from numbers.json
(tests/test_readme_numbers.py runs the same comparison).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: One marked number: the expression and the text it stands for.
MARK = re.compile(r"<!-- n:(?P<expr>.+?) -->(?P<text>.*?)<!-- /n -->", re.S)

#: Formatting when the mark names none.
DEFAULT_SPEC = ".3g"

FUNCTIONS = {"max": max, "min": min, "len": len}

_TOKEN = re.compile(r'"(?P<quoted>[^"]*)"|\[(?P<index>[^\]]*)\]|(?P<plain>[^."\[]+)|(?P<dot>\.)')


class MarkError(ValueError):
    """A marked expression that numbers.json cannot answer (names the expression)."""


def _steps(path: str) -> list:
    steps, pos = [], 0
    for m in _TOKEN.finditer(path):
        if m.start() != pos:
            raise MarkError(f"cannot parse {path!r} at {pos}")
        pos = m.end()
        if m.group("quoted") is not None:
            steps.append(("key", m.group("quoted")))
        elif m.group("index") is not None:
            steps.append(("index", m.group("index")))
        elif m.group("plain") is not None:
            steps.append(("key", m.group("plain").strip()))
    if pos != len(path):
        raise MarkError(f"cannot parse {path!r} at {pos}")
    return steps


def _field(x, key: str):
    """``x[key]`` of a dict, or ``x[int(key)]`` of a list (a row of a table); None if absent."""
    if isinstance(x, dict):
        return x.get(key)
    if isinstance(x, list) and re.fullmatch(r"\d+", key) and int(key) < len(x):
        return x[int(key)]
    return None


def _matches(items, spec: str) -> list:
    conds = [c.split("=", 1) for c in spec.split(",")]
    if any(len(c) != 2 for c in conds):
        raise MarkError(f"filter [{spec}] is not key=value[,key=value]")
    pool = items.values() if isinstance(items, dict) else items
    return [x for x in pool if all(str(_field(x, k.strip())) == v.strip() for k, v in conds)]


def lookup(numbers: dict, path: str):
    """The value at ``path`` (see the module docstring); :class:`MarkError` if absent.

    A key with ``*`` or ``?`` (fnmatch) and a filter ``[?key=value]`` select every match;
    the result is then the flat list of the values they lead to."""
    values, multi = [numbers], False
    for kind, step in _steps(path):
        out = []
        for v in values:
            try:
                if kind == "key" and any(c in step for c in "*?"):
                    out += [v[k] for k in v if fnmatch.fnmatchcase(k, step)]
                    multi = True
                elif kind == "key":
                    out.append(v[int(step)] if isinstance(v, list) and step.isdigit() else v[step])
                elif step.startswith("?"):
                    out += _matches(v, step[1:])
                    multi = True
                elif re.fullmatch(r"-?\d+", step.strip()):
                    out.append(v[int(step)])
                else:
                    hits = _matches(v, step)
                    if len(hits) != 1:
                        raise MarkError(f"{path}: filter [{step}] matches {len(hits)} elements, not one")
                    out.append(hits[0])
            except (KeyError, IndexError, TypeError, AttributeError) as exc:
                raise MarkError(f"{path}: no {step!r} ({type(exc).__name__})") from None
        values = out
    if not multi:
        return values[0]
    flat = []
    for v in values:
        flat += v if isinstance(v, list) else [v]
    return flat


def evaluate(numbers: dict, expr: str) -> str:
    """The text of one marked expression ``[FUNC(]PATH[)] [@SPEC]``."""
    body, _, spec = expr.partition(" @")
    body, _, factor = body.partition(" *")
    body = body.strip()
    m = re.fullmatch(r"(\w+)\((.*)\)", body)
    if m and m.group(1) in FUNCTIONS:
        value = lookup(numbers, m.group(2))
        if not isinstance(value, (list, dict)):
            raise MarkError(f"{expr}: {m.group(1)}() of a single value")
        if m.group(1) != "len":  # NaN (an empty bin) is no maximum
            value = [v for v in value if isinstance(v, (int, float)) and not math.isnan(v)]
            if not value:
                raise MarkError(f"{expr}: no numbers")
        value = FUNCTIONS[m.group(1)](value)
    else:
        value = lookup(numbers, body)
    if isinstance(value, (list, dict)) or value is None:
        raise MarkError(f"{expr}: {type(value).__name__} is not a number")
    if factor.strip():
        value = value * float(factor)
    return format(value, spec.strip() or DEFAULT_SPEC) if not isinstance(value, str) else value


def fill(text: str, numbers: dict) -> tuple[str, list[tuple[str, str, str]]]:
    """``text`` with every marked number replaced; and the marks that changed, as
    ``(expr, old, new)``."""
    changed = []

    def sub(m):
        new = evaluate(numbers, m.group("expr"))
        if new != m.group("text"):
            changed.append((m.group("expr"), m.group("text"), new))
        return f"<!-- n:{m.group('expr')} -->{new}<!-- /n -->"

    return MARK.sub(sub, text), changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--numbers", type=Path, default=ROOT / "results" / "report" / "numbers.json")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a marked number is stale")
    args = ap.parse_args(argv)
    numbers = json.loads(args.numbers.read_text())
    text = args.readme.read_text()
    try:
        new, changed = fill(text, numbers)
    except MarkError as exc:
        print(f"readme_numbers: {exc}", file=sys.stderr)
        return 2
    for expr, old, value in changed:
        print(f"{expr}: {old} -> {value}")
    if args.check:
        return 1 if changed else 0
    if changed:
        args.readme.write_text(new)
    print(f"{len(MARK.findall(text))} marked numbers, {len(changed)} changed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
