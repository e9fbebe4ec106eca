"""`holocon solve`: the motion of one or more systems (closed form where one exists, DOP853 otherwise)."""

from __future__ import annotations

import functools
import math
import re
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

from holocon.budget import stage
from holocon.cli.app import (
    limited,
    EXIT_STATUS_HELP, OutputFile, cache_option, check_output_option, complete_systems, debug_option, jobs_option, main, output_option, quiet_option, read_system,
    run_batch, split_assignment, stdout_is_terminal, system_path, timeout_option, usage_exit,
)
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END, INTEGRATORS, METHODS, PLOT_POINTS
from holocon.errors import HoloconError, UsageError
from holocon.escape import terminal
from holocon.limits import MAX_SAMPLES, LimitError, check_count, check_samples, check_solution_size, worker_limit
from holocon.model import System

if TYPE_CHECKING:
    from holocon.numeric.model import NumericModel, SystemInfo

# holocon.numeric.integrate and holocon.numeric (numpy, scipy) are imported inside the functions below, and sympy only
# where symbolic work is needed: a repeated solve of an unchanged file runs from the code cache
# (holocon.numeric.model's generated source) and imports numpy and scipy alone.

FORMATS = ("table", "csv", "json", "jsonl", "latex")
MAX_CACHED_FILE_BYTES = 256 * 1024  # holocon.io.load's limit: a larger file is never in the cache
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
DEFAULT_SYSTEM = "disk"


