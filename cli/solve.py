"""`holocon solve`: the motion of one or more systems (closed form where one exists, DOP853 otherwise)."""

from __future__ import annotations

import dataclasses
import functools
import math
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    OutputFile,
    check_output_option,
    complete_systems,
    limited,
    read_system,
    run_batch,
    stdout_is_terminal,
    system_path,
    usage_exit,
)
from holocon.cli.flags import flag_text
from holocon.cli.options import (
    INTEGRATION_OPTIONS,
    Batch,
    Values,
    batch_options,
    bundle,
    mus_in_units,
    parse_mus,
    parse_numbers,
    values_in_units,
    values_options,
)

from holocon.budget import stage
from holocon.defaults import EVALUATORS, INTEGRATORS, METHODS, PLOT_POINTS
from holocon.errors import HoloconError, UsageError
from holocon.escape import terminal
from holocon.limits import MAX_SAMPLES, LimitError, check_count, check_solution_size, worker_limit
from holocon.model import Solution, System
from holocon.numeric.cached import cached_model, numeric_model
from holocon.settings import AnimateSettings, SolveSettings

if TYPE_CHECKING:
    from holocon.numeric.model import SystemInfo

# holocon.numeric.integrate and holocon.numeric (numpy, scipy) are imported inside the functions below, and sympy only
# where symbolic work is needed: a repeated solve of an unchanged file runs from the code cache
# (holocon.numeric.model's generated source) and imports numpy and scipy alone.

FORMATS = ("table", "csv", "json", "jsonl", "latex")
DEFAULT_SYSTEM = "disk"


@dataclass(frozen=True)
class SolveOutputs:
    """What solve writes besides the batch output: the format, the rows shown, the plot and the animation."""

    output_format: str
    rows: int | None
    plot: Path | None
    plot_force: bool
    animate: Path | None
    speed: float | None


def _solve_settings(t_end: float, samples: int, rtol: float, atol: float, method: str, integrator: str, evaluator: str) -> SolveSettings:
    return SolveSettings(t_end, samples, rtol, atol, method, integrator, evaluator=evaluator)


solve_settings_options = bundle(
    "settings", _solve_settings, *INTEGRATION_OPTIONS,
    click.option("--method", type=click.Choice(METHODS), default="auto", show_default=True,
                 help="auto: the closed form where one exists (checked numerically), else the numerical solution."),
    click.option("--integrator", type=click.Choice(INTEGRATORS), default="auto", show_default=True,
                 help="auto: DOP853, switching to LSODA (BDF) where the system turns out stiff (noted in the diagnostics);"
                      " or a scipy method."),
    click.option("--evaluator", type=click.Choice(EVALUATORS), default="auto", show_default=True,
                 help="auto: numpy, then heyoka's compiled equations from the step where compiling pays for the rest"
                      " (needs holocon[fast]; noted in the diagnostics); numpy or heyoka throughout."),
)
solve_output_options = bundle(
    "outputs", SolveOutputs,
    click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="table", show_default=True, help="Output format."),
    click.option("--rows", type=int, default=None,
                 callback=lambda c, p, v: limited(p, v, lambda rows: check_count("rows", rows, MAX_SAMPLES, "rows", "no solution has more samples", 2)),
                 help="Rows of the table/latex format (default: 11 in a terminal, every sample when piped)."),
    click.option("--plot", type=OutputFile(), default=None,
                 help="Also write a PNG of coordinates and multipliers against time (one per file: FILE-<system>.png for several)."),
    click.option("--plot-force", is_flag=True,
                 help="In the plot, also draw exp(-mu t) lambda_k, the multipliers of the physical constraint forces, next to lambda_k."),
    click.option("--animate", type=OutputFile(), default=None,
                 help="Also write a GIF of the motion, drawn as the file's 'draw:' key says (one per file: FILE-<system>.gif for several)."),
    click.option("--speed", type=click.FloatRange(min=0, min_open=True), default=None,
                 help="With --animate: seconds of motion per second of animation (default 1, real time)."),
)


@click.command("solve", epilog=EXIT_STATUS_HELP)
@click.argument("files", nargs=-1, shell_complete=complete_systems)
@click.option("--mu", "mus", multiple=True, callback=parse_mus,
              help="Value of mu (repeat to overlay several), e.g. 0.1 or 0.1/min in a file with units; default: the file's mu.")
