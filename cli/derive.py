"""`holocon derive`: equations of motion of one or more system files."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import click
from holocon.cli.app import (
    EXIT_STATUS_HELP,
    cache_option,
    debug_option,
    files_argument,
    jobs_option,
    output_option,
    quiet_option,
    read_system,
    run_batch,
    stdout_is_terminal,
    timeout_option,
)
from holocon.cli.options import Values, budget_options, parse_numbers, values_in_units, values_options

from holocon.budget import Budgets, Profile, stage, timed
from holocon.io.cache import cached_derive
from holocon.render import json as render_json
from holocon.render.sections import SECTIONS
from holocon.symbolic.canonical import SECTION_SECONDS
from holocon.symbolic.derive import EXPLICIT_MAX_TERMS

CANONICAL_SECTIONS = ("hamiltonian", "reduced", "energy")  # the ones that need holocon.symbolic.canonical

FORMATS = ("text", "latex", "json", "jsonl")


@click.command("derive", epilog=EXIT_STATUS_HELP)
@files_argument
@click.option("-f", "--format", "output_format", type=click.Choice(FORMATS), default="text", show_default=True, help="Output format.")
@click.option("--standalone", is_flag=True, help="With --format latex: a complete document that compiles with pdflatex.")
@click.option("--mu", type=float, default=None, help="Substitute this number for mu (default: mu stays symbolic).")
@values_options(parse_numbers)
@click.option(
    "--explicit", is_flag=True,
    help=f"Solve accelerations and multipliers symbolically even where the exact solve is estimated above {EXPLICIT_MAX_TERMS:,}"
    " terms, where the report otherwise stops at the mass-matrix form M, J, forcing and bias (can be slow).",
)
@click.option(
    "--unbounded", is_flag=True,
    help=f"Compute every part of the canonical method (Hamiltonian, reduced system, energy balance) however long it takes"
    f" (still within --timeout), instead of marking a part that needs more than {SECTION_SECONDS:g} s unavailable;"
    " its canonical part is not cached.",
)
@click.option(
    "-s", "--section", "sections", multiple=True, type=click.Choice(list(SECTIONS)),
    help="Print only this part of the report (repeatable, in the order given; text and latex formats).",
)
@budget_options
@click.option(
    "--profile", "show_profile", is_flag=True,
    help="Print to stderr where each file's time went (load, equations, checks, solve, simplify, canonical part,"
    " rendering), in wall and CPU seconds; --debug prints it too.",
)
@output_option
@jobs_option
@cache_option
@quiet_option
@timeout_option
@debug_option
def derive_command(
    files: tuple[str, ...], output_format: str, standalone: bool, mu: float | None, explicit: bool, sections: tuple[str, ...],
    output: Path | None, jobs: int, use_cache: bool, quiet: bool, timeout: float, debug: bool, unbounded: bool = False,
    budgets: Budgets | None = None, show_profile: bool = False, values: Values | None = None,
) -> None:
    """Derive the equations of motion of FILES (paths, built-in names, or - for stdin).

    Prints the Lagrangian L = L0 exp(mu t), the Euler-Lagrange equations with multipliers
    (d/dt dL/dqdot - dL/dq = exp(mu t) Q + sum lambda_k df_k/dq), accelerations, multipliers,
    constraint forces, momenta, the mu -> 0 limit, the Hamiltonian with Hamilton's equations, the
    reduced system in the independent coordinates and the energy balance. Where the exact solve is
    estimated to be too large, the accelerations are left implicit in the linear system
    M ddot(q) - J^T Lambda = forcing, J ddot(q) = -c, with a note; --explicit solves them anyway. A
    part of the canonical method that does not finish within its bound is marked unavailable, with a
    note; --unbounded computes it anyway.

    Example: holocon derive systems/disk.yaml --section reduced --section hamiltonian
    """
    if sections and output_format in ("json", "jsonl"):
        raise click.UsageError("--section selects parts of the text and latex reports; JSON always holds every key")
    if values is not None and values.initial:
        # the derivation holds for every state: evaluating one is solve's work (its table starts at t = 0)
        raise click.UsageError(
            "--initial: derive's results hold for every state, so there is no initial state to give;"
            " for the motion from one, use `holocon solve FILE --initial NAME=VALUE` (--set substitutes parameters here)"
        )
    styled = stdout_is_terminal() and output is None
    process = functools.partial(
        derive_file, parameters=dict(values.parameters) if values is not None else {}, output_format=output_format, standalone=standalone, styled=styled, mu=mu, use_cache=use_cache,
        sections=sections or None, explicit=explicit or None, unbounded=unbounded, budgets=budgets,
        show_profile=show_profile or debug,
    )
    run_batch(files, process, output=output, timeout=timeout, debug=debug, jobs=jobs, quiet=quiet)



def derive_file(
    name: str, *, output_format: str, standalone: bool, styled: bool, mu: float | None, use_cache: bool,
    sections: tuple[str, ...] | None = None, explicit: bool | None = None, unbounded: bool = False,
    budgets: Budgets | None = None, show_profile: bool = False, parameters: dict[str, float] | None = None,
) -> str:
    """Load, derive (through the cache) and render one file; module-level so that worker processes can run it.

    show_profile: print where the time went to stderr once the file is rendered.
    """
    profile = Profile() if show_profile else None
    with timed(profile, "load"):
        system = read_system(name)
    if parameters:  # values with units (--set l=80cm) in the units of this file
        parameters = dict(values_in_units(Values(parameters, {}), system).parameters)
    if parameters:  # --set: the numbers replace the parameters in every result
        from holocon.symbolic.substitute import with_parameters

        system = with_parameters(system, parameters)
    with stage("deriving"):
        # The canonical part is cached with the derivation: it costs about as much again.
        with_canonical = sections is None or any(name in CANONICAL_SECTIONS for name in sections)
        if unbounded and with_canonical:
            # the cache holds the bounded canonical part: only the derivation comes from it
            from holocon.symbolic.canonical import canonical

            derivation = cached_derive(
                system, mu, use_cache=use_cache, with_canonical=False, explicit=explicit, budgets=budgets, profile=profile,
            )
            with timed(profile, "canonical"):
                derivation = dataclasses.replace(derivation, canonical=canonical(derivation, seconds=None))
        else:
            derivation = cached_derive(
                system, mu, use_cache=use_cache, with_canonical=with_canonical, explicit=explicit, budgets=budgets,
                profile=profile,
            )
    with stage("rendering"), timed(profile, "rendering"):
        text = render(derivation, output_format, standalone, styled, sections)
    if profile is not None:
        click.echo(profile.table(name), err=True)
    return text


def render(derivation, output_format: str, standalone: bool, styled: bool, sections: tuple[str, ...] | None = None) -> str:
    """Render a derivation in the chosen format (text and latex: only `sections` when given)."""
    if output_format in ("json", "jsonl"):
        return render_json.render_derivation(derivation, lines=output_format == "jsonl")
    if output_format == "latex":
        from holocon.render import latex

        return latex.render_derivation(derivation, standalone=standalone, sections=sections)
    from holocon.render import text

    return text.render_derivation(derivation, styled=styled, sections=sections)
