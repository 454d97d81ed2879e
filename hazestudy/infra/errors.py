"""The command-line layer's error type (a leaf: every command may import it).

Library code (``analysis/``, ``plugins/``) raises ordinary exceptions (``ValueError``,
``OSError``); a command turns what the user got wrong into a :class:`UsageError`, which
:func:`hazestudy.cli.main` prints as one line and exits with status 2.
"""


class UsageError(Exception):
    """Bad input from the user: printed without a traceback, exit status 2."""
