"""The holocon command line: options -> library calls -> exit codes."""

from holocon.cli.app import main

# Each command's module is imported when that command runs (app.LazyGroup): a cached `holocon solve` never
# imports sympy. A new command is one line here: its name -> the module that registers it.
main.lazy_commands = {
    "derive": "holocon.cli.derive",
    "export": "holocon.cli.export",
    "report": "holocon.cli.report",
    "linearize": "holocon.cli.linearize",
    "check": "holocon.cli.misc", "list": "holocon.cli.misc", "show": "holocon.cli.misc", "cache": "holocon.cli.misc",
    "solve": "holocon.cli.solve",
    "sweep": "holocon.cli.sweep",
}

__all__ = ["main"]
