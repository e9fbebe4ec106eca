"""`holocon sweep`: one system solved for a grid, a zip or a random sample of mu, parameter and initial values."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, final

import click
from holocon.cli.app import (
    OutputFile,
    cache_option,
    check_inputs,
    complete_systems,
    debug_option,
    interrupted_status,
    limited,
    output_option,
    quiet_option,
    read_system,
    report,
    usage_exit,
)
from holocon.cli.options import INTEGRATION_OPTIONS, Values, bundle, parse_specs, values_options

from holocon.defaults import DEFAULT_BATCH_SIZE
from holocon.errors import EXIT_OK, EXIT_SYSTEM, HoloconError, UsageError
from holocon.escape import one_line, terminal
from holocon.limits import MAX_BATCH_CELLS, MAX_BATCH_SIZE, MAX_RUNS, LimitError, check_count, check_seed, worker_limit
from holocon.model import System
from holocon.settings import ENGINES, Integration, SweepSettings

if TYPE_CHECKING:
    from holocon.analysis.sweep import SweepBatches, SweepPlan

# holocon.analysis.sweep's engine (numpy, pyarrow, dask) is imported inside the command, so that the other commands,
# which register this module too, do not pay for it at start-up.

SWEEP_EPILOG = (
    "Exit status: 0 every run succeeded; 1 at least one run failed (its row says why; the other rows are written)"
    " or the system could not be processed; 2 the command line is wrong."
)


@dataclass(frozen=True)
class PlanOptions:
    """How the swept values combine: --mu's values, a grid or --zip, or --random N draws with --seed."""

    mu: str | None
    zipped: bool
    random: int | None
    seed: int


@dataclass(frozen=True)
class SweepOutputs:
    """Where the rows go (-f, -o), the trajectories, the plot of --metric, and --resume."""

    output_format: str | None
    output: Path | None
    trajectories: Path | None
    plot: Path | None
    metric: str | None
    resume: bool


def _sweep_settings(
    t_end: float, samples: int, rtol: float, atol: float, batch_size: int, jobs: int | None, scheduler: str | None,
    engine: str = "dop853",
) -> SweepSettings:
    return SweepSettings(Integration(t_end, samples, rtol, atol), batch_size, jobs, scheduler, engine)


plan_options = bundle(
    "plan", PlanOptions,
    click.option("--mu", "mu", metavar="VALUES", help="mu values: START:STOP:COUNT (both ends included), V1,V2,... or one value."),
    click.option("--zip", "zipped", is_flag=True, help="Pair the values (run i takes the i-th of each) instead of the full grid."),
    click.option("--random", "random", type=int, default=None, metavar="N",
                 callback=lambda c, p, v: limited(p, v, lambda n: check_count("random", n, MAX_RUNS, "runs", "rows and batches grow with the runs")),
                 help="N runs drawn uniformly: in START:STOP of a range, among the values of a list."),
    click.option("--seed", type=int, default=0, show_default=True, help="Seed of --random (0 or more).",
                 callback=lambda c, p, v: limited(p, v, check_seed)),
)
sweep_settings_options = bundle(
    "settings", _sweep_settings, *INTEGRATION_OPTIONS,
    click.option("--batch-size", type=int, default=DEFAULT_BATCH_SIZE, show_default=True,
                 callback=lambda c, p, v: limited(p, v, lambda size: check_count(
                     "batch_size", size, MAX_BATCH_SIZE, "runs per batch", "a batch larger than the sweep is the sweep")),
                 help=f"Runs integrated together (bounds the memory, and is cut to keep a batch within {MAX_BATCH_CELLS:,} values;"
                      " the results do not depend on it)."),
    click.option("-j", "--jobs", type=click.IntRange(min=0), default=None, metavar="N",
                 help="Run the batches in N local worker processes (a Dask LocalCluster; 0: one per core) [default: in this"
                      " process; with --scheduler local, one worker per core]."),
    click.option("--scheduler", default=None, metavar="ADDRESS",
                 help="Send the batches to a running dask.distributed scheduler (tcp://HOST:8786), or 'local' for a LocalCluster."),
    click.option("--engine", type=click.Choice(list(ENGINES)), default="dop853", show_default=True,
                 help="How each run is integrated: numpy-batched DOP853, the same method compiled with numba, or"
                      " heyoka's Taylor method in SIMD batches, projected at a grid of check times (pip install"
                      " 'holocon[fast]'; compiled once per process, the rows agree to 1e-8)."),
)
sweep_output_options = bundle(
    "outputs", SweepOutputs,
    click.option("-f", "--format", "output_format", type=click.Choice(["csv", "jsonl", "parquet"]), default=None,
                 help="Format of the rows [default: parquet for an --output ending in .parquet, else csv]."),
    output_option,
    click.option("--trajectories", type=OutputFile(), default=None,
                 help="Also write every sample of every run to FILE (Parquet, long format: run, t, coordinates, velocities, multipliers)."),
    click.option("--plot", type=OutputFile(), default=None, help="Also write a PNG of --metric against the swept value (a heat map for two)."),
    click.option("--metric", default=None, help="Column plotted by --plot [default: the first coordinate at the end time]."),
    click.option("--resume", is_flag=True, help="With a Parquet --output: skip the batches an interrupted run of the same sweep wrote."),
)


