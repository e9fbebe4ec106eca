"""Initial states of many runs at once (issue 25, point 5): consistent_initial_states gives each run exactly what
consistent_initial_state gives it (the same bits, the same warnings, the same error), and a sweep's rows say so."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import SYSTEMS_DIR

import holocon
from holocon.errors import HoloconError
from holocon.io.load import load_system
from holocon.numeric.initial import (
    _elementwise,
    _Evaluator,
    _stacked_lstsq,
    consistent_initial_state,
    consistent_initial_states,
    initial_values,
    parameter_values,
)
from holocon.numeric.model import build_numeric_model


def _model(name: str):
    system = load_system(SYSTEMS_DIR / f"{name}.yaml")
    return system, build_numeric_model(system)


def _one(model, p, values, overrides):
    try:
        return consistent_initial_state(model, p, values, overrides)
    except HoloconError as error:
        return error


def _same(single, batched) -> bool:
    if isinstance(single, HoloconError) or isinstance(batched, HoloconError):
        return type(single) is type(batched) and (single.message, single.hint) == (batched.message, batched.hint)
    return (single.q.tobytes(), single.qd.tobytes(), single.warnings) == (batched.q.tobytes(), batched.qd.tobytes(), batched.warnings)


# runs that succeed with a root choice, runs that fail (a diagnosis), tangencies (x = +-l: the single-run path),
# a second parameter row, velocities given, and a model whose Jacobian has `**` (evaluated one state at a time)
CASES = {
    "double-pendulum": ({"x1": (0.3, 0.9), "x2": (0.5, 1.2)}, ({}, {"l2": 0.7})),  # x1 = 0.3, x2 = 1.2 fails at l2 = 0.7
    "pendulum": ({"x": (-1.2, -1.0, 0.2, 1.0), "dot(y)": (0.0, 0.5)}, ({},)),
    "helix": ({"z": (-1.0, 0.4)}, ({},)),
    "atwood": ({"y2": (-1.0, 0.5)}, ({}, {"m1": 2.0})),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_batched_states_are_the_single_run_states_to_the_bit(name: str) -> None:
    system, model = _model(name)
    grid, parameter_sets = CASES[name]
    names = list(grid)
    ps, values, overrides = [], [], []
    for parameters in parameter_sets:
        numbers = parameter_values(system, parameters)
        for point in itertools.product(*grid.values()):
            ps.append(np.array([numbers[parameter.name] for parameter in system.parameters]))
            values.append(initial_values(system, numbers, dict(zip(names, point))))
            overrides.append(names)
    singles = [_one(model, p, v, o) for p, v, o in zip(ps, values, overrides)]
    batched = consistent_initial_states(model, ps, values, overrides)
    assert [_same(a, b) for a, b in zip(singles, batched)] == [True] * len(singles)
    if name in ("double-pendulum", "pendulum"):  # the grid covers both outcomes
        assert any(isinstance(state, HoloconError) for state in singles)
        assert any(not isinstance(state, HoloconError) and state.warnings for state in singles)


def test_code_with_powers_is_evaluated_one_state_at_a_time() -> None:
    assert _elementwise("def f(_a0, a, b):\n    return [a[0]*a[1] - 2.0/b[0], sin(a[0])]\n")
    assert not _elementwise("def f(_a0, a, b):\n    return [a[0]**1.5]\n")
    assert not _elementwise("def f(_a0, a, b):\n    return [power(a[0], 3.0)]\n")
    assert _Evaluator(_model("double-pendulum")[1], 0.0).arrays
    assert not _Evaluator(_model("helix")[1], 0.0).arrays  # its Jacobian has a power


def test_stacked_least_squares_is_numpys_lstsq_block_by_block() -> None:
    rng = np.random.default_rng(4)
    blocks = rng.normal(size=(50, 2, 3))
    blocks[7] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]]  # rank 1: the minimum-norm answer
    right = rng.normal(size=(50, 2))
    solution, failed = _stacked_lstsq(blocks, right)
    expected = np.array([np.linalg.lstsq(block, b, rcond=None)[0] for block, b in zip(blocks, right)])
    assert solution.tobytes() == expected.tobytes() and not failed.any()


def test_a_sweeps_rows_carry_each_runs_own_initial_state_and_message() -> None:
    system, model = _model("pendulum")
    xs = [-1.2, -0.6, 0.0, 1.0, 1.1]
    result = holocon.sweep(system, initial={"x": xs}, t_end=0.5, samples=2, trajectories=True, batch_size=3)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    start = result.trajectories.sel(t=0.0)
    for run, x in enumerate(xs):
        state = _one(model, p, initial_values(system, numbers, {"x": x}), ["x"])
        row = result.runs.loc[run]
        if isinstance(state, HoloconError):
            assert (row["status"], row["message"]) == ("failed", f"the initial state failed: {state.message}")
        else:
            assert row["status"] == "ok" and row["message"] == "; ".join(state.warnings)
            assert float(start["y"][run]) == state.q[1]  # the first sample is the consistent state itself
    assert list(result.runs["status"]) == ["failed", "ok", "ok", "ok", "failed"]


def test_only_a_grid_over_mu_remembers_states_past_its_batch() -> None:
    from holocon.analysis.sweep import Settings, compute_batch, make_plan, prepare

    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    prepared = prepare(system)
    settings = Settings(t_end=0.1, samples=2)
    values = make_plan(system, initial={"x": "0.1:0.5:4"}, settings=settings)  # every key new: nothing to remember
    rows = compute_batch(prepared, values, values.runs(), False)
    assert rows.columns["status"] == ["ok"] * 4 and prepared.initial_states == {}
    over_mu = make_plan(system, mu="0,0.1", initial={"x": "0.1:0.5:4"}, settings=settings)  # mu repeats each state
    first, second = over_mu.runs()[:4], over_mu.runs()[4:]
    compute_batch(prepared, over_mu, first, False)
    assert len(prepared.initial_states) == 4
    again = compute_batch(prepared, over_mu, second, False)
    assert again.columns["initial.x"] == rows.columns["initial.x"] and len(prepared.initial_states) == 4
