"""`holocon derive`: equations of motion of one or more system files."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from holocon.budget import stage
from holocon.cache import cached_derive
from holocon.cli.app import (
    EXIT_STATUS_HELP, cache_option, debug_option, files_argument, jobs_option, main, output_option, quiet_option, read_system,
    run_batch, stdout_is_terminal, timeout_option,
)
from holocon.render import json as render_json

FORMATS = ("text", "latex", "json", "jsonl")


@main.command(epilog=EXIT_STATUS_HELP)
@files_argument
@click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="text", show_default=True, help="Output format.")
@click.option("--standalone", is_flag=True, help="With --format latex: a complete document that compiles with pdflatex.")
@click.option("--mu", type=float, default=None, help="Substitute this number for mu (default: mu stays symbolic).")
@output_option
@jobs_option
@cache_option
@quiet_option
@timeout_option
@debug_option
def derive_command(
    files: tuple[str, ...], output_format: str, standalone: bool, mu: float | None, output: Path | None,
    jobs: int, use_cache: bool, quiet: bool, timeout: float, debug: bool,
) -> None:
    """Derive the equations of motion of FILES (paths, built-in names, or - for stdin).

    Prints the Lagrangian L = L0 exp(mu t), the Euler-Lagrange equations with multipliers
    (d/dt dL/dqdot - dL/dq = exp(mu t) Q + sum lambda_k df_k/dq), accelerations, multipliers,
    constraint forces, momenta and the mu -> 0 limit.

    Example: holocon derive systems/disk.yaml --format json
    """
    styled = stdout_is_terminal() and output is None
    process = functools.partial(
        derive_file, output_format=output_format, standalone=standalone, styled=styled, mu=mu, use_cache=use_cache
    )
    run_batch(files, process, output=output, timeout=timeout, debug=debug, jobs=jobs, quiet=quiet)


derive_command.name = "derive"


def derive_file(name: str, *, output_format: str, standalone: bool, styled: bool, mu: float | None, use_cache: bool) -> str:
    """Load, derive (through the cache) and render one file; module-level so that worker processes can run it."""
    system = read_system(name)
    with stage("deriving"):
        derivation = cached_derive(system, mu, use_cache=use_cache)
    with stage("rendering"):
        return render(derivation, output_format, standalone, styled)


def render(derivation, output_format: str, standalone: bool, styled: bool) -> str:
    """Render a derivation in the chosen format."""
    if output_format in ("json", "jsonl"):
        return render_json.render_derivation(derivation, lines=output_format == "jsonl")
    if output_format == "latex":
        from holocon.render import latex

        return latex.render_derivation(derivation, standalone=standalone)
    from holocon.render import text

    return text.render_derivation(derivation, styled=styled)
