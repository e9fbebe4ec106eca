"""`holocon check`, `list`, `show` and `cache`: the small commands around derive and solve."""

from __future__ import annotations

import functools
import sys

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    debug_option,
    files_argument,
    jobs_option,
    quiet_option,
    read_system,
    report,
    run_batch,
    timeout_option,
    usage_exit,
)

from holocon.errors import HoloconError, UsageError
from holocon.escape import terminal
from holocon.io.cache import cache_info, clear_cache
from holocon.io.load import builtin_systems, load_system
from holocon.symbolic.derive import check_system


@click.command("check", epilog=EXIT_STATUS_HELP)
@files_argument
@jobs_option
@quiet_option
@timeout_option
@debug_option
def check(files: tuple[str, ...], jobs: int, quiet: bool, timeout: float, debug: bool) -> None:
    """Validate FILES without deriving: the file format, every expression, and solvability.

    Checks what the loader checks (keys, names, expressions, holonomic constraints, initial values)
    plus the cheap rank tests of the derivation: no redundant constraint and an invertible mass
    matrix on the constraint manifold. Prints one 'ok' line per good file (none with --quiet).

    Example: holocon check systems/*.yaml
    """
    run_batch(files, functools.partial(check_file, quiet=quiet), output=None, timeout=timeout, debug=debug, jobs=jobs, quiet=quiet)


def check_file(name: str, *, quiet: bool) -> str:
    """Load one file and run the cheap solvability tests; module-level so that workers can run it."""
    system = read_system(name)
    check_system(system)
    if quiet:
        return ""
    constraints = len(system.constraints)
    return (
        f"{name}: ok ({system.name}: {len(system.coordinates)} coordinate{'s' * (len(system.coordinates) != 1)},"
        f" {constraints} constraint{'s' * (constraints != 1)})\n"
    )


@click.command("list")
def list_command() -> None:
    """Name the built-in systems with their titles (use a NAME wherever a FILE goes)."""
    for name, path in builtin_systems().items():
        click.echo(f"{name:<18} {load_system(path).title}")


@click.command("show", epilog="Example: holocon show disk > mine.yaml")
@click.argument("name", shell_complete=lambda context, parameter, incomplete: [n for n in builtin_systems() if n.startswith(incomplete)])
def show(name: str) -> None:
    """Print the file of the built-in system NAME, to start a new system from it."""
    systems = builtin_systems()
    if name not in systems:
        usage_exit(UsageError(f"no built-in system '{name}'", "built-in systems: " + ", ".join(systems)))
    click.echo(systems[name].read_text(encoding="utf-8"), nl=False)


@click.group("cache")
def cache() -> None:
    """The derivation cache: repeated derive/solve runs of unchanged files skip the symbolic work.

    Entries live in $HOLOCON_CACHE_DIR, else $XDG_CACHE_HOME/holocon, else ~/.cache/holocon, keyed by
    the file's content, the options and holocon's version. `--no-cache` bypasses it for one run.
    """


@cache.command()
def info() -> None:
    """Show the cache directory, its entries and their size."""
    try:
        found = cache_info()
    except HoloconError as error:
        report(error, "")
        sys.exit(error.exit_code)
    click.echo(f"directory: {found.directory}")
    click.echo(f"entries:   {found.entries}")
    click.echo(f"size:      {found.size} bytes ({found.size / 1024:.1f} KiB)")


@cache.command()
def clear() -> None:
    """Delete every cache entry (only holocon's own files are removed; anything else there is listed and left)."""
    try:
        removed = clear_cache()
    except HoloconError as error:
        report(error, "")
        sys.exit(error.exit_code)
    click.echo(f"removed {removed.entries} entr{'y' if removed.entries == 1 else 'ies'} ({removed.size} bytes) from {removed.directory}")
    if removed.skipped:
        # names in the directory are anyone's text: shown escaped, on stderr, and the command still succeeds
        click.echo(f"left {len(removed.skipped)} file{'s' * (len(removed.skipped) != 1)} that holocon does not own:", err=True)
        for line in removed.skipped:
            click.echo(terminal(f"  {line}"), err=True)

