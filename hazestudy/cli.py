"""The ``hazestudy`` command: a thin layer that parses arguments and calls functions.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and
``main(args) -> int``; this table is the only place that lists them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from analysis.damaged import DamagedFileError

from hazestudy.infra.errors import UsageError

#: name -> (module, one-line help)
COMMANDS = {
    "doctor": ("hazestudy.commands.doctor", "check that rendering can work here"),
    "render": ("hazestudy.commands.render", "render a reference image of a scene (EXR with variance)"),
    "model": ("hazestudy.commands.model", "evaluate the paper's model as an image aligned with a render"),
    "calibrate": ("hazestudy.commands.calibrate", "fit lambda, delta, a to the references with emcee"),
    "run": ("hazestudy.commands.run", "the main job: renders, model, calibration, report"),
    "bench": ("hazestudy.commands.bench", "benchmarks that print their figures"),
    "shader": ("hazestudy.commands.shader", "export a model method as a GLSL 330 shader with its tables"),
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
    argv = sys.argv[1:] if argv is None else list(argv)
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
    try:
        return int(args._main(args) or 0)
    except (UsageError, DamagedFileError) as exc:  # a damaged file no command caught names itself
        print(f"hazestudy {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hazestudy {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
