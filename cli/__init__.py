"""The holocon command line: options -> library calls -> exit codes."""

from holocon.cli.app import main
from holocon.cli import derive as _derive  # noqa: F401  (registers the command)

__all__ = ["main"]
