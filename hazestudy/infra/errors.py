"""The command-line layer's error type (a leaf: every command may import it).

Library code (``analysis/``, ``plugins/``) raises ordinary exceptions (``ValueError``,
``OSError``); a command turns what the user got wrong into a :class:`UsageError`, which
:func:`hazestudy.cli.main` prints as one line and exits with status 2.
"""


class UsageError(Exception):
    """Bad input from the user: printed without a traceback, exit status 2."""


def interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C: a ``KeyboardInterrupt``, or one that a library (Dr.Jit, in
    a callback) wrapped in another exception, found in its cause/context chain or message."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt) or (isinstance(exc, RuntimeError) and "KeyboardInterrupt" in str(exc)):
            return True
        exc = exc.__cause__ or exc.__context__
    return False
