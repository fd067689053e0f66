"""The ``chmpc`` command line: ``main`` is the click group; each subcommand is a module here.

The CLI is the one place that calls both the computation (studies, eval) and the pictures
(viz); it may import any layer, and none imports it. Bad input is one line on stderr and
exit code 2 (:mod:`chmpc.cli.common`).
"""

from chmpc.cli import crossing, eval, robustness, scenarios, stream, tables, tabular  # noqa: F401  (registers the subcommands)
from chmpc.cli.common import InputError, main, user_errors

__all__ = ["InputError", "main", "user_errors"]
