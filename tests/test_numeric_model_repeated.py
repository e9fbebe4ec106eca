"""Repeated entries of a large model's dynamics, evaluated as one template over gathered arrays (holocon.numeric.model)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy
from helpers import assert_evaluator_is_the_generated_code

from holocon.io.load import load_system_text
from holocon.numeric.integrate import parameter_values, solve
from holocon.numeric.model import (
    REPEATED_MIN_ENTRIES,
    REPEATED_PREFIX,
    NumericCode,
    build_numeric_model,
    model_from_code,
    repeated_groups,
)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from chain import chain_yaml

LINKS = 33  # the shortest chain whose rod biases (one per link after the first) reach REPEATED_MIN_ENTRIES


@pytest.fixture(scope="module")
def chain() -> tuple:
    """The 33-chain's system, generated model and parameter vector: generated once for the module (3-6 s, the only
    costly step here; a shorter chain would not reach the group size that makes a template worth it)."""
    system = load_system_text(chain_yaml(LINKS), f"chain-{LINKS}.yaml")
    model = build_numeric_model(system)
    values = parameter_values(system, None)
    return system, model, np.array([values[parameter.name] for parameter in system.parameters], dtype=float)


def test_entries_of_one_formula_form_a_group_whatever_their_symbols_are_called() -> None:
    """The template does not depend on the leaves' names (x10 sorts before x9); substituting a member's leaves gives it back."""
    x = sympy.symbols("x1:13", real=True)
    k = sympy.symbols("k1:13", positive=True)
    t = sympy.Symbol("t")
    entries = [k[i] * (x[i + 1] - x[i]) ** 2 + sympy.sin(t) * x[i] for i in range(11)]
    entries += [x[0] * x[1] * x[2], sympy.Integer(3)]  # a lone product and a constant are no group
    leaves = [*x, *k]
    groups = repeated_groups(entries, leaves, minimum=4)
    assert len(groups) == 1
    template, members, columns = groups[0]
    assert members == list(range(11)) and len(columns) == 3
    placeholders = sympy.symbols(f"L0:{len(columns)}", real=True)
    for position, member in enumerate(members):
        back = template.xreplace({placeholders[j]: leaves[columns[j][position]] for j in range(len(columns))})
        assert sympy.expand(back - entries[member]) == 0
    assert repeated_groups(entries, leaves, minimum=12) == []


def test_a_long_chains_biases_come_from_one_template_with_the_generated_codes_numbers(chain: tuple) -> None:
    """Rods 2..33 share one bias formula; the evaluator gives the full generated dynamics' numbers, also read back from JSON."""
    system, model, p = chain
    code = model.code
    assert code.linear is not None and LINKS - 1 == REPEATED_MIN_ENTRIES
    assert [len(group.positions) for group in code.repeated] == [LINKS - 1]
    assert len(code.repeated[0].leaves) == 4  # dot(x_k), dot(x_k-1), dot(y_k), dot(y_k-1)
    assert_evaluator_is_the_generated_code(system, model, p, seed=5, points=3)


def test_a_solve_with_templates_agrees_with_the_plain_generated_code(chain: tuple) -> None:
    """The same chain solved through the full generated dynamics (no linear part, no templates): the same motion."""
    system, model, _ = chain
    code = model.code
    sources = {name: text for name, text in code.sources.items() if name not in ("linear", "nonlinear") and not name.startswith(REPEATED_PREFIX)}
    plain = model_from_code(dataclasses.replace(code, sources=sources, linear=None, repeated=()), system)
    fast = solve(system, model=model, method="numeric", t_end=1.0, samples=6)
    slow = solve(system, model=plain, method="numeric", t_end=1.0, samples=6)
    assert fast.diagnostics["max_constraint_residual"] <= 1e-8
    for name, values in slow.samples.items():
        assert np.allclose(fast.samples[name], values, rtol=1e-9, atol=1e-9), name


@pytest.mark.parametrize("change", ["leaf out of range", "member twice", "over the linear part", "template missing", "extra template"])
def test_a_stored_group_is_checked_before_it_is_used(chain: tuple, change: str) -> None:
    """Indices out of range, overlapping entries or templates without their group (or the reverse) are refused on reading."""
    _, model, _ = chain
    data = json.loads(model.code.to_json())
    group = data["repeated"][0]
    if change == "leaf out of range":
        group["leaves"][0][0] = 10**6
    elif change == "member twice":
        group["positions"][1] = group["positions"][0]
    elif change == "over the linear part":
        group["positions"][0] = data["linear"]["positions"][0]
    elif change == "template missing":
        del data["sources"][f"{REPEATED_PREFIX}0"]
    else:
        data["sources"][f"{REPEATED_PREFIX}1"] = data["sources"][f"{REPEATED_PREFIX}0"]
    with pytest.raises(ValueError):
        NumericCode.from_json(json.dumps(data))


def test_an_entrys_constant_added_after_its_terms_gives_the_numbers_of_the_constant_as_a_last_term(chain: tuple) -> None:
    """The affine entries equal a bincount with each constant as a last term times 1 (the previous form) bit for bit."""
    _, model, p = chain
    split = model.code.linear
    rng = np.random.default_rng(3)
    for mu in (0.0, 0.4):
        parameters = (p * rng.uniform(0.5, 1.5, p.shape)).tolist()
        coefficients = np.asarray(model.linear(mu, parameters)[:-1], dtype=float)  # the terms' factors, then the constants
        count = len(split.positions)
        rows = np.concatenate([np.array(split.rows, dtype=np.intp), np.arange(count)])
        evaluate = model.evaluator(mu, parameters)
        for t, y in zip(rng.uniform(0, 5, 3), rng.standard_normal((3, 2 * model.n))):
            leaves = np.concatenate([y[list(split.columns)], np.ones(count)])
            expected = np.bincount(rows, coefficients * leaves, minlength=count)
            assert np.array_equal(evaluate(float(t), y)[list(split.positions)], expected)


def test_a_right_hand_side_written_into_a_row_is_the_returned_one(chain: tuple) -> None:
    """The linear solve's qdd written into a given array (a stepper's row) equals the one it returns otherwise, exactly."""
    _, model, p = chain
    rng = np.random.default_rng(4)
    evaluate = model.evaluator(0.2, p.tolist())
    for y in rng.standard_normal((3, 2 * model.n)):
        values = evaluate(0.3, y)
        qdd, multipliers = model._solver.solve(values)
        row = np.full(2 * model.n, np.nan)
        written, again = model._solver.solve(values, row[model.n :])
        assert written.base is row and np.array_equal(row[model.n :], qdd) and np.array_equal(again, multipliers)
        assert np.isnan(row[: model.n]).all()
