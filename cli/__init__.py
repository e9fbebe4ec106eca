"""The holocon command line: options -> library calls -> exit codes."""

from holocon.cli.app import main

# The commands themselves are named in holocon.cli.app.COMMANDS and imported when run (app.LazyGroup).

__all__ = ["main"]