@click.command("sweep", epilog=SWEEP_EPILOG)
@click.argument("file", shell_complete=complete_systems)
@plan_options
@values_options(parse_specs)
@sweep_settings_options
@sweep_output_options
@quiet_option
@cache_option
@debug_option
def sweep_command(
    file: str, plan: PlanOptions, values: Values, settings: SweepSettings, outputs: SweepOutputs, quiet: bool, use_cache: bool,
    debug: bool,
) -> None:
    """Solve FILE (a path or a built-in name) for every combination of the given values: one row per run.

    Each row has the run's index and swept values, the state at the end time, the minimum and maximum of
    each coordinate, the largest |lambda_k|, the constraint residuals, the energy drift (at mu = 0), the
    status and a message. Runs are integrated in batches (DOP853 with per-run error control, projected onto
    the constraints at every sample); a failed run is reported in its row and the others go on.

    Each --set and --initial VALUE may be a list or a range, as for --mu (g=9.7,9.81 or theta=0:1.5:31).

    Example: holocon sweep spinning-hoop --set omega=2:10:41 --t-end 100 --metric theta --plot hoop.png
    """
    from holocon.analysis import sweep as engine

    output_format = outputs.output_format or ("parquet" if outputs.output is not None and outputs.output.suffix == ".parquet" else "csv")
    outputs = dataclasses.replace(outputs, output_format=output_format)
    try:
        check_inputs([file])
        if output_format == "parquet" and outputs.output is None:
            raise UsageError("--format parquet needs --output FILE", "Parquet is binary: it is not written to a terminal")
        if file == "-":
            raise UsageError("sweep reads its system from a file or a built-in name, not standard input")
    except UsageError as error:
        usage_exit(error)
    try:
        system = read_system(file)
    except HoloconError as error:
        report(error, file)
        sys.exit(error.exit_code)
    if settings.scheduler in (None, "local"):  # a scheduler's address brings its own workers
        jobs, clamped = worker_limit(settings.jobs)
        if clamped and not quiet:
            click.echo(f"{file}: note: --jobs: {clamped}", err=True)
        settings = dataclasses.replace(settings, jobs=jobs)
    swept, metric = _plan(file, system, plan, values, settings, outputs)
    if not quiet:
        for note in engine.column_notes(engine.renamed_columns(system, swept)):
            click.echo(terminal(f"{file}: note: {note}"), err=True)
    result = _execute(file, system, swept, settings, outputs, use_cache, quiet, debug)
    if outputs.plot is not None:
        _plot(system, swept, result, metric, outputs.plot)
    total = swept.size()
    if not quiet and result.engine != "dop853":
        click.echo(f"{file}: note: engine {result.engine}, compiled in {result.compile_seconds:.1f} s", err=True)
    if not quiet and result.noted:
        click.echo(f"{file}: note: {result.noted} of {total} runs have a note in their message column (how the initial state was made consistent)", err=True)
    if result.failures:
        click.echo(f"{file}: error: {result.failures} of {total} runs failed (their status and message columns say why)", err=True)
        sys.exit(EXIT_SYSTEM)
    sys.exit(EXIT_OK)


def _plan(
    file: str, system: System, plan: PlanOptions, values: Values, settings: SweepSettings, outputs: SweepOutputs,
) -> tuple[SweepPlan, str | None]:
    """The sweep's plan and the plotted column, checked against the system before any run (exit status 2)."""
    from holocon.analysis import sweep as engine

    try:
        swept = engine.make_plan(
            system, mu=plan.mu, parameters=values.parameters, initial=values.initial, zipped=plan.zipped, random=plan.random,
            seed=plan.seed, settings=settings.run,
        )
        columns = engine.row_columns(system, swept)
        metric = outputs.metric
        if outputs.plot is not None:
            if len(swept.axes) not in (1, 2):
                raise UsageError(f"--plot draws one or two swept values, this sweep has {len(swept.axes)}")
            metric = metric or engine.coordinate_column(system.coordinate_names[0])
            if metric not in columns or metric in ("status", "message"):
                raise UsageError(f"--metric {metric}: no such numeric column", f"use one of: {', '.join(c for c in columns if c not in ('status', 'message'))}")
        elif metric is not None:
            raise UsageError("--metric only chooses what --plot draws", "add --plot FILE.png")
        engine.check_stored(system, swept, len(columns), outputs.plot is not None, False)  # Parquet is assembled from parts
    except LimitError as error:
        usage_exit(error.for_option(_limit_option(error, plan, values, settings.run.samples)), file)
    except UsageError as error:
        usage_exit(error, file)
    return swept, metric


