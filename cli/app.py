"""The click group, the per-file batch runner and the one place where errors become exit codes."""

from __future__ import annotations

import atexit
import contextlib
import gc
import os
import pickle
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, final

import click
from click.shell_completion import CompletionItem
from holocon.cli.flags import for_command_line

from holocon import __version__
from holocon.budget import stage, time_limit
from holocon.errors import EXIT_OK, EXIT_SYSTEM, EXIT_USAGE, HoloconError, SystemFileError, UsageError
from holocon.escape import one_line, terminal
from holocon.io.files import output_problem, replacing
from holocon.limits import LimitError
from holocon.model import System
from holocon.numeric.cached import system_path

# The modules imported above (sympy's hundreds of thousands of objects) live until exit. Freezing them spares
# every later collection a scan of them, and freezing again at exit spares the interpreter's final collection:
# about 60 ms of every command (measured: `import sympy` alone exits 0.30 -> 0.24 s with it).
gc.freeze()
atexit.register(gc.freeze)

DEFAULT_TIMEOUT = 600.0
EXIT_STATUS_HELP = (
    "Exit status: 0 every file succeeded; 1 at least one file failed (its error is on stderr, naming it; the other"
    " results are still written, in order); 2 the command line is wrong (unknown option, a file that does not exist)."
)


def summary_help(name: str, limit: int) -> str:
    """A command's listed help from SUMMARIES, shortened as click shortens a loaded command's own help."""
    # click's public way to shorten a help text (click.utils.make_default_short_help is deprecated in click 8.4)
    return click.Command(name, help=SUMMARIES[name]).get_short_help_str(limit)


