"""`holocon sweep`: one system solved for a grid, a zip or a random sample of mu, parameter and initial values."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import click
from holocon.cli.app import (
    limited,
    OutputFile,
    cache_option,
    check_inputs,
    complete_systems,
    debug_option,
    interrupted_status,
    main,
    output_option,
    quiet_option,
    read_system,
    report,
    split_assignment,
    usage_exit,
)

from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END
from holocon.errors import EXIT_OK, EXIT_SYSTEM, HoloconError, UsageError
from holocon.escape import one_line, terminal
from holocon.limits import (
    MAX_BATCH_CELLS,
    MAX_BATCH_SIZE,
    MAX_RUNS,
    MAX_SAMPLES,
    LimitError,
    check_count,
    check_samples,
    check_seed,
    worker_limit,
)

# holocon.analysis.sweep's engine (numpy, pyarrow, dask) is imported inside the command, so that the other commands,
# which register this module too, do not pay for it at start-up.

SWEEP_EPILOG = (
    "Exit status: 0 every run succeeded; 1 at least one run failed (its row says why; the other rows are written)"
    " or the system could not be processed; 2 the command line is wrong."
)


def _named_specs(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> dict[str, str]:
    """NAME=SPEC pairs (SPEC: START:STOP:COUNT, V1,V2,... or one value), checked later against the system."""
    result: dict[str, str] = {}
    for item in values:
        name, text = split_assignment(item, parameter, "NAME=VALUES (for example g=9.7,9.81 or theta=0:1.5:31)")
        result[name] = text
    return result


@main.command(epilog=SWEEP_EPILOG)
@click.argument("file", shell_complete=complete_systems)
@click.option("--mu", "mu", metavar="VALUES", help="mu values: START:STOP:COUNT (both ends included), V1,V2,... or one value.")
@click.option("--set", "sets", multiple=True, callback=_named_specs, metavar="NAME=VALUES", help="Parameter values (repeatable).")
@click.option("--initial", "initial", multiple=True, callback=_named_specs, metavar="NAME=VALUES",
              help="Initial values of a coordinate or velocity, e.g. theta=0:1.5:31 or 'dot(theta)=0,1' (repeatable).")
@click.option("--zip", "zipped", is_flag=True, help="Pair the values (run i takes the i-th of each) instead of the full grid.")
@click.option("--random", "random", type=int, default=None, metavar="N",
              callback=lambda c, p, v: limited(p, v, lambda n: check_count("random", n, MAX_RUNS, "runs", "rows and batches grow with the runs")),
              help="N runs drawn uniformly: in START:STOP of a range, among the values of a list.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of --random (0 or more).",
              callback=lambda c, p, v: limited(p, v, check_seed))
@click.option("--t-end", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_T_END, show_default=True, help="End time.")
@click.option("--samples", type=int, default=DEFAULT_SAMPLES, show_default=True, callback=lambda c, p, v: limited(p, v, check_samples),
              help=f"Evenly spaced samples per run, both ends included (2 to {MAX_SAMPLES:,}).")
@click.option("--rtol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_RTOL, show_default=True, help="Relative tolerance of DOP853 (per run).")
@click.option("--atol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_ATOL, show_default=True, help="Absolute tolerance of DOP853 (per run).")
@click.option("-f", "--format", "output_format", type=click.Choice(["csv", "jsonl", "parquet"]), default=None,
              help="Format of the rows [default: parquet for an --output ending in .parquet, else csv].")
@output_option
@click.option("--trajectories", type=OutputFile(), default=None,
              help="Also write every sample of every run to FILE (Parquet, long format: run, t, coordinates, velocities, multipliers).")
@click.option("--plot", type=OutputFile(), default=None,
              help="Also write a PNG of --metric against the swept value (a heat map for two).")
@click.option("--metric", default=None, help="Column plotted by --plot [default: the first coordinate at the end time].")
@click.option("--batch-size", type=int, default=512, show_default=True,
              callback=lambda c, p, v: limited(p, v, lambda size: check_count("batch_size", size, MAX_BATCH_SIZE, "runs per batch", "a batch larger than the sweep is the sweep")),
              help=f"Runs integrated together (bounds the memory, and is cut to keep a batch within {MAX_BATCH_CELLS:,} values; the results do not depend on it).")
@click.option("-j", "--jobs", type=click.IntRange(min=0), default=None, metavar="N",
              help="Run the batches in N local worker processes (a Dask LocalCluster; 0: one per core) [default: in this"
                   " process; with --scheduler local, one worker per core].")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Send the batches to a running dask.distributed scheduler (tcp://HOST:8786), or 'local' for a LocalCluster.")
@click.option("--resume", is_flag=True, help="With a Parquet --output: skip the batches an interrupted run of the same sweep wrote.")
@quiet_option
@cache_option
@debug_option
def sweep_command(
    file: str, mu: str | None, sets: dict[str, str], initial: dict[str, str], zipped: bool, random: int | None, seed: int,
    t_end: float, samples: int, rtol: float, atol: float, output_format: str | None, output: Path | None,
    trajectories: Path | None, plot: Path | None, metric: str | None, batch_size: int, jobs: int | None, scheduler: str | None,
    resume: bool, quiet: bool, use_cache: bool, debug: bool,
) -> None:
    """Solve FILE (a path or a built-in name) for every combination of the given values: one row per run.

    Each row has the run's index and swept values, the state at the end time, the minimum and maximum of
    each coordinate, the largest |lambda_k|, the constraint residuals, the energy drift (at mu = 0), the
    status and a message. Runs are integrated in batches (DOP853 with per-run error control, projected onto
    the constraints at every sample); a failed run is reported in its row and the others go on.

    Example: holocon sweep spinning-hoop --set omega=2:10:41 --t-end 100 --metric theta --plot hoop.png
    """
    from holocon.analysis import sweep as engine

    output_format = output_format or ("parquet" if output is not None and output.suffix == ".parquet" else "csv")
    try:
        check_inputs([file])
        if output_format == "parquet" and output is None:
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
    if scheduler in (None, "local"):  # a scheduler's address brings its own workers
        jobs, clamped = worker_limit(jobs)
        if clamped and not quiet:
            click.echo(f"{file}: note: --jobs: {clamped}", err=True)
    try:
        plan = engine.make_plan(
            system, mu=mu, parameters=sets, initial=initial, zipped=zipped, random=random, seed=seed,
            settings=engine.Settings(t_end, samples, rtol, atol),
        )
        columns = engine.row_columns(system, plan)
        if plot is not None:
            if len(plan.axes) not in (1, 2):
                raise UsageError(f"--plot draws one or two swept values, this sweep has {len(plan.axes)}")
            metric = metric or engine.coordinate_column(system.coordinate_names[0])
            if metric not in columns or metric in ("status", "message"):
                raise UsageError(f"--metric {metric}: no such numeric column", f"use one of: {', '.join(c for c in columns if c not in ('status', 'message'))}")
        elif metric is not None:
            raise UsageError("--metric only chooses what --plot draws", "add --plot FILE.png")
        engine.check_stored(system, plan, len(columns), output_format == "parquet" or plot is not None, False)
    except LimitError as error:
        usage_exit(error.for_option(_limit_option(error, mu, sets, initial, random, samples, seed)), file)
    except UsageError as error:
        usage_exit(error, file)
    if not quiet:
        for note in engine.column_notes(engine.renamed_columns(system, plan)):
            click.echo(terminal(f"{file}: note: {note}"), err=True)

    outputs = engine.Outputs(output, output_format, trajectories, resume, None if output is not None else sys.stdout)
    show = not quiet and sys.stderr.isatty()
    try:
        with _Progress(show, system.name) as progress:
            result = engine.execute(
                system, plan, outputs=outputs, engine=engine.Engine(jobs, scheduler), batch_size=batch_size,
                use_cache=use_cache, keep=plot is not None, progress=progress.update if show else None,
            )
    except UsageError as error:
        usage_exit(error, file)
    except HoloconError as error:
        report(error, file)
        sys.exit(error.exit_code)
    except KeyboardInterrupt:
        hint = " (run again with --resume to continue)" if output_format == "parquet" and output is not None else ""
        click.echo(terminal(f"{file}: interrupted{hint}"), err=True)
        sys.exit(interrupted_status())  # 130 for SIGINT, 143 for SIGTERM
    except Exception as error:
        if debug:
            raise
        report(HoloconError(f"internal error: {type(error).__name__}: {error}", "run with --debug and report it"), file)
        sys.exit(EXIT_SYSTEM)
    if plot is not None:
        from holocon.render.sweep_plot import write_sweep_plot

        data = {column: [value for batch in result.rows for value in batch.columns[column]] for column in result.columns}
        state = {*map(engine.coordinate_column, system.coordinate_names), *(f"dot({name})" for name in system.coordinate_names)}
        when = f"at t = {t_end:g}" if metric in state else f"over t in [0, {t_end:g}]" if "(" in metric else ""
        title = f"{system.title or system.name}\n{metric} {when}".rstrip()
        write_sweep_plot(data, plan.swept_columns, metric, plot, title=title, grid=plan.combine == "grid")
    total = plan.size()
    if not quiet:
        if result.noted:
            click.echo(f"{file}: note: {result.noted} of {total} runs have a note in their message column (how the initial state was made consistent)", err=True)
    if result.failures:
        click.echo(f"{file}: error: {result.failures} of {total} runs failed (their status and message columns say why)", err=True)
        sys.exit(EXIT_SYSTEM)
    sys.exit(EXIT_OK)


sweep_command.name = "sweep"


def _limit_option(
    error: LimitError, mu: str | None, sets: dict[str, str], initial: dict[str, str], random: int | None, samples: int, seed: int,
) -> str:
    """The command-line option (with its value) behind a library limit: its setting is an axis's column or a setting's name."""
    values = [*([f"--mu {mu}"] if mu is not None else []), *(f"--set {k}={v}" for k, v in sets.items()),
              *(f"--initial {k}={v}" for k, v in initial.items())]
    if error.setting == "runs":
        return " ".join(values + ([f"--random {random}"] if random is not None else [])) or "the swept values"
    settings = {"samples": f"--samples {samples}", "seed": f"--seed {seed}", "random": f"--random {random}", "mu": f"--mu {mu}"}
    if error.setting in settings:
        return settings[error.setting]
    from holocon.analysis.sweep import Axis

    for kind, specs, option in (("parameter", sets, "--set"), ("initial", initial, "--initial")):
        for name, spec in specs.items():
            if Axis(kind, name, ()).column == error.setting:
                return f"{option} {name}={spec}"
    return error.setting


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