def _assignments(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> dict[str, float]:
    """NAME=VALUE pairs; VALUE a number or a constant expression such as pi/6 (whitelist parser, no eval)."""
    result: dict[str, float] = {}
    for item in values:
        name, text = split_assignment(item, parameter, "NAME=VALUE (for example g=9.81 or 'dot(theta)=1')")
        number = _plain_number(text)
        if number is None:
            number = _constant_expression(name, text, parameter)
        if not math.isfinite(number):
            raise click.BadParameter(f"{name}: '{text}' is not a finite number", param=parameter)
        result[name] = number
    return result


def _plain_number(text: str) -> float | None:
    """A decimal number as the file format writes them (12, -0.5, 1e-3), without the expression parser (and sympy)."""
    if not _DECIMAL.fullmatch(text):
        return None
    return float(text)


def _constant_expression(name: str, text: str, parameter: click.Parameter) -> float:
    """A constant expression such as pi/6, through the whitelist parser (which needs sympy)."""
    import sympy

    from holocon.errors import ExpressionError
    from holocon.io.expr import Namespace, parse_expression

    try:
        value = parse_expression(text, Namespace({}))
    except ExpressionError as error:
        raise click.BadParameter(f"{name}: '{text}' is not a number ({error.message})", param=parameter) from None
    if value.free_symbols or not value.is_number:
        raise click.BadParameter(f"{name}: '{text}' is not a number", param=parameter)
    return float(sympy.N(value))


@main.command(epilog=EXIT_STATUS_HELP)
@click.argument("files", nargs=-1, shell_complete=complete_systems)
@click.option("--mu", "mus", type=float, multiple=True, help="Value of mu (repeat to overlay several); default: the file's mu.")
@click.option("--set", "sets", multiple=True, callback=_assignments, metavar="NAME=VALUE", help="Set a parameter (repeatable).")
@click.option("--initial", "initial", multiple=True, callback=_assignments, metavar="NAME=VALUE",
              help="Initial value of a coordinate or velocity, e.g. theta=0.2 or 'dot(theta)=1' (repeatable).")
@click.option("--t-end", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_T_END, show_default=True, help="End time.")
@click.option("--samples", type=int, default=DEFAULT_SAMPLES, show_default=True, callback=lambda c, p, v: limited(p, v, check_samples),
              help=f"Evenly spaced samples, both ends included (2 to {MAX_SAMPLES:,}).")
@click.option("--method", type=click.Choice(METHODS), default="auto", show_default=True,
              help="auto: the closed form where one exists (checked numerically), else the numerical solution.")
@click.option("--integrator", type=click.Choice(INTEGRATORS), default="auto", show_default=True,
              help="auto: DOP853, switching to LSODA (BDF) where the system turns out stiff (noted in the diagnostics); or a scipy method.")
@click.option("--rtol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_RTOL, show_default=True, help="Relative tolerance of the integrator.")
@click.option("--atol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_ATOL, show_default=True, help="Absolute tolerance of the integrator.")
@click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="table", show_default=True, help="Output format.")
@click.option("--rows", type=int, default=None,
              callback=lambda c, p, v: limited(p, v, lambda rows: check_count("rows", rows, MAX_SAMPLES, "rows", "no solution has more samples", 2)),
              help="Rows of the table/latex format (default: 11 in a terminal, every sample when piped).")
@click.option("--plot", type=OutputFile(), default=None,
              help="Also write a PNG of coordinates and multipliers against time (one per file: FILE-<system>.png for several).")
@click.option("--plot-force", is_flag=True,
              help="In the plot, also draw exp(-mu t) lambda_k, the multipliers of the physical constraint forces, next to lambda_k.")
@click.option("--animate", type=OutputFile(), default=None,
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
    method: str, integrator: str, rtol: float, atol: float, output_format: str, rows: int | None, plot: Path | None,
    plot_force: bool, animate: Path | None, speed: float | None, output: Path | None, jobs: int, quiet: bool, use_cache: bool,
    timeout: float, debug: bool,
) -> None:
    """Solve the motion of FILES (paths, built-in names, or - for stdin; default: the built-in disk).

    Prints the closed form where the constraints can be eliminated and the reduced equations are linear
    with constant coefficients (the paper's disk: theta(t) = theta0 + c t/mu + (omega0 - c/mu)(1 - exp(-mu t))/mu),
    and a table of coordinates, velocities and multipliers lambda_k(t). Otherwise the constrained equations
    are integrated with DOP853 (LSODA where they are stiff), projected back onto the constraint manifold
    where they drift and at every sample. Plots are drawn from the integrator's dense output.

    Example: holocon solve --mu 0.1 --mu 0.5 --plot disk.png
    """
    files = files or (DEFAULT_SYSTEM,)
    if any(not math.isfinite(mu) for mu in mus):
        usage_exit(UsageError("--mu must be a finite number"))
    if plot_force and plot is None:
        usage_exit(UsageError("--plot-force draws into the plot: give --plot FILE.png too"))
    if animate is not None or speed is not None:  # holocon.render.animate loads the files (sympy): only when asked
        from holocon.render.animate import command_line_problem

        if (problem := command_line_problem(files, animate, speed, mus)) is not None:
            usage_exit(*problem)
    _check_command_line(files, sets, initial, use_cache)
    jobs, clamped = worker_limit(jobs)
    if clamped and not quiet:
        click.echo(f"note: --jobs: {clamped}", err=True)
    styled = stdout_is_terminal() and output is None
    process = functools.partial(
        solve_file, mus=mus, sets=sets, initial=initial, t_end=t_end, samples=samples, method=method, rtol=rtol, atol=atol,
        output_format=output_format, rows=rows, styled=styled, plot=plot, several=len(files) > 1, quiet=quiet,
        use_cache=use_cache, animate=animate, speed=speed or 1.0, integrator=integrator, plot_force=plot_force,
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

    from holocon.numeric.integrate import check_names, consistent_initial_state, initial_values, parameter_values
    for name in files:
        if name == "-" or system_path(name) is None:
            continue
        try:
            model = cached_model(name) if use_cache else None
            system = model.info if model is not None else read_system(name)
        except HoloconError:
            continue
        try:
            check_names(system, sets, initial)
            if initial:
                values = parameter_values(system, sets)
                model = model or numeric_model(system, use_cache)
                p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
                consistent_initial_state(model, p, initial_values(system, values, initial, model), list(initial))
        except UsageError as error:
            usage_exit(error, name)
        except HoloconError:
            continue


def solve_file(
    name: str, *, mus: Sequence[float], sets: Mapping[str, float], initial: Mapping[str, float], t_end: float, samples: int,
    method: str, rtol: float, atol: float, output_format: str, rows: int | None, styled: bool, plot: Path | None,
    several: bool, quiet: bool, use_cache: bool = True, animate: Path | None = None, speed: float = 1.0,
    integrator: str = "auto", plot_force: bool = False,
) -> str:
    """Load, solve for every mu, plot and render one file; module-level so that worker processes can run it."""
    from holocon.numeric.integrate import solve

    # An unchanged file's generated code comes from the cache, with no sympy; else load, derive and generate.
    # (The animation draws from the file's draw: key, which needs the loaded System.)
    model = cached_model(name) if use_cache and name != "-" and animate is None else None
    system: System | SystemInfo
    if model is not None:
        system = model.info
    else:
        system = read_system(name)
    if several:  # each file's own plot and animation (OUT-<system>.png), checked before it is solved
        for option, path in (("--plot", plot), ("--animate", animate)):
            if path is not None:
                check_output_option(option, path.with_name(f"{path.stem}-{system.name}{path.suffix}"))
    if model is None:
        model = numeric_model(system, use_cache)
    solutions = []
    try:
        # every solution of the file is kept until it is rendered: their samples together are bounded
        check_solution_size(samples, 1 + 2 * len(system.coordinate_names) + len(system.multiplier_names), len(mus or (None,)))
        for mu in mus or (None,):
            with stage("solving" if mu is None else f"solving for mu = {mu:g}"):
                solutions.append(solve(
                    system, mu=mu, parameters=sets, initial=initial, t_end=t_end, samples=samples,
                    method=method, rtol=rtol, atol=atol, model=model, use_cache=use_cache, integrator=integrator,
                    plot_points=max(PLOT_POINTS, 2 * samples - 1) if plot is not None else 0,
                ))
    except LimitError as error:  # the plot's points follow --samples too
        raise error.for_option(f"--samples {samples}") from None
    if not quiet:
        for warning in dict.fromkeys(w for solution in solutions for w in solution.warnings):
            click.echo(terminal(f"{name}: warning: {warning}"), err=True)
    if plot is not None:
        with stage("plotting"):
            from holocon.render.plot import write_plot

            write_plot(solutions, plot.with_name(f"{plot.stem}-{system.name}{plot.suffix}") if several else plot, forces=plot_force)
    if animate is not None:
        with stage("animating"):
            from holocon.render.animate import animate as write_gif

            solve_at = functools.partial(
                solve, system, mu=solutions[0].mu, parameters=sets, initial=initial, t_end=t_end, method=method, rtol=rtol,
                atol=atol, model=model, use_cache=use_cache, integrator=integrator,
            )
            target = animate.with_name(f"{animate.stem}-{system.name}{animate.suffix}") if several else animate
            report = write_gif(system, lambda count: solve_at(samples=count), target, t_end=t_end, speed=speed,
                               solution=solutions[0], progress=not quiet and not several)
            if report.note and not quiet:
                click.echo(terminal(f"{name}: note: {report.note}"), err=True)
    with stage("rendering"):
        return render(solutions, output_format, rows, styled)


def numeric_model(system: System, use_cache: bool) -> NumericModel:
    """The numpy functions of a system, from the code cache, else generated from its (cached) mass-matrix-form derivation."""
    from holocon.io.cache import cached_derive, cached_text
    from holocon.numeric.model import NumericCode, generate_code, model_from_code

    def generate() -> str:
        with stage("deriving"):
            derivation = cached_derive(system, use_cache=use_cache, explicit=False)
        with stage("generating the numeric functions"):
            return generate_code(system, derivation).to_json()

    text = cached_text(NUMERIC_CODE, system.text, system.source, {}, generate, use_cache=use_cache, check=NumericCode.checked)
    return model_from_code(NumericCode.from_json(text), system)


NUMERIC_CODE = "numeric-code"


def cached_model(name: str) -> NumericModel | None:
    """The numeric model of FILE from the code cache alone (numpy only), or None when the cache has no intact entry."""
    from holocon.io.cache import cached_text
    from holocon.numeric.model import NumericCode, UnsafeSource, model_from_code

    path = system_path(name)
    if path is None:
        return None
    with stage("loading"):
        try:
            with open(path, "rb") as stream:
                data = stream.read(MAX_CACHED_FILE_BYTES + 1)
            text = data.decode("utf-8")
        except (OSError, UnicodeDecodeError):
            return None
        if len(data) > MAX_CACHED_FILE_BYTES:
            return None
        stored = cached_text(NUMERIC_CODE, text, name, {}, None, check=NumericCode.checked)
        if stored is None:
            return None
        try:
            code = NumericCode.from_json(stored)
            if code.info.text != text:
                return None
            return model_from_code(code.read_as(name))
        except (UnsafeSource, ValueError, KeyError, TypeError):
            return None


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