class LazyGroup(click.Group):
    """A group whose commands' modules are imported when a command is looked up, not at start-up (click's lazy group).

    A cached `holocon solve` then imports numpy and scipy but never sympy, which `derive` and the others load.
    """

    def __init__(self, *args: Any, lazy_commands: Mapping[str, str] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lazy_commands = dict(lazy_commands or {})  # command name -> "package.module.attribute" of its click command

    def list_commands(self, context: click.Context) -> list[str]:
        """Every command's name, sorted, without importing any of their modules."""
        return sorted({*self.commands, *self.lazy_commands})

    def get_command(self, context: click.Context, name: str) -> click.Command | None:
        """The command `name`, its module imported on this first look-up; None for an unknown name."""
        if name in self.commands or name not in self.lazy_commands:
            return self.commands.get(name)
        import importlib

        module, _, attribute = self.lazy_commands[name].rpartition(".")
        command = getattr(importlib.import_module(module), attribute)
        if not isinstance(command, click.Command):
            raise TypeError(f"{self.lazy_commands[name]} is not a click command")
        return command

    def format_commands(self, context: click.Context, formatter: click.HelpFormatter) -> None:
        """The commands' list of `holocon --help` from SUMMARIES: listing them imports none of their modules (nor sympy)."""
        names = [name for name in self.list_commands(context) if name in self.commands or name in SUMMARIES]
        if not names:
            return
        limit = formatter.width - 6 - max(len(name) for name in names)
        rows = []
        for name in names:
            if name in self.commands:
                if self.commands[name].hidden:
                    continue
                rows.append((name, self.commands[name].get_short_help_str(limit)))
            else:
                rows.append((name, summary_help(name, limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def invoke(self, context: click.Context) -> object:
        """Run the command with SIGTERM raised like SIGINT, so that every `finally` (and temporary file) is cleaned up."""
        with interrupts_raise():
            try:
                return super().invoke(context)
            except KeyboardInterrupt:
                click.echo(f"holocon: interrupted by {signal.Signals(interrupt_signal()).name}", err=True)
                sys.exit(interrupted_status())


# ------------------------------------------------------------------------------------------- signals

_received: list[int] = []  # the interrupting signals, latest last


def _raise_interrupt(signum: int, frame: object) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


def interrupt_signal() -> int:
    """The signal that interrupted the command: SIGTERM when one arrived, else SIGINT (Ctrl-C)."""
    return _received[-1] if _received else signal.SIGINT


def interrupted_status() -> int:
    """The exit status of an interrupted command: 128 + the signal (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + interrupt_signal()


@contextlib.contextmanager
def interrupts_raise() -> Iterator[None]:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread while the block runs (handlers restored after).

    SIGTERM's default would end the process at once, leaving temporary files (holocon.io.files.replacing) behind;
    a handler someone else installed (an embedding program) is left alone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for number, default in ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL)):
        if signal.getsignal(number) is default:
            previous[number] = signal.signal(number, _raise_interrupt)
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _worker_start() -> None:
    """In a batch's worker process: Ctrl-C is the parent's to handle; SIGTERM (the parent stopping it) exits cleanly.

    SystemExit unwinds the worker's work (removing its temporary files) and ends an idle worker without a traceback.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_term)


def _exit_on_term(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


# ------------------------------------------------------------------------------------------- output paths


class OutputPathError(click.ClickException):
    """An output option whose path cannot be written, refused while the command line is read (exit status 2)."""

    exit_code = 2

    def __init__(self, error: UsageError) -> None:
        super().__init__(error.message)
        self.error = error

    def show(self, file: object = None) -> None:
        report(self.error, "")


def output_path_error(option: str, path: Path) -> UsageError | None:
    """The UsageError of output option `option` given `path` ('--output missing/out.txt: the folder ...'), or None."""
    problem = output_problem(path)
    if problem is None:
        return None
    return UsageError(f"{option} {one_line(str(path))}: {problem[0]}", problem[1])


def check_output_option(option: str, path: Path) -> None:
    """Raise UsageError when `path`, given to (or derived from) output option `option`, cannot be written."""
    if (error := output_path_error(option, path)) is not None:
        raise error


class OutputFile(click.ParamType):
    """A click type for every output option: the path, refused before any work when it cannot be written."""

    name = "file"

    def convert(self, value: object, parameter: click.Parameter | None, context: click.Context | None) -> Path:
        """The path as a Path; its folder and writability checked (holocon.io.files.output_problem)."""
        path = value if isinstance(value, Path) else Path(os.fsdecode(value))  # type: ignore[arg-type]
        option = max(parameter.opts, key=len) if parameter is not None and parameter.opts else "output"
        if (error := output_path_error(option, path)) is not None:
            raise OutputPathError(error)
        return path


# Each command's module is imported when that command runs (LazyGroup): a cached `holocon solve` never imports sympy.
# A new command is one line here: its name -> the click command object, as "module.attribute".
COMMANDS = {
    "derive": "holocon.cli.derive.derive_command",
    "export": "holocon.cli.export.export_command",
    "report": "holocon.cli.report.report_command",
    "linearize": "holocon.cli.linearize.linearize_command",
    "check": "holocon.cli.misc.check",
    "list": "holocon.cli.misc.list_command",
    "show": "holocon.cli.misc.show",
    "cache": "holocon.cli.misc.cache",
    "solve": "holocon.cli.solve.solve_command",
    "sweep": "holocon.cli.sweep.sweep_command",
}
# The first paragraph of each command's help, as `holocon --help` lists it (tests/test_fixed_costs.py checks that
# these are the commands' own): importing the commands to list them loaded sympy for a --help.
SUMMARIES = {
    "derive": "Derive the equations of motion of FILES (paths, built-in names, or - for stdin).",
    "export": "Write FILE's index-1 right-hand side, multipliers and constraint residuals as LANG source code.",
    "report": "Typeset FILE's derivation and motion as a PDF (or LaTeX) report.",
    "linearize": "Linearize FILES about an equilibrium: M, C, K, the state matrix, frequencies, eigenvalues and stability.",
    "check": "Validate FILES without deriving: the file format, every expression, and solvability.",
    "list": "Name the built-in systems with their titles (use a NAME wherever a FILE goes).",
    "show": "Print the file of the built-in system NAME, to start a new system from it.",
    "cache": "The derivation cache: repeated derive/solve runs of unchanged files skip the symbolic work.",
    "solve": "Solve the motion of FILES (paths, built-in names, or - for stdin; default: the built-in disk).",
    "sweep": "Solve FILE (a path or a built-in name) for every combination of the given values: one row per run.",
}


@click.group(
    cls=LazyGroup, lazy_commands=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]}, epilog=EXIT_STATUS_HELP,
)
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
        "-o", "--output", type=OutputFile(),
        help="Write to FILE instead of stdout (atomically: a failure leaves no half-written file).",
    )(function)


def jobs_option(function: Callable) -> Callable:
    """-j/--jobs N: worker processes for a batch."""
    return click.option(
        "-j", "--jobs", type=click.IntRange(min=0), default=1, show_default=True, metavar="N",
        help="Process the files in N worker processes (0: one per core); the output is the same as with 1, in input order.",
    )(function)


def quiet_option(function: Callable) -> Callable:
    """-q/--quiet: no progress bar and no notes."""
    return click.option(
        "-q", "--quiet", is_flag=True, help="No progress bar and no notes on stderr (errors are still reported; the exit status tells)."
    )(function)


def cache_option(function: Callable) -> Callable:
    """--no-cache: derive from scratch, neither reading nor writing the derivation cache."""
    return click.option(
        "--cache/--no-cache", "use_cache", default=True, show_default=True,
        help="Reuse derivations cached on disk for unchanged files (see `holocon cache info`).",
    )(function)


def complete_systems(context: click.Context, parameter: click.Parameter, incomplete: str) -> list[CompletionItem]:
    """Shell completion for FILES: built-in system names, then the shell's own file completion."""
    from holocon.io.load import builtin_systems

    names = [CompletionItem(name) for name in builtin_systems() if name.startswith(incomplete)]
    return names + [CompletionItem(incomplete, type="file")]


def files_argument(function: Callable) -> Callable:
    """FILES...: paths, built-in system names, or - for standard input."""
    return click.argument("files", nargs=-1, required=True, shell_complete=complete_systems)(function)


def check_inputs(files: Sequence[str]) -> None:
    """Refuse missing files before any work (a wrong command line, exit status 2)."""
    if list(files).count("-") > 1:
        raise UsageError("'-' (standard input) is given more than once", "standard input holds one system")
    for name in files:
        if name != "-" and system_path(name) is None:
            raise UsageError(f"no such file or built-in system: '{name}'", "`holocon list` names the built-in systems")


def read_system(name: str) -> System:
    """Load a system from a path, a built-in name, or '-' for standard input."""
    from holocon.io.load import MAX_FILE_BYTES, load_system, load_system_text

    with stage("loading"):
        if name == "-":
            # One byte past the limit is enough for the loader to refuse an oversized input.
            system = load_system_text(sys.stdin.buffer.read(MAX_FILE_BYTES + 1), "<stdin>")
        else:
            system = load_system(name)
    for warning in system.warnings:  # load notes (units given for some names only): the file still runs
        click.echo(terminal(f"warning: {'<stdin>' if name == '-' else name}: {warning}"), err=True)
    return system


@dataclass(frozen=True)
class Outcome:
    """What one file produced: its rendered text, or the message of the error that stopped it.

    Only strings cross the process boundary, so that workers never need to pickle an exception.
    """

    name: str
    text: str | None = None
    error: str | None = None  # as printed on stderr, naming the file
    trace: str | None = None  # the traceback, with --debug
    status: int = EXIT_OK  # the exit status this file asks for


def describe(error: HoloconError, name: str) -> str:
    """An error as printed on stderr, naming the file (and the flags for the library settings it quotes)."""
    message = for_command_line(error).format()
    if not isinstance(error, SystemFileError) or error.position is None:
        message = f"{name}: {message}" if name else message
    # file names and the names and texts quoted in messages are user text: escape codes are shown, not run
    return terminal(message)


def report(error: HoloconError, name: str) -> None:
    """Print an error on stderr, naming the file."""
    click.echo(describe(error, name), err=True)


def split_assignment(item: str, parameter: click.Parameter, example: str) -> tuple[str, str]:
    """NAME and VALUE of a NAME=VALUE option value (spaces in NAME dropped), or click's usage error naming `example`."""
    name, equals, text = item.partition("=")
    name = name.replace(" ", "")
    if not equals or not name or not text.strip():
        raise click.BadParameter(f"'{item}' is not {example}", param=parameter)
    return name, text.strip()


def usage_exit(error: UsageError, name: str = "") -> NoReturn:
    """Report a wrong command line (naming the file it concerns, if any) and exit with status 2."""
    report(error, name)
    sys.exit(EXIT_USAGE)


def limited(parameter: click.Parameter, value: object, check: Callable[[Any], Any]) -> Any:
    """An option's value through a holocon.limits check; a refusal names the option and exits with status 2."""
    if value is None:
        return None
    try:
        return check(value)
    except LimitError as error:
        usage_exit(error.for_option(f"{parameter.opts[-1]} {value}"))


def worker_count(jobs: int, files: int) -> int:
    """Worker processes for a batch: N, or one per usable core for 0, never more than the cores or the files."""
    from holocon.limits import usable_cores, worker_limit

    jobs = usable_cores() if jobs == 0 else worker_limit(jobs)[0] or 1
    return max(1, min(jobs, files))


def run_batch(
    files: Sequence[str],
    process: Callable[[str], str],
    *,
    output: Path | None,
    timeout: float,
    debug: bool,
    jobs: int = 1,
    quiet: bool = False,
) -> None:
    """Process files in order, write the good outputs, report the bad ones, and exit with the status.

    `process(name) -> str` must be picklable (a module-level function or a functools.partial of one)
    when jobs != 1: files then run in worker processes, but results are written in input order, so the
    bytes written do not depend on the number of workers. Standard input is always read here.
    """
    try:
        check_inputs(files)
    except UsageError as error:
        usage_exit(error)
    workers = worker_count(jobs, sum(name != "-" for name in files))
    if workers > 1:
        try:
            pickle.dumps(process)
        except Exception as error:
            raise TypeError(f"run_batch with jobs={jobs} needs a picklable process, got {process!r}") from error
    texts: list[str] = []
    status = EXIT_OK
    # closing(): an interrupt while a result is displayed still stops the workers now, not when the generator is collected
    with _Display(len(files), enabled=show_progress(len(files), output, quiet)) as display, \
            contextlib.closing(_outcomes(files, process, timeout, debug, workers)) as outcomes:
        for outcome in outcomes:
            if outcome.trace:
                display.error(outcome.trace.rstrip("\n"))
            if outcome.error is not None:
                status = max(status, outcome.status)
                display.error(outcome.error)
            elif output is None:
                display.result(outcome.text or "")
            else:
                texts.append(outcome.text or "")
            display.advance(outcome.name)
    if output is not None and texts:
        write_atomically(output, "".join(texts))
    sys.exit(status)


def _outcomes(files: Sequence[str], process: Callable[[str], str], timeout: float, debug: bool, workers: int) -> Iterator[Outcome]:
    """Outcomes in input order; with workers > 1 the files other than '-' run in a process pool."""
    if workers <= 1:
        for name in files:
            yield run_one(name, process, timeout, debug)
        return
    # Imported here, not at start-up: a one-file run never needs them (they cost ~10 ms of every command).
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    # fork keeps the already imported sympy (spawn would re-import it in every worker); the pool starts
    # all its workers before any thread of its own, so fork is safe here.
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method), initializer=_worker_start)
    try:
        futures = {index: pool.submit(run_one, name, process, timeout, debug) for index, name in enumerate(files) if name != "-"}
        for index, name in enumerate(files):
            if name == "-":
                yield run_one(name, process, timeout, debug)
                continue
            try:
                yield futures[index].result()
            except BrokenProcessPool:
                yield Outcome(
                    name,
                    error=f"{name}: error: internal error: a worker process died\n  hint: run with --jobs 1 and report it",
                    status=EXIT_SYSTEM,
                )
    except BaseException:
        # Interrupted (or closed early): SIGTERM makes each worker unwind its work, removing its temporary files,
        # instead of finishing files nobody waits for.
        for child in multiprocessing.active_children():
            child.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_one(name: str, process: Callable[[str], str], timeout: float, debug: bool) -> Outcome:
    """Run `process` on one file within its time budget, turning errors into an Outcome."""
    try:
        with time_limit(timeout):
            return Outcome(name, text=process(name))
    except HoloconError as error:
        return Outcome(name, error=describe(error, name), trace=traceback.format_exc() if debug else None, status=error.exit_code)
    except RecursionError:
        return Outcome(name, error=describe(HoloconError("the system is too deeply nested to process"), name), status=EXIT_SYSTEM)
    except Exception as error:  # noqa: BLE001  (a bug in holocon: say so plainly, without a traceback unless asked)
        internal = HoloconError(f"internal error: {type(error).__name__}: {error}", "run with --debug and report it")
        return Outcome(name, error=describe(internal, name), trace=traceback.format_exc() if debug else None, status=EXIT_SYSTEM)


