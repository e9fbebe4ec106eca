"""`holocon linearize`: equilibria, small oscillations and stability; Floquet multipliers for periodic driving."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    OutputFile,
    cache_option,
    complete_systems,
    debug_option,
    output_option,
    quiet_option,
    read_system,
    run_batch,
    timeout_option,
    usage_exit,
)
from holocon.cli.flags import flag_text
from holocon.cli.options import Values, parse_numbers, set_option, values_in_units

from holocon.budget import stage
from holocon.errors import UsageError
from holocon.escape import terminal
from holocon.io.cache import cached_derive

FORMATS = ("text", "latex", "json", "jsonl")


def _sweep(context: click.Context, parameter: click.Parameter, value: str | None) -> tuple[str, float, float, int] | None:
    """NAME=LO:HI:N, N evenly spaced values from LO to HI."""
    if value is None:
        return None
    name, equals, text = value.partition("=")
    parts = text.split(":")
    try:
        if not equals or not name.strip() or len(parts) != 3:
            raise ValueError
        low, high, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise click.BadParameter(f"'{value}' is not NAME=LO:HI:N (for example nu=20:150:60)", param=parameter) from None
    if not (math.isfinite(low) and math.isfinite(high)) or count < 2 or count > 10000:
        raise click.BadParameter(f"'{value}': LO and HI must be finite numbers and N between 2 and 10000", param=parameter)
    return name.strip(), low, high, count


@click.command("linearize", epilog=EXIT_STATUS_HELP)
@click.argument("files", nargs=-1, required=True, shell_complete=complete_systems)
@click.option("--about", "about", multiple=True, callback=parse_numbers, metavar="NAME=VALUE",
              help="Start Newton's method here: a coordinate's value (repeatable); the others are solved from the constraints"
                   " (lowest potential energy first). Default: the file's initial positions.")
@click.option("--mu", type=float, default=None, help="Value of mu for the eigenvalues and the verdict; default: the file's mu.")
@set_option(parse_numbers)
@click.option("--floquet", is_flag=True, help="Periodic driving: the periodic orbit near the start and its Floquet multipliers.")
@click.option("--sweep-param", "sweep", callback=_sweep, default=None, metavar="NAME=LO:HI:N",
              help="With --floquet and --plot: the largest |multiplier| for N values of parameter NAME from LO to HI.")
@click.option("--plot", type=OutputFile(), default=None,
              help="With --sweep-param: write max |Floquet multiplier| against the parameter as a PNG.")
@click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="text", show_default=True, help="Output format.")
@click.option("--standalone", is_flag=True, help="LaTeX: a complete document (compiles with pdflatex).")
@output_option
@quiet_option
@cache_option
@timeout_option
@debug_option
def linearize_command(
    files: tuple[str, ...], about: dict[str, float], mu: float | None, parameters: dict[str, float], floquet: bool,
    sweep: tuple[str, float, float, int] | None, plot: Path | None, output_format: str, standalone: bool, output: Path | None,
    quiet: bool, use_cache: bool, timeout: float, debug: bool,
) -> None:
    """Linearize FILES about an equilibrium: M, C, K, the state matrix, frequencies, eigenvalues and stability.

    The equilibrium is found by Newton's method on the equations at rest, from --about (or the file's initial
    positions). With time-independent constraints C = mu M, so every mode of natural frequency omega has the
    eigenvalues -mu/2 +- i sqrt(omega**2 - mu**2/4). Steadily driven systems whose reduced equations do not
    depend on t have relative equilibria (the spinning hoop). Periodically driven ones need --floquet.

    Example: holocon linearize shaken-pendulum --floquet --about x=0 --about y=0.55 --mu 0
    """
    if mu is not None and not math.isfinite(mu):
        usage_exit(UsageError("--mu must be a finite number"))
    if sweep is not None and not floquet:
        usage_exit(UsageError("--sweep-param needs --floquet", "the sweep plots the largest |Floquet multiplier|"))
    if (sweep is None) != (plot is None):
        usage_exit(UsageError("--plot and --sweep-param go together", "for example --sweep-param nu=20:150:60 --plot kapitza.png"))
    if standalone and output_format != "latex":
        usage_exit(UsageError("--standalone applies to --format latex only"))
    if sweep is not None and len(files) > 1:
        usage_exit(UsageError("--sweep-param takes one FILE"))
    process = functools.partial(
        linearize_file, about=about, mu=mu, sets=parameters, floquet=floquet, sweep=sweep, plot=plot, output_format=output_format,
        standalone=standalone, use_cache=use_cache, quiet=quiet,
    )
    run_batch(files, process, output=output, timeout=timeout, debug=debug, quiet=quiet)



def linearize_file(
    name: str, *, about: Mapping[str, float], mu: float | None, sets: Mapping[str, float], floquet: bool,
    sweep: tuple[str, float, float, int] | None, plot: Path | None, output_format: str, standalone: bool, use_cache: bool,
    quiet: bool = False,
) -> str:
    """Load, linearize (or sweep) and render one file; module-level so that worker processes can run it."""
    from holocon.analysis.linearize import LinearizeError, floquet_point, linearize, prepare
    from holocon.render import linearize as render

    system = read_system(name)
    # values with units (--set l=80cm, --about theta=10deg) in the units of this file
    values = values_in_units(Values(sets, about), system, initial_option="--about")
    sets, about = values.parameters, values.initial
    with stage("deriving"):
        derivation = cached_derive(system, use_cache=use_cache, explicit=False)
    with stage("preparing the linearization"):
        prepared = prepare(system, derivation)
    if sweep is not None:
        import numpy as np

        from holocon.numeric.initial import check_names

        parameter, low, high, count = sweep
        try:
            check_names(system, {parameter: 0.0}, {})
        except UsageError as error:
            raise UsageError(f"--sweep-param {error.message.partition(': ')[2]}", error.hint) from None
        points = []
        for value in np.linspace(low, high, count):
            with stage(f"Floquet analysis at {parameter} = {value:g}"):
                point = floquet_point(system, parameter, float(value), about=about, mu=mu, parameters=sets, prepared=prepared)
            points.append(point if not point.failed else dataclasses.replace(
                point, error=flag_text(point.error or ""), hint=None if point.hint is None else flag_text(point.hint)))
        failed = [point for point in points if point.failed]
        if len(failed) == len(points):
            raise LinearizeError(
                f"the Floquet analysis failed at all {len(points)} values of {parameter}; at {parameter} = {failed[0].value:g}:"
                f" {failed[0].error}", failed[0].hint)
        with stage("plotting"):
            render.plot_sweep(points, parameter, plot)
        if failed and not quiet:
            click.echo(terminal(f"{name}: warning: {failure_summary(failed, len(points), parameter)}"), err=True)
        return _sweep_text(system, points, parameter, output_format)
    with stage("linearizing"):
        result = linearize(system, about=about, mu=mu, parameters=sets, floquet=floquet, prepared=prepared)
    if not quiet:
        for warning in result.notes:
            if "periodic orbit starts" not in warning:
                click.echo(terminal(f"{name}: warning: {warning.replace('in the initial values', 'with --about')}"), err=True)
    if output_format in ("json", "jsonl"):
        return render.render_json(result, lines=output_format == "jsonl")
    if output_format == "latex":
        return render.render_latex(result, standalone)
    return render.render_text(result)


def failure_summary(failed: Sequence, total: int, parameter: str) -> str:
    """One line: how many values of the sweep failed, at which, and why (the first few reasons)."""
    shown = "; ".join(f"{parameter} = {point.value:g}: {point.error}" for point in failed[:FAILURES_SHOWN])
    more = f"; and {len(failed) - FAILURES_SHOWN} more" if len(failed) > FAILURES_SHOWN else ""
    return (f"the Floquet analysis failed at {len(failed)} of {total} values of {parameter} (marked 'failed' in the output"
            f" and x in the plot): {shown}{more}")


FAILURES_SHOWN = 3


def _sweep_text(system: object, points: Sequence, parameter: str, output_format: str) -> str:
    """The sweep as a table (text) or one document per value (JSON Lines; a list for JSON), failed values marked."""
    from holocon.render import linearize as render
    from holocon.render.json import dumps

    if output_format == "jsonl":
        return "".join(dumps(render.sweep_document(point, system), True) for point in points)
    if output_format == "json":
        return dumps({"format": "holocon/linearizations", "version": 1, "sweep": parameter,
                      "failed": sum(point.failed for point in points),
                      "linearizations": [render.sweep_document(point, system) for point in points]})
    return render.sweep_table(points, parameter)
