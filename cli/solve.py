"""`holocon solve`: the motion of one or more systems (closed form where one exists, DOP853 otherwise)."""

from __future__ import annotations

import functools
import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click
import sympy

from holocon.budget import stage
from holocon.cache import cached_derive
from holocon.cli.app import (
    EXIT_STATUS_HELP, cache_option, complete_systems, debug_option, jobs_option, main, output_option, quiet_option, read_system,
    run_batch, stdout_is_terminal, timeout_option, usage_exit,
)
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END, METHODS
from holocon.errors import ExpressionError, HoloconError, UsageError
from holocon.expr import Namespace, parse_expression
from holocon.load import resolve_system_path
from holocon.model import System

if TYPE_CHECKING:
    from holocon.numeric import NumericModel

# holocon.solve and holocon.numeric (numpy, scipy) are imported inside the functions below, so that the
# other commands, which register this module too, do not pay for them at start-up.

FORMATS = ("table", "csv", "json", "jsonl", "latex")
DEFAULT_SYSTEM = "disk"


def _assignments(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> dict[str, float]:
    """NAME=VALUE pairs; VALUE a number or a constant expression such as pi/6 (whitelist parser, no eval)."""
    result: dict[str, float] = {}
    for item in values:
        name, equals, text = item.partition("=")
        name = name.replace(" ", "")
        if not equals or not name or not text.strip():
            raise click.BadParameter(f"'{item}' is not NAME=VALUE (for example g=9.81 or 'dot(theta)=1')", param=parameter)
        try:
            value = parse_expression(text.strip(), Namespace({}))
        except ExpressionError as error:
            raise click.BadParameter(f"{name}: '{text.strip()}' is not a number ({error.message})", param=parameter) from None
        if value.free_symbols or not value.is_number:
            raise click.BadParameter(f"{name}: '{text.strip()}' is not a number", param=parameter)
        number = float(sympy.N(value))
        if not math.isfinite(number):
            raise click.BadParameter(f"{name}: '{text.strip()}' is not a finite number", param=parameter)
        result[name] = number
    return result


@main.command(epilog=EXIT_STATUS_HELP)
@click.argument("files", nargs=-1, shell_complete=complete_systems)
@click.option("--mu", "mus", type=float, multiple=True, help="Value of mu (repeat to overlay several); default: the file's mu.")
@click.option("--set", "sets", multiple=True, callback=_assignments, metavar="NAME=VALUE", help="Set a parameter (repeatable).")
@click.option("--initial", "initial", multiple=True, callback=_assignments, metavar="NAME=VALUE",
              help="Initial value of a coordinate or velocity, e.g. theta=0.2 or 'dot(theta)=1' (repeatable).")
@click.option("--t-end", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_T_END, show_default=True, help="End time.")
@click.option("--samples", type=click.IntRange(min=2), default=DEFAULT_SAMPLES, show_default=True,
              help="Evenly spaced samples, both ends included.")
@click.option("--method", type=click.Choice(METHODS), default="auto", show_default=True,
              help="auto: the closed form where one exists (checked against DOP853), else DOP853.")
@click.option("--rtol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_RTOL, show_default=True, help="Relative tolerance of DOP853.")
@click.option("--atol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_ATOL, show_default=True, help="Absolute tolerance of DOP853.")
@click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="table", show_default=True, help="Output format.")
@click.option("--rows", type=click.IntRange(min=2), default=None,
              help="Rows of the table/latex format (default: 11 in a terminal, every sample when piped).")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write a PNG of coordinates and multipliers against time (one per file: FILE-<system>.png for several).")
@click.option("--animate", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write a GIF of the motion, drawn as the file's 'draw:' key says (one per file: FILE-<system>.gif for several).")
@click.option("--speed", type=click.FloatRange(min=0, min_open=True), default=None,
              help="With --animate: seconds of motion per second of animation (default 1, real time).")
@output_option
@jobs_option
@quiet_option
@cache_option
@timeout_option
@debug_option
def solve_command(
    files: tuple[str, ...], mus: tuple[float, ...], sets: dict[str, float], initial: dict[str, float], t_end: float, samples: int,
    method: str, rtol: float, atol: float, output_format: str, rows: int | None, plot: Path | None, animate: Path | None,
    speed: float | None, output: Path | None, jobs: int, quiet: bool, use_cache: bool, timeout: float, debug: bool,
) -> None:
    """Solve the motion of FILES (paths, built-in names, or - for stdin; default: the built-in disk).

    Prints the closed form where the constraints can be eliminated and the reduced equations are linear
    with constant coefficients (the paper's disk: theta(t) = theta0 + c t/mu + (omega0 - c/mu)(1 - exp(-mu t))/mu),
    and a table of coordinates, velocities and multipliers lambda_k(t). Otherwise the constrained equations
    are integrated with DOP853, projected back onto the constraint manifold after every sample.

    Example: holocon solve --mu 0.1 --mu 0.5 --plot disk.png
    """
    files = files or (DEFAULT_SYSTEM,)
    if any(not math.isfinite(mu) for mu in mus):
        usage_exit(UsageError("--mu must be a finite number"))
    if plot is not None and not plot.resolve().parent.is_dir():
        usage_exit(UsageError(f"--plot {plot}: the folder {plot.resolve().parent} does not exist"))
    from holocon.render.animate import command_line_problem

    if (problem := command_line_problem(files, animate, speed, mus)) is not None:
        usage_exit(*problem)
    _check_command_line(files, sets, initial, use_cache)
    styled = stdout_is_terminal() and output is None
    process = functools.partial(
        solve_file, mus=mus, sets=sets, initial=initial, t_end=t_end, samples=samples, method=method, rtol=rtol, atol=atol,
        output_format=output_format, rows=rows, styled=styled, plot=plot, several=len(files) > 1, quiet=quiet,
        use_cache=use_cache, animate=animate, speed=speed or 1.0,
    )
    run_batch(files, process, output=output, timeout=timeout, debug=debug, jobs=jobs, quiet=quiet)


solve_command.name = "solve"


def _check_command_line(files: Sequence[str], sets: Mapping[str, float], initial: Mapping[str, float], use_cache: bool) -> None:
    """--set/--initial names, and --initial values against the constraints, before any work (exit status 2).

    Files that do not load are left for run_batch to report; standard input is checked when it is solved.
    """
    if not sets and not initial:
        return
    import numpy as np

    from holocon.solve import check_names, consistent_initial_state, initial_values, parameter_values
    for name in files:
        if name == "-" or not resolve_system_path(name).is_file():
            continue
        try:
            system = read_system(name)
        except HoloconError:
            continue
        try:
            check_names(system, sets, initial)
            if initial:
                values = parameter_values(system, sets)
                model = numeric_model(system, use_cache)
                p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
                consistent_initial_state(model, p, initial_values(system, values, initial), list(initial))
        except UsageError as error:
            usage_exit(error, name)
        except HoloconError:
            continue


def solve_file(
    name: str, *, mus: Sequence[float], sets: Mapping[str, float], initial: Mapping[str, float], t_end: float, samples: int,
    method: str, rtol: float, atol: float, output_format: str, rows: int | None, styled: bool, plot: Path | None,
    several: bool, quiet: bool, use_cache: bool = True, animate: Path | None = None, speed: float = 1.0,
) -> str:
    """Load, solve for every mu, plot and render one file; module-level so that worker processes can run it."""
    from holocon.solve import solve

    system = read_system(name)
    model = numeric_model(system, use_cache)
    solutions = []
    for mu in mus or (None,):
        with stage("solving" if mu is None else f"solving for mu = {mu:g}"):
            solutions.append(solve(
                system, mu=mu, parameters=sets, initial=initial, t_end=t_end, samples=samples,
                method=method, rtol=rtol, atol=atol, model=model, use_cache=use_cache,
            ))
    if not quiet:
        for warning in dict.fromkeys(w for solution in solutions for w in solution.warnings):
            click.echo(f"{name}: warning: {warning}", err=True)
    if plot is not None:
        with stage("plotting"):
            from holocon.render.plot import write_plot

            write_plot(solutions, plot.with_name(f"{plot.stem}-{system.name}{plot.suffix}") if several else plot)
    if animate is not None:
        with stage("animating"):
            from holocon.render.animate import animate as write_gif

            solve_at = functools.partial(
                solve, system, mu=solutions[0].mu, parameters=sets, initial=initial, t_end=t_end, method=method, rtol=rtol,
                atol=atol, model=model, use_cache=use_cache,
            )
            target = animate.with_name(f"{animate.stem}-{system.name}{animate.suffix}") if several else animate
            report = write_gif(system, lambda count: solve_at(samples=count), target, t_end=t_end, speed=speed,
                               solution=solutions[0], progress=not quiet and not several)
            if report.note and not quiet:
                click.echo(f"{name}: note: {report.note}", err=True)
    with stage("rendering"):
        return render(solutions, output_format, rows, styled)


def numeric_model(system: System, use_cache: bool) -> NumericModel:
    """The numpy functions of a system, generated from its (cached) mass-matrix-form derivation."""
    from holocon.numeric import build_numeric_model

    with stage("deriving"):
        derivation = cached_derive(system, use_cache=use_cache, explicit=False)
    with stage("generating the numeric functions"):
        return build_numeric_model(system, derivation)


def render(solutions: Sequence, output_format: str, rows: int | None, styled: bool) -> str:
    """Render the solutions of one file in the chosen format."""
    if output_format in ("json", "jsonl"):
        from holocon.render import json as render_json

        return render_json.render_solutions(solutions, lines=output_format == "jsonl")
    if output_format == "csv":
        from holocon.render.csv import render_csv

        return render_csv(solutions)
    from holocon.render import table

    if output_format == "latex":
        return table.render_latex(solutions, rows)
    width = shutil.get_terminal_size((120, 24)).columns if styled else None
    return table.render_table(solutions, styled, rows, width)