def show_progress(count: int, output: Path | None, quiet: bool) -> bool:
    """A progress bar for batches, only on a terminal stderr and only when results do not go to that screen."""
    if quiet or count < 2 or not sys.stderr.isatty():
        return False
    # Results printed on a terminal are progress enough, and interleaving them with a live bar garbles both.
    return output is not None or not sys.stdout.isatty()


@final
class _Display:
    """Where a batch writes: results on stdout, diagnostics on stderr, and a rich progress bar when enabled."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled
        self.progress = None
        self.task = None

    def __enter__(self) -> _Display:
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            console = Console(stderr=True)
            self.progress = Progress(
                TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                console=console, transient=True, redirect_stdout=False, redirect_stderr=False,
            )
            self.progress.start()
            self.task = self.progress.add_task("holocon", total=self.total)
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.progress is not None:
            self.progress.stop()

    def result(self, text: str) -> None:
        click.echo(text, nl=False)

    def error(self, message: str) -> None:
        if self.progress is not None:
            from rich.text import Text

            self.progress.console.print(Text(message), soft_wrap=True)
        else:
            click.echo(message, err=True)

    def advance(self, name: str) -> None:
        if self.progress is not None:
            self.progress.update(self.task, advance=1, description=one_line(name))


def write_atomically(path: Path, text: str) -> None:
    """Write text to path through a temporary file and a rename."""
    with replacing(path) as temporary:
        temporary.write_text(text, encoding="utf-8")


def stdout_is_terminal() -> bool:
    """Whether styled output is wanted: a terminal on stdout and no NO_COLOR."""
    return sys.stdout.isatty() and not os.environ.get("NO_COLOR")
