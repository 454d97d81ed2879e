"""The ``hazestudy`` command: a thin layer that parses arguments and calls functions.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and
``main(args) -> int``; this table is the only place that lists them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from analysis.atomic import DiskFullError, is_disk_full
from analysis.damaged import DamagedFileError

from hazestudy.infra.errors import UsageError, interrupted
from hazestudy.infra.mitsuba_env import RenderingUnavailableError

#: name -> (module, one-line help)
COMMANDS = {
    "doctor": ("hazestudy.commands.doctor", "check that rendering can work here"),
    "render": ("hazestudy.commands.render", "render a reference image of a scene (EXR with variance)"),
    "model": ("hazestudy.commands.model", "evaluate the paper's model as an image aligned with a render"),
    "calibrate": ("hazestudy.commands.calibrate", "fit lambda, delta, a to the references with emcee"),
    "run": ("hazestudy.commands.run", "the main job: renders, model, calibration, report"),
    "bench": ("hazestudy.commands.bench", "benchmarks that print their figures"),
    "shader": ("hazestudy.commands.shader", "export a model method as a GLSL 330 shader with its tables"),
    "params": ("hazestudy.commands.params", "the paper's parameters for a haze state from the laws (text, JSON, GLSL)"),
}


class OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line, ``hazestudy CMD: error: ...`` (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``only`` the arguments of that one alone (the
    others are listed but their modules not imported: a quick answer to a bad input)."""
    parser = OneLineParser(prog="hazestudy", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is not None and name != only:
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            p.set_defaults(_missing=module_name)
            continue
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; every way it can end is one line on stderr, except a bug (a traceback):
    a usage error or a file not what it claims (exit 2), a full disk (exit 1, naming the file
    and the space), no rendering here (exit 2), Ctrl-C (``interrupted``, exit 130, also when
    it arrives inside Dr.Jit, which wraps it in a ``RuntimeError``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    shown = f"hazestudy {command}" if command in COMMANDS else "hazestudy"
    try:
        return _main(argv)
    except (UsageError, DamagedFileError) as exc:  # a damaged file no command caught names itself
        print(f"{shown}: error: {exc}", file=sys.stderr)
        return 2
    except RenderingUnavailableError as exc:
        print(f"{shown}: error: cannot render here: {exc}", file=sys.stderr)
        return 2
    except BaseException as exc:  # noqa: BLE001 - sorted below; anything else is re-raised
        if interrupted(exc):
            print(f"{shown}: interrupted", file=sys.stderr)
            return 130
        if isinstance(exc, DiskFullError):
            print(f"{shown}: error: {exc}", file=sys.stderr)
            return 1
        if is_disk_full(exc):
            where = getattr(exc, "filename", None) or "a file"
            print(f"{shown}: error: {where}: no space left on the device; free some space or choose another "
                  f"folder", file=sys.stderr)
            return 1
        raise


def _main(argv: list[str]) -> int:
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2, its one line already printed)
        return int(exc.code or 0)
    if getattr(args, "_missing", None):
        print(f"hazestudy: error: command {args.command!r} is not available ({args._missing} is missing)",
              file=sys.stderr)
        return 2
    return int(args._main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