@values_options(parse_numbers)
@solve_settings_options
@solve_output_options
@batch_options
def solve_command(
    files: tuple[str, ...], mus: tuple[float | str, ...], values: Values, settings: SolveSettings, outputs: SolveOutputs, batch: Batch,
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
    if any(isinstance(mu, float) and not math.isfinite(mu) for mu in mus):
        usage_exit(UsageError("--mu must be a finite number"))
    if outputs.plot_force and outputs.plot is None:
        usage_exit(UsageError("--plot-force draws into the plot: give --plot FILE.png too"))
    if outputs.animate is not None or outputs.speed is not None:  # loading the files needs sympy: only when asked
        _check_animation(files, outputs, mus)
    _check_command_line(files, values, mus, batch.use_cache)
    jobs, clamped = worker_limit(batch.jobs)
    if clamped and not batch.quiet:
        click.echo(f"note: --jobs: {clamped}", err=True)
    if outputs.plot is not None:  # the plot is drawn from the dense output, at least as finely as the samples
        settings = dataclasses.replace(settings, plot_points=max(PLOT_POINTS, 2 * settings.samples - 1))
    process = functools.partial(
        solve_file, mus=mus, values=values, settings=settings, outputs=outputs, animation=AnimateSettings(outputs.speed or 1.0),
        styled=stdout_is_terminal() and batch.output is None, several=len(files) > 1, quiet=batch.quiet, use_cache=batch.use_cache,
    )
    run_batch(files, process, output=batch.output, timeout=batch.timeout, debug=batch.debug, jobs=jobs, quiet=batch.quiet)


def _check_animation(files: Sequence[str], outputs: SolveOutputs, mus: Sequence[float]) -> None:
    """--animate with --speed, one mu and drawable files, before any work (exit status 2)."""
    if outputs.animate is None:
        usage_exit(UsageError("--speed goes with --animate", "add --animate FILE.gif"))
    if len(mus) > 1:
        usage_exit(UsageError("--animate draws one motion, but several --mu values are given", "give one --mu (or none for the file's mu)"))
    from holocon.io.load import load_system
    from holocon.render.animate import check_drawable

    for name in files:
        if name == "-" or system_path(name) is None:
            continue  # standard input is checked when it is solved, missing files by the batch
        try:
            check_drawable(load_system(name))
        except UsageError as error:
            usage_exit(error, name)
        except HoloconError:
            continue  # reported, with its position, when the file is processed


def _check_command_line(files: Sequence[str], given: Values, mus: Sequence[float | str], use_cache: bool) -> None:
    """--set/--initial names, values with units, and --initial values against the constraints, before any work (exit status 2).

    Files that do not load are left for run_batch to report; standard input is checked when it is solved.
    """
    if not given.parameters and not given.initial and not any(isinstance(mu, str) for mu in mus):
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
            mus_in_units(mus, system.units)
            values = values_in_units(given, system)
            sets, initial = values.parameters, values.initial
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
    name: str, *, mus: Sequence[float | str], values: Values, settings: SolveSettings, outputs: SolveOutputs,
    animation: AnimateSettings, styled: bool, several: bool, quiet: bool, use_cache: bool = True,
) -> str:
    """Load, solve for every mu, plot and render one file; module-level so that worker processes can run it."""
    from holocon.numeric.integrate import solve

    plot, animate = outputs.plot, outputs.animate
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
    # values with units (--set l=80cm, --mu 0.1/min) are read in the units of this file
    values, mus = values_in_units(values, system), mus_in_units(mus, system.units)
    given = {"parameters": values.parameters, "initial": values.initial, "model": model, "use_cache": use_cache}
    solutions = []
    try:
        # every solution of the file is kept until it is rendered: their samples together are bounded
        check_solution_size(settings.samples, 1 + 2 * len(system.coordinate_names) + len(system.multiplier_names), len(mus or (None,)))
        for mu in mus or (None,):
            with stage("solving" if mu is None else f"solving for mu = {mu:g}"):
                solutions.append(solve(system, mu=mu, **given, **dataclasses.asdict(settings)))
    except LimitError as error:  # the plot's points follow --samples too
        raise error.for_option(f"--samples {settings.samples}") from None
    if not quiet:
        for warning in dict.fromkeys(w for solution in solutions for w in solution.warnings):
            click.echo(terminal(f"{name}: warning: {warning}"), err=True)
    if plot is not None:
        with stage("plotting"):
            from holocon.render.plot import write_plot

            write_plot(solutions, plot.with_name(f"{plot.stem}-{system.name}{plot.suffix}") if several else plot, forces=outputs.plot_force)
    if animate is not None:
        with stage("animating"):
            from holocon.render.animate import animate as write_gif

            def solve_at(count: int) -> Solution:
                frames = dataclasses.replace(settings, samples=count, plot_points=0)
                return solve(system, mu=solutions[0].mu, **given, **dataclasses.asdict(frames))

            target = animate.with_name(f"{animate.stem}-{system.name}{animate.suffix}") if several else animate
            report = write_gif(system, solve_at, target, t_end=settings.t_end, speed=animation.speed,
                               solution=solutions[0], progress=not quiet and not several)
            if report.note and not quiet:
                click.echo(terminal(f"{name}: note: {flag_text(report.note)}"), err=True)
    with stage("rendering"):
        return render(solutions, outputs.output_format, outputs.rows, styled)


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
