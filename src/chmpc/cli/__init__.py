"""The ``chmpc`` command line: ``main`` is the click group; each subcommand is a module here."""

from chmpc.cli import eval, robustness, scenarios, tabular  # noqa: F401  (registers the subcommands)
from chmpc.cli.common import InputError, main, user_errors

__all__ = ["InputError", "main", "user_errors"]
