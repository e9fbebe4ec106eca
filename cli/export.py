"""`holocon export`: the right-hand side, multipliers and constraint residuals of a system as source code."""

from __future__ import annotations

import functools
from pathlib import Path

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    cache_option,
    complete_systems,
    debug_option,
    output_option,
    read_system,
    run_batch,
    timeout_option,
)

from holocon.budget import stage
from holocon.io.cache import cached_derive

LANGUAGES = ("python", "c", "fortran", "julia", "octave")  # holocon.render.export.LANGUAGES, without importing sympy's printers here
FORMS = {"auto": None, "explicit": True, "mass-matrix": False}


@click.command("export", epilog=EXIT_STATUS_HELP)
@click.argument("file", shell_complete=complete_systems)
@click.option("-l", "--lang", "language", type=click.Choice(LANGUAGES), required=True, help="Target language.")
@click.option(
    "--form", type=click.Choice(list(FORMS)), default="auto", show_default=True,
    help="auto: explicit accelerations where derive solves them, else the mass-matrix form with a linear solve per call;"
    " explicit or mass-matrix force one (like derive --explicit).",
)
@output_option
@cache_option
@timeout_option
@debug_option
def export_command(
    file: str, language: str, form: str, output: Path | None, use_cache: bool, timeout: float, debug: bool,
) -> None:
    """Write FILE's index-1 right-hand side, multipliers and constraint residuals as LANG source code.

    The code is self-contained (numpy for Python, <math.h> for C), takes mu and the parameters as
    arguments, and is printed by sympy's code printers after common-subexpression elimination. A
    header comment names the state ordering [q, dot(q)] and the parameter order.

    Example: holocon export disk --lang c -o disk.c
    """
    process = functools.partial(export_file, language=language, explicit=FORMS[form], use_cache=use_cache)
    run_batch([file], process, output=output, timeout=timeout, debug=debug)



def export_file(name: str, *, language: str, explicit: bool | None, use_cache: bool) -> str:
    """Load, derive (mu symbolic, through the cache) and export one file."""
    from holocon.render.export import export_code

    system = read_system(name)
    with stage("deriving"):
        derivation = cached_derive(system, use_cache=use_cache, explicit=explicit)
    with stage("generating code"):
        return export_code(derivation, language)
