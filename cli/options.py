"""Options shared by commands, each defined once, and bundles of them that reach a command as one record.

A bundle (like sqlite-utils' option decorators) adds its options to a command and hands the command one value
built from them: `@integration_options` gives `integration: Integration` instead of t_end, samples, rtol and atol.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import click
from holocon.cli.app import (
    cache_option,
    debug_option,
    jobs_option,
    limited,
    output_option,
    quiet_option,
    split_assignment,
    timeout_option,
    usage_exit,
)
from holocon.cli.flags import for_command_line

from holocon.budget import SIMPLIFY_SECONDS, SOLVE_SECONDS, Budgets
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END
from holocon.errors import UsageError
from holocon.limits import MAX_SAMPLES, check_samples
from holocon.settings import Integration

F = TypeVar("F", bound=Callable[..., Any])

_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


# ------------------------------------------------------------------------------------------- bundles


def _option_names(options: Sequence[Callable[[F], F]]) -> list[str]:
    """The parameter names the option decorators define (applied to a stand-in function)."""

    def probe() -> None: ...

    for option in options:
        option(probe)
    return [parameter.name for parameter in getattr(probe, "__click_params__", ()) if parameter.name]


def bundle(parameter: str, build: Callable[..., Any], *options: Callable[[F], F]) -> Callable[[F], F]:
    """A decorator adding `options` (listed in this order) whose values reach the command as `parameter=build(...)`."""
    names = _option_names(options)

    def decorate(function: F) -> F:
        @functools.wraps(function)
        def command(*args: Any, **kwargs: Any) -> Any:
            values = {name: kwargs.pop(name) for name in names}
            try:
                record = build(**values)
            except UsageError as error:
                usage_exit(for_command_line(error))
            return function(*args, **kwargs, **{parameter: record})

        command.__click_params__ = list(getattr(function, "__click_params__", []))  # type: ignore[attr-defined]
        for option in reversed(options):  # click lists options in the reverse order of their decorators
            option(command)
        return command  # type: ignore[return-value]

    return decorate


# ------------------------------------------------------------------------------------------- values


def parse_numbers(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> dict[str, float | str]:
    """NAME=VALUE pairs; VALUE a number or a constant expression such as pi/6 (whitelist parser, no eval), or either
    with a unit (80cm, 'dot(x)=2 m/s', 30deg).

    A value with a unit stays text: only the loaded system says what unit its name is in (`in_units` converts it).
    """
    from holocon.io.units import split_value  # no sympy: the unit is read when it is converted

    result: dict[str, float | str] = {}
    for item in values:
        name, text = split_assignment(item, parameter, "NAME=VALUE (for example g=9.81 or 'dot(theta)=1')")
        if _DECIMAL.fullmatch(text):
            number = float(text)
        else:
            try:
                number = _constant_expression(name, text, parameter)
            except click.BadParameter:
                number_text, unit_text = split_value(text)
                if not (number_text and unit_text):
                    raise
                result[name] = text  # a number and a unit (sqrt(2) and 2*pi are numbers, read above)
                continue
        if not math.isfinite(number):
            raise click.BadParameter(f"{name}: '{text}' is not a finite number", param=parameter)
        result[name] = number
    return result


def parse_mus(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> tuple[float | str, ...]:
    """--mu values: numbers, or numbers with a unit of 1/time (0.1/min) kept as text until the system gives [t].

    What float() reads stays a float, nan and inf included: the command refuses those as it always did.
    """
    mus: list[float | str] = []
    for value in values:
        try:
            mus.append(float(value))
        except ValueError:
            mus.append(parse_numbers(context, parameter, [f"mu={value}"])["mu"])
    return tuple(mus)


def in_units(values: Mapping[str, float | str], units: Mapping[str, str], option: str) -> dict[str, float]:
    """The values of `option` as numbers in the system's units: a text with a unit converted, a number kept as given.

    A unit of another dimension, or a unit for a name the system gives none, is a UsageError naming the option.
    """
    from holocon.errors import ExpressionError
    from holocon.io.units import value_in_unit

    result: dict[str, float] = {}
    for name, value in values.items():
        if isinstance(value, str):
            try:
                value = value_in_unit(value, units.get(name, ""), name)
            except ExpressionError as error:
                raise UsageError(f"{option} {error.message}", error.hint) from None
            if not math.isfinite(value):
                raise UsageError(f"{option} {name}: '{values[name]}' is not a finite number")
        result[name] = value
    return result


def mus_in_units(mus: Sequence[float | str], units: Mapping[str, str]) -> tuple[float, ...]:
    """--mu values as numbers in 1/[t] of the system (0.1/min with t in s: 0.1/60)."""
    return tuple(in_units({"mu": mu}, units, "--mu")["mu"] for mu in mus)


def values_in_units(values: Values, system: Any, initial_option: str = "--initial") -> Values:
    """--set and --initial of a loaded system (a System or its cached SystemInfo) as numbers in its units.

    Names the system does not have are refused first (their message names the closest name), so that a value
    with a unit for a misspelt name is not reported as a unit problem.
    """
    if not any(isinstance(value, str) for value in (*values.parameters.values(), *values.initial.values())):
        return values
    from holocon.numeric.initial import check_names

    try:
        check_names(system, values.parameters, {} if initial_option == "--about" else values.initial)
    except UsageError as error:
        raise for_command_line(error) from None
    units = system.units
    return Values(in_units(values.parameters, units, "--set"), in_units(values.initial, units, initial_option))


def _constant_expression(name: str, text: str, parameter: click.Parameter) -> float:
    """A constant expression such as pi/6, through the whitelist parser (which needs sympy: plain numbers do not)."""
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


def parse_specs(context: click.Context, parameter: click.Parameter, values: Sequence[str]) -> dict[str, str]:
    """NAME=VALUES pairs (VALUES: START:STOP:COUNT, V1,V2,... or one value), checked later against the system."""
    result: dict[str, str] = {}
    for item in values:
        name, text = split_assignment(item, parameter, "NAME=VALUES (for example g=9.7,9.81 or theta=0:1.5:31)")
        result[name] = text
    return result


@dataclass(frozen=True)
class Values:
    """The --set and --initial values of a command line: numbers (solve) or value specs (sweep), by name."""

    parameters: Mapping[str, Any]
    initial: Mapping[str, Any]


def set_option(parse: Callable[..., Mapping[str, Any]]) -> Callable[[F], F]:
    """--set NAME=VALUE (repeatable), its values read by `parse`."""
    return click.option("--set", "parameters", multiple=True, callback=parse, metavar="NAME=VALUE",
                        help="Set a parameter, e.g. g=9.81 (repeatable).")


def initial_option(parse: Callable[..., Mapping[str, Any]]) -> Callable[[F], F]:
    """--initial NAME=VALUE (repeatable), its values read by `parse`."""
    return click.option("--initial", "initial", multiple=True, callback=parse, metavar="NAME=VALUE",
                        help="Initial value of a coordinate or velocity, e.g. theta=0.2 or 'dot(theta)=1' (repeatable).")


def values_options(parse: Callable[..., Mapping[str, Any]]) -> Callable[[F], F]:
    """--set and --initial, reaching the command as `values: Values`."""
    return bundle("values", Values, set_option(parse), initial_option(parse))


# ------------------------------------------------------------------------------------------- integration

t_end_option = click.option(
    "--t-end", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_T_END, show_default=True, help="End time.",
)
samples_option = click.option(
    "--samples", type=int, default=DEFAULT_SAMPLES, show_default=True, callback=lambda c, p, v: limited(p, v, check_samples),
    help=f"Evenly spaced samples of each solution, both ends included (2 to {MAX_SAMPLES:,}).",
)
rtol_option = click.option(
    "--rtol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_RTOL, show_default=True,
    help="Relative tolerance of the integrator.",
)
atol_option = click.option(
    "--atol", type=click.FloatRange(min=0, min_open=True), default=DEFAULT_ATOL, show_default=True,
    help="Absolute tolerance of the integrator.",
)
INTEGRATION_OPTIONS = (t_end_option, samples_option, rtol_option, atol_option)



def integration_options(function: F) -> F:
    """--t-end, --samples, --rtol and --atol, reaching the command as `integration: Integration`."""
    return bundle("integration", Integration, *INTEGRATION_OPTIONS)(function)


# ------------------------------------------------------------------------------------------- a batch of files


@dataclass(frozen=True)
class Batch:
    """How a command runs over its files: where the output goes, the workers, quiet, the cache, the time budget, --debug."""

    output: Path | None
    jobs: int
    quiet: bool
    use_cache: bool
    timeout: float
    debug: bool


def batch_options(function: F) -> F:
    """-o, -j, -q, --cache/--no-cache, --timeout and --debug, reaching the command as `batch: Batch`."""
    return bundle("batch", Batch, output_option, jobs_option, quiet_option, cache_option, timeout_option, debug_option)(function)


# ------------------------------------------------------------------------------------------- budgets of derive's exact steps

def _finite(context: click.Context, parameter: click.Parameter, value: float) -> float:
    """The value, unless it is not finite (FloatRange lets nan through)."""
    if not math.isfinite(value):
        raise click.BadParameter(f"{value!r} is not a finite number of seconds", param=parameter)
    return value


solve_budget_option = click.option(
    "--solve-budget", type=click.FloatRange(min=0, min_open=True), default=SOLVE_SECONDS, show_default=True, metavar="SECONDS",
    callback=_finite,
    help="CPU seconds for the exact solve of the accelerations and multipliers; past it the derivation gives the"
    " mass-matrix form, with a note (--explicit: no budget).",
)
simplify_budget_option = click.option(
    "--simplify-budget", type=click.FloatRange(min=0, min_open=True), default=SIMPLIFY_SECONDS, show_default=True,
    metavar="SECONDS", callback=_finite, help="CPU seconds for simplifying the derived results, all together; past it the rest are kept as solved.",
)


def budget_options(function: F) -> F:
    """--solve-budget and --simplify-budget, reaching the command as `budgets: Budgets`."""
    return bundle(
        "budgets", lambda solve_budget, simplify_budget: Budgets(solve_budget, simplify_budget),
        solve_budget_option, simplify_budget_option,
    )(function)