def _execute(
    file: str, system: System, swept: SweepPlan, settings: SweepSettings, outputs: SweepOutputs, use_cache: bool, quiet: bool, debug: bool,
) -> SweepBatches:
    """Run every batch, writing the rows as they come; an error or an interrupt ends the command with its status."""
    from holocon.analysis import sweep as engine

    show = not quiet and sys.stderr.isatty()
    written = engine.Outputs(outputs.output, outputs.output_format, outputs.trajectories, outputs.resume,
                             None if outputs.output is not None else sys.stdout)
    try:
        with _Progress(show, system.name) as progress:
            return engine.execute(
                system, swept, outputs=written, engine=engine.Engine(settings.jobs, settings.scheduler, numeric=settings.engine), batch_size=settings.batch_size,
                use_cache=use_cache, keep=outputs.plot is not None, progress=progress.update if show else None,
            )
    except UsageError as error:
        usage_exit(error, file)
    except HoloconError as error:
        report(error, file)
        sys.exit(error.exit_code)
    except KeyboardInterrupt:
        hint = " (run again with --resume to continue)" if outputs.output_format == "parquet" and outputs.output is not None else ""
        click.echo(terminal(f"{file}: interrupted{hint}"), err=True)
        sys.exit(interrupted_status())  # 130 for SIGINT, 143 for SIGTERM
    except Exception as error:
        if debug:
            raise
        report(HoloconError(f"internal error: {type(error).__name__}: {error}", "run with --debug and report it"), file)
        sys.exit(EXIT_SYSTEM)


def _plot(system: System, swept: SweepPlan, result: SweepBatches, metric: str, path: Path) -> None:
    """The PNG of the metric against one swept value (a line) or two (a heat map)."""
    from holocon.analysis import sweep as engine
    from holocon.render.sweep_plot import axis_label, parameter_units, write_sweep_plot

    t_end = swept.settings.t_end
    data = {column: [value for batch in result.rows for value in batch.columns[column]] for column in result.columns}
    state = {*map(engine.coordinate_column, system.coordinate_names), *(f"dot({name})" for name in system.coordinate_names)}
    when = f"at t = {t_end:g}" if metric in state else f"over t in [0, {t_end:g}]" if "(" in metric else ""
    title = f"{system.title or system.name}\n{axis_label(metric)} {when}".rstrip()
    # the system's units where it gives them (every column whose unit is known); else units written in descriptions
    units = engine.column_units(system, swept)
    write_sweep_plot(data, swept.swept_columns, metric, path, title=title, grid=swept.combine == "grid",
                     units=units or parameter_units(system), brackets=bool(units))


def _limit_option(error: LimitError, plan: PlanOptions, values: Values, samples: int) -> str:
    """The command-line option (with its value) behind a library limit: its setting is an axis's column or a setting's name."""
    mu, random = plan.mu, plan.random
    given = [*([f"--mu {mu}"] if mu is not None else []), *(f"--set {k}={v}" for k, v in values.parameters.items()),
             *(f"--initial {k}={v}" for k, v in values.initial.items())]
    if error.setting == "runs":
        return " ".join(given + ([f"--random {random}"] if random is not None else [])) or "the swept values"
    settings = {"samples": f"--samples {samples}", "seed": f"--seed {plan.seed}", "random": f"--random {random}", "mu": f"--mu {mu}"}
    if error.setting in settings:
        return settings[error.setting]
    from holocon.analysis.sweep import Axis

    for kind, specs, option in (("parameter", values.parameters, "--set"), ("initial", values.initial, "--initial")):
        for name, spec in specs.items():
            if Axis(kind, name, ()).column == error.setting:
                return f"{option} {name}={spec}"
    return error.setting


@final
class _Progress:
    """A rich progress bar on stderr (runs done, rate, time left), or nothing."""

    def __init__(self, enabled: bool, name: str) -> None:
        self.enabled = enabled
        self.name = name
        self.progress = None
        self.task = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                ProgressColumn,
                TextColumn,
                TimeRemainingColumn,
            )
            from rich.text import Text

            class Rate(ProgressColumn):
                def render(self, task: object) -> Text:
                    speed = getattr(task, "speed", None)
                    return Text(f"{speed:,.0f} runs/s" if speed else "")

            self.progress = Progress(
                TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), Rate(), TimeRemainingColumn(),
                console=Console(stderr=True), transient=True,
            )
            self.progress.start()
            self.task = self.progress.add_task(one_line(self.name), total=None)
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.progress is not None:
            self.progress.stop()

    def update(self, done: int, total: int) -> None:
        """Runs done out of total."""
        if self.progress is not None:
            self.progress.update(self.task, completed=done, total=total)
