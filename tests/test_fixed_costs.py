"""The fixed costs of a process (issue 26): what `holocon --help` and a derive import, and the abbreviation's shared conversion."""

from __future__ import annotations

import subprocess
import sys

import click
import pytest
from holocon.cli.app import COMMANDS, SUMMARIES, main, summary_help

from holocon.io.load import load_system
from holocon.symbolic.abbreviate import _fraction, abbreviate, derivation_results, rewriting, shared_fractions
from holocon.symbolic.derive import derive

HEAVY = ("sympy", "numpy", "scipy", "matplotlib", "dask", "rich", "pandas")
NUMERIC_STACK = HEAVY[1:]


def _modules_after(code: str) -> set[str]:
    """The top-level packages loaded by a fresh interpreter after running `code` (its prints go to stderr)."""
    script = f"import sys\n{code}\nprint(' '.join(sorted({{name.split('.')[0] for name in sys.modules}})))"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=300)
    return set(done.stdout.split())


def test_help_lists_every_command_without_importing_sympy() -> None:
    code = (
        "from click.testing import CliRunner\nfrom holocon.cli.app import main\n"
        "result = CliRunner().invoke(main, ['--help'])\nassert result.exit_code == 0, result.output\n"
        "assert 'derive' in result.output and 'sweep' in result.output, result.output\n"
    )
    loaded = _modules_after(code)
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_a_derive_process_loads_no_numeric_stack() -> None:
    code = (
        "from click.testing import CliRunner\nfrom holocon.cli.app import main\n"
        "result = CliRunner().invoke(main, ['derive', 'pendulum', '-f', 'json', '--no-cache'])\n"
        "assert result.exit_code == 0, result.output\n"
    )
    loaded = _modules_after(code)
    assert "sympy" in loaded
    assert not loaded & set(NUMERIC_STACK), loaded & set(NUMERIC_STACK)


def test_summaries_are_the_commands_own_first_paragraphs() -> None:
    context = click.Context(main)
    assert set(SUMMARIES) == set(COMMANDS)
    for name in COMMANDS:
        command = main.get_command(context, name)
        assert command is not None and not command.hidden
        for limit in (20, 45, 70, 200):
            assert summary_help(name, limit) == command.get_short_help_str(limit), name


@pytest.mark.parametrize("width", [50, 80, 120])
def test_help_listing_is_clicks_own(width: int) -> None:
    context = click.Context(main, terminal_width=width)
    ours, clicks = click.HelpFormatter(width=width), click.HelpFormatter(width=width)
    main.format_commands(context, ours)
    click.Group.format_commands(main, context, clicks)  # imports every command, as before
    assert ours.getvalue() == clicks.getvalue()


@pytest.fixture(scope="module")
def circling_pivot():
    system = load_system("systems/circling-pivot.yaml")
    derivation = derive(system)
    named = derivation_results(
        derivation.accelerations, derivation.multipliers, derivation.constraint_forces,
        derivation.mu_zero.accelerations, derivation.mu_zero.multipliers, system,
    )
    return system, named


def test_shared_conversion_gives_each_results_own_fraction(circling_pivot) -> None:
    system, named = circling_pivot
    rules = rewriting(system)
    assert rules is not None and len(rules.substitutions) == 2
    shared = shared_fractions(list(named.values()), rules)
    assert shared is not None and set(shared) == set(named.values())
    for value, fractions in shared.items():
        for substitution, fraction in zip(rules.substitutions, fractions):
            alone = _fraction(value.xreplace(dict(substitution)))
            assert fraction is not None and alone is not None
            assert fraction.field.symbols == alone.field.symbols
            assert fraction.numer == alone.numer.set_ring(fraction.numer.ring)
            assert fraction.denom == alone.denom.set_ring(fraction.denom.ring)


def test_abbreviations_from_the_shared_conversion_are_the_same(circling_pivot) -> None:
    system, named = circling_pivot
    rules = rewriting(system)
    shared = shared_fractions(list(named.values()), rules)
    shorter = 0
    for value in named.values():
        alone, together = abbreviate(value, rules), abbreviate(value, rules, shared[value])
        assert alone == together
        shorter += together is not None
    assert shorter == len(named)  # every result of the circling pivot is shorter in the rotating frame
