"""`holocon export`: the right-hand side, multipliers and constraint residuals of a system as source code."""

from __future__ import annotations

import functools
from pathlib import Path

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    cache_option,
    check_output_option,
    complete_systems,
    debug_option,
    output_option,
    read_system,
    run_batch,
    timeout_option,
    usage_exit,
)

from holocon.budget import stage
from holocon.errors import UsageError
from holocon.escape import one_line
from holocon.io.cache import cached_derive
from holocon.io.files import replacing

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

    With --lang c and -o FILE.c, the prototypes and sizes go to FILE.h beside it, which FILE.c includes.

    Example: holocon export disk --lang c -o disk.c
    """
    header = c_header_path(output) if language == "c" else None
    if header is not None:
        try:
            check_header(output, header)  # type: ignore[arg-type]  (a header implies an output)
        except UsageError as error:
            usage_exit(error)
    process = functools.partial(export_file, language=language, explicit=FORMS[form], use_cache=use_cache, header=header)
    run_batch([file], process, output=output, timeout=timeout, debug=debug)


HEADER_SNIFF = 4096  # bytes of an existing header read to see whether holocon wrote it


def c_header_path(output: Path | None) -> Path | None:
    """The header written beside a C export: FILE.h for -o FILE.c, none for standard output or another suffix."""
    return output.with_suffix(".h") if output is not None and output.suffix.lower() == ".c" else None


def check_header(output: Path, header: Path) -> None:
    """A UsageError when the header cannot be written, or exists and is not one holocon wrote (never overwrite a user's file)."""
    from holocon.render.export.c import MARK, header_name_problem

    if (problem := header_name_problem(header.name)) is not None:
        raise UsageError(f"--output {one_line(str(output))}: the header {one_line(header.name)}: {problem}",
                         "name the .c file with letters, digits, '-', '_' and '.'")
    check_output_option("--output", header)
    if not header.exists():
        return
    try:
        with header.open("rb") as stream:
            head = stream.read(HEADER_SNIFF).decode("utf-8", errors="replace").splitlines()[:2]
    except OSError as error:
        raise UsageError(f"--output {one_line(str(output))}: cannot read {one_line(str(header))}: {error.strerror}") from None
    if not any(MARK in line for line in head):
        raise UsageError(
            f"--output {one_line(str(output))}: {one_line(str(header))} exists and holocon did not write it",
            f"the C export writes its header there: move {one_line(header.name)} away, or give -o another name",
        )


def export_file(name: str, *, language: str, explicit: bool | None, use_cache: bool, header: Path | None = None) -> str:
    """Load, derive (mu symbolic, through the cache) and export one file; a C export's header is written to `header`."""
    from holocon.render.export import export_code

    system = read_system(name)
    with stage("deriving"):
        derivation = cached_derive(system, use_cache=use_cache, explicit=explicit)
    with stage("generating code"):
        if header is None:
            return export_code(derivation, language)
        from holocon.render.export import plan
        from holocon.render.export.c import c_header, c_source

        exported = plan(derivation)
        source, text = c_source(exported, header.name), c_header(exported, header.name)
    # Written before the .c (which run_batch writes next), so that the .c never stands without its header.
    with replacing(header) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return source
