"""`holocon report`: a typeset document of one system's derivation and motion (pdflatex)."""

from __future__ import annotations

import contextlib
import functools
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    OutputFile,
    cache_option,
    check_output_option,
    complete_systems,
    debug_option,
    read_system,
    run_batch,
    timeout_option,
    usage_exit,
)
from holocon.cli.export import FORMS  # the same --form choices
from holocon.cli.options import (
    Values,
    mus_in_units,
    parse_mus,
    parse_numbers,
    samples_option,
    t_end_option,
    values_in_units,
    values_options,
)

from holocon.budget import stage
from holocon.errors import UsageError
from holocon.escape import terminal
from holocon.io.cache import cached_derive


@click.command("report", epilog=EXIT_STATUS_HELP)
@click.argument("file", shell_complete=complete_systems)
@click.option(
    "-o", "--output", type=OutputFile(), default=None,
    help="report.pdf (compiled with pdflatex) or NAME.tex (with its plot, NAME-solve.png, beside it; a file"
    " of that name that an earlier report did not write is never replaced); default: SYSTEM-NAME.pdf in the current folder."
    " Written atomically.",
)
@click.option("--mu", "mus", multiple=True, callback=parse_mus,
              help="mu of the motion (repeat to overlay several), e.g. 0.1 or 0.1/min in a file with units; default: the file's mu.")
@values_options(parse_numbers)
@t_end_option
@samples_option
@click.option(
    "--form", type=click.Choice(list(FORMS)), default="auto", show_default=True,
    help="auto: derive's choice; explicit or mass-matrix force the solved accelerations or the mass-matrix form.",
)
@click.option("-q", "--quiet", is_flag=True, help="No progress and no note of the file written.")
@cache_option
@timeout_option
@debug_option
def report_command(
    file: str, output: Path | None, mus: tuple[float | str, ...], values: Values, t_end: float, samples: int, form: str, quiet: bool,
    use_cache: bool, timeout: float, debug: bool,
) -> None:
    """Typeset FILE's derivation and motion as a PDF (or LaTeX) report.

    The report has every section of `holocon derive` (system, Lagrangian, constraints, equations of
    motion, accelerations, multipliers, constraint forces, momenta, the mu -> 0 check, Hamiltonian,
    reduced system, energy balance), then the motion of `holocon solve` with its plot, table and
    diagnostics. A .pdf needs pdflatex; when it is missing or fails, the .tex is still written beside it.
    --set substitutes parameter values into the derivation and the motion; --initial sets the motion's initial state.

    Example: holocon report disk -o disk.pdf
    """
    if any(isinstance(mu, float) and not math.isfinite(mu) for mu in mus):
        usage_exit(UsageError("--mu must be a finite number"))
    if output is not None:
        if output.suffix.lower() not in (".pdf", ".tex"):
            usage_exit(UsageError(f"-o {output}: the report is a .pdf or a .tex file"))
        try:
            check_extra_outputs(output)
        except UsageError as error:
            usage_exit(error)
    process = functools.partial(
        report_file, output=output, mus=mus, parameters=dict(values.parameters), initial=dict(values.initial), t_end=t_end, samples=samples, explicit=FORMS[form], quiet=quiet, use_cache=use_cache,
    )
    run_batch([file], process, output=None, timeout=timeout, debug=debug, quiet=quiet)



def check_extra_outputs(output: Path) -> None:
    """The plot a .tex report writes beside it: writable, and no file that a report did not write (a .pdf's fallback
    .tex and plot are not required: their failure is reported)."""
    from holocon.render.report import ReportError, check_ours, plot_name

    if output.suffix.lower() == ".tex":
        figure = output.with_name(plot_name(output))
        check_output_option("--output", figure)
        try:
            check_ours(figure)
        except ReportError as error:
            raise UsageError(error.message, error.hint) from None


@contextlib.contextmanager
def _status(enabled: bool) -> Iterator:
    """A rich spinner on stderr naming the current step (only on a terminal)."""
    if not enabled:
        yield lambda step: None
        return
    from rich.console import Console

    with Console(stderr=True).status("holocon report") as status:
        yield lambda step: status.update(f"holocon report: {step}")


def report_file(
    name: str, *, output: Path | None, mus: tuple[float | str, ...], t_end: float, samples: int, explicit: bool | None, quiet: bool,
    use_cache: bool, parameters: dict[str, float] | None = None, initial: dict[str, float] | None = None,
) -> str:
    """Load, derive, solve, plot and typeset one file; a note on stderr names what was written."""
    from holocon.render.report import solutions_for, write_report
    from holocon.symbolic.substitute import with_parameters

    system = read_system(name)
    # values with units (--set l=80cm, --initial theta=30deg, --mu 0.1/min) in the units of this file
    values = values_in_units(Values(parameters or {}, initial or {}), system)
    parameters, initial, mus = dict(values.parameters), dict(values.initial), mus_in_units(mus, system.units)
    system = with_parameters(system, parameters)  # --set reaches the derivation and the motion
    target = output if output is not None else Path(f"{system.name}.pdf")
    if output is None:  # the default name is known once the file is read: checked before the work all the same
        check_output_option("report", target)
        check_extra_outputs(target)
    with _status(not quiet and sys.stderr.isatty()) as show:
        show("deriving")
        with stage("deriving"):
            derivation = cached_derive(system, use_cache=use_cache, with_canonical=True, explicit=explicit)
        show("solving")
        with stage("solving"):
            solutions = solutions_for(
                system, mus, t_end=t_end, samples=samples, use_cache=use_cache, parameters=parameters, initial=initial,
            )
        with stage("typesetting"):
            written = write_report(derivation, solutions, target, on_stage=show)
    if not quiet:
        pages = f" ({written.pages} page{'s' * (written.pages != 1)})" if written.pages else ""
        extra = "".join(f" and {path}" for path in written.extra)
        click.echo(terminal(f"{name}: wrote {written.path}{pages}{extra}"), err=True)
    return ""
