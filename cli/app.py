"""The click group, the per-file batch runner and the one place where errors become exit codes."""

from __future__ import annotations

import os
import sys
import tempfile
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import click

from holocon import __version__
from holocon.budget import stage, time_limit
from holocon.errors import EXIT_OK, EXIT_SYSTEM, EXIT_USAGE, HoloconError, SystemFileError, UsageError
from holocon.load import load_system, load_system_text, resolve_system_path
from holocon.model import System

DEFAULT_TIMEOUT = 600.0
EXIT_STATUS_HELP = "Exit status: 0 every file succeeded, 1 a system could not be processed, 2 the command line is wrong."


@click.group(context_settings={"help_option_names": ["-h", "--help"]}, epilog=EXIT_STATUS_HELP)
@click.version_option(__version__, prog_name="holocon")
def main() -> None:
    """Derive and solve equations of motion with time-dependent holonomic constraints.

    A YAML system file gives coordinates, T, V, constraints f_k(q, t) = 0 and the time parameter mu
    of L = (T - V) exp(mu t); see `holocon derive --help` and `holocon solve --help`.
    """


def timeout_option(function: Callable) -> Callable:
    """--timeout SECONDS: the budget for the work on one file."""
    return click.option(
        "--timeout", type=click.FloatRange(min=0), default=DEFAULT_TIMEOUT, show_default=True,
        help="Seconds of work allowed per file (0: no limit); past it the file fails with 'timed out while <stage>'.",
    )(function)


def debug_option(function: Callable) -> Callable:
    """--debug: show tracebacks."""
    return click.option("--debug", is_flag=True, help="Show a traceback for errors (for bug reports).")(function)


def output_option(function: Callable) -> Callable:
    """--output FILE, written atomically."""
    return click.option(
        "-o", "--output", type=click.Path(dir_okay=False, writable=True, path_type=Path),
        help="Write to FILE instead of stdout (atomically: a failure leaves no half-written file).",
    )(function)


def check_inputs(files: Sequence[str]) -> None:
    """Refuse missing files before any work (a wrong command line, exit status 2)."""
    for name in files:
        if name != "-" and not resolve_system_path(name).is_file():
            raise UsageError(f"no such file or built-in system: '{name}'", "`holocon list` names the built-in systems")


def read_system(name: str) -> System:
    """Load a system from a path, a built-in name, or '-' for standard input."""
    with stage("loading"):
        if name == "-":
            return load_system_text(sys.stdin.buffer.read(), "<stdin>")
        return load_system(name)


@dataclass(frozen=True)
class Outcome:
    """What one file produced: its rendered text, or the error that stopped it."""

    name: str
    text: str | None = None
    error: HoloconError | None = None


def report(error: HoloconError, name: str) -> None:
    """Print an error on stderr, naming the file."""
    message = error.format()
    if not isinstance(error, SystemFileError) or error.position is None:
        message = f"{name}: {message}" if name else message
    click.echo(message, err=True)


def run_batch(
    files: Sequence[str], process: Callable[[str], str], *, output: Path | None, timeout: float, debug: bool
) -> None:
    """Process files in order, write the good outputs, report the bad ones, and exit with the status."""
    try:
        check_inputs(files)
    except UsageError as error:
        report(error, "")
        sys.exit(EXIT_USAGE)
    outcomes = []
    for name in files:
        outcome = run_one(name, process, timeout, debug)
        if outcome.error is not None:
            report(outcome.error, name)
        elif output is None:
            click.echo(outcome.text, nl=False)
        outcomes.append(outcome)
    if output is not None:
        texts = [o.text for o in outcomes if o.text is not None]
        if texts:
            write_atomically(output, "".join(texts))
    failed = any(o.error is not None for o in outcomes)
    sys.exit(EXIT_SYSTEM if failed else EXIT_OK)


def run_one(name: str, process: Callable[[str], str], timeout: float, debug: bool) -> Outcome:
    """Run `process` on one file within its time budget, turning errors into an Outcome."""
    try:
        with time_limit(timeout):
            return Outcome(name, text=process(name))
    except HoloconError as error:
        if debug:
            traceback.print_exc()
        return Outcome(name, error=error)
    except RecursionError:
        return Outcome(name, error=HoloconError("the system is too deeply nested to process"))
    except Exception as error:  # a bug in holocon: say so plainly, without a traceback unless asked
        if debug:
            traceback.print_exc()
        return Outcome(name, error=HoloconError(f"internal error: {type(error).__name__}: {error}", "run with --debug and report it"))


def write_atomically(path: Path, text: str) -> None:
    """Write text to path through a temporary file and a rename."""
    directory = path.resolve().parent
    handle, temporary = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def stdout_is_terminal() -> bool:
    """Whether styled output is wanted: a terminal on stdout and no NO_COLOR."""
    return sys.stdout.isatty() and not os.environ.get("NO_COLOR")
