"""The holocon command line: options -> library calls -> exit codes."""

from holocon.cli.app import main
from holocon.cli import derive as _derive  # noqa: F401  (registers the command)
from holocon.cli import misc as _misc  # noqa: F401  (check, list, show, cache)
from holocon.cli import solve as _solve  # noqa: F401  (registers the command)

__all__ = ["main"]
