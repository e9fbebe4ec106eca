"""Initial states of many runs at once (issue 25, point 5): consistent_initial_states gives each run exactly what
consistent_initial_state gives it (the same bits, the same warnings, the same error), and a sweep's rows say so."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import SYSTEMS_DIR

import holocon
from holocon.errors import HoloconError
from holocon.io.load import load_system
from holocon.numeric.initial import (
    MERGE_DISTANCE,
    TIDY_ULPS,
    TIDY_ZERO,
    _array_pow,
    _batch_function,
    _clusters,
    _elementwise,
    _Evaluator,
    _far_roundings,
    _stacked_lstsq,
    _tidy_candidates,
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


def test_only_power_and_array_calls_are_evaluated_one_state_at_a_time() -> None:
    assert _elementwise("def f(_a0, a, b):\n    return [a[0]*a[1] - 2.0/b[0], sin(a[0])]\n")
    assert not _elementwise("def f(_a0, a, b):\n    return [a[0]**1.5]\n")
    assert _Evaluator(_model("double-pendulum")[1], 0.0).arrays
    evaluator = _Evaluator(_model("helix")[1], 0.0)  # its Jacobian has a power: rewritten, on arrays
    assert evaluator.arrays and evaluator.functions["jacobian"] is not evaluator.model.jacobian
    assert _batch_function(lambda *_: None, "def f(_a0, a, b):\n    return [power(a[0], 3.0)]\n") is None


def test_array_powers_are_pythons_float_powers_to_the_bit() -> None:
    # numpy's power takes x*x, 1/x and sqrt for 2, -1 and 0.5, Python's float power C pow: about 1 in 1000
    # results differ in the last bit; _array_pow is C pow on every element, NaN where Python raises or is complex
    rng = np.random.default_rng(25)
    x = np.concatenate([rng.uniform(-3.0, 3.0, 20_000), np.exp(rng.uniform(-30.0, 30.0, 20_000)), [0.0, -0.0, 1.0]])
    for exponent in (2.0, 3.0, -1.0, 0.5, -2.0, 1.5, -0.5, 0.0):
        expected = []
        for value in x.tolist():
            try:
                power = value ** exponent
            except ZeroDivisionError:
                power = math.nan
            expected.append(power if isinstance(power, float) else math.nan)
        assert _array_pow(x, exponent).tobytes() == np.array(expected).tobytes(), exponent
    assert _array_pow(2.0, x[:3]).tobytes() == np.array([2.0 ** v for v in x[:3].tolist()]).tobytes()


POWERS = """
name: powers
coordinates: [x, y, z]
parameters:
  a: {value: 1.0}
  c: {value: 0.7}
potential: y + z
kinetic: (dot(x)**2 + dot(y)**2 + dot(z)**2)/2
constraints:
  - x**3 + y**2 = a
  - sqrt(y**2 + c) + z**3/c - c/x + (x**2 + c)**1.5/100 + sin(z/c)/10 = 1
initial:
  x: 0.5
"""


def test_batched_states_with_powers_roots_tangencies_and_failures_are_the_single_run_states() -> None:
    system = holocon.load_system_text(POWERS)
    model = build_numeric_model(system)
    sources = model.code.sources["constraints"] + model.code.sources["jacobian"]
    assert all(power in sources for power in ("**3.0", "**(-1.0)", "**(3.0/2.0)", "sqrt("))
    evaluator = _Evaluator(model, 0.0)
    assert evaluator.functions["constraints"] is not model.constraints  # rewritten, not one state at a time
    # two roots y = +-sqrt(1 - x**3) where x < 1, a tangency at x = 1 (y = 0: the single-run code's), no root beyond
    xs = [-0.9, 0.2, 0.77, 0.999, 1.0, 1.3]
    ps, values, overrides = [], [], []
    for c in (0.7, 1.9):
        numbers = parameter_values(system, {"c": c})
        for x, velocity in itertools.product(xs, ({}, {"dot(x)": 0.3})):
            ps.append(np.array([numbers[parameter.name] for parameter in system.parameters]))
            values.append(initial_values(system, numbers, {"x": x, **velocity}))
            overrides.append(["x", *velocity])
    singles = [_one(model, p, v, o) for p, v, o in zip(ps, values, overrides)]
    batched = consistent_initial_states(model, ps, values, overrides)
    assert [_same(a, b) for a, b in zip(singles, batched)] == [True] * len(singles)
    assert any(isinstance(state, HoloconError) for state in singles)
    assert any(not isinstance(state, HoloconError) and "several initial positions" in " ".join(state.warnings) for state in singles)
    assert sum(not isinstance(state, HoloconError) for state in singles) >= len(singles) // 2


def _candidates_formatting_all(value: float, scale: float) -> list[float]:
    """_tidy's candidates as first written: all 15 roundings formatted, then filtered."""
    candidates = [0.0] if abs(value) <= TIDY_ZERO * scale else []
    candidates += [float(f"{value:.{digits}g}") for digits in range(1, 16)]
    tried = []
    for candidate in candidates:
        if candidate == value:
            break
        if candidate and abs(candidate - value) > TIDY_ULPS * math.ulp(value):
            continue
        tried.append(candidate)
    return tried


def test_roundings_skipped_unformatted_are_those_the_ulp_test_skips() -> None:
    rng = np.random.default_rng(11)
    values = [*rng.uniform(-2.0, 2.0, 400).tolist(), *(np.exp(rng.uniform(-700.0, 700.0, 200)) * rng.choice([-1.0, 1.0], 200)).tolist()]
    for digits in range(1, 16):  # short decimals and values a few ulps from them, where the roundings are tried
        for value in rng.uniform(-3.0, 3.0, 25).tolist():
            near = float(f"{value:.{digits}g}")
            for _ in range(int(rng.integers(0, 40))):
                near = math.nextafter(near, math.inf if rng.random() < 0.5 else -math.inf)
            values.append(near)
    values += [10.0 ** k * sign for k in range(-300, 301, 23) for sign in (1.0, -1.0, 1.0 + 2e-16)] + [2.0 ** k for k in range(-1000, 1001, 37)]
    values += [0.0, -0.0, 1e-15, 5e-324, 1.7976931348623157e308, math.inf]
    far = _far_roundings(values)
    assert far.shape == (len(values), 12) and far.any() and not far.all()
    for scale in (1.0, 1e20):
        assert [_tidy_candidates(value, scale, skip) for value, skip in zip(values, far.tolist())] == [
            _candidates_formatting_all(value, scale) for value in values]
    assert any(_candidates_formatting_all(value, 1.0) for value in values)  # some roundings are tried at all


def _clusters_one_by_one(roots, scale):
    """_clusters as first written: each root joins every cluster it is near, in the order found."""
    clusters = []
    for index, root in enumerate(roots):
        near = [c for c in clusters if any(np.abs(root - roots[j]).max() <= MERGE_DISTANCE * scale for j in c)]
        clusters = [c for c in clusters if c not in near] + [sorted([index, *(j for c in near for j in c)])]
    return sorted(clusters)


def test_clusters_are_the_transitive_groups_of_near_roots() -> None:
    rng = np.random.default_rng(8)
    for trial in range(200):
        centres = rng.uniform(-1.0, 1.0, size=(int(rng.integers(1, 5)), 3))
        roots = [centres[int(rng.integers(len(centres)))] + rng.uniform(-1.2e-6, 1.2e-6, 3) * (trial % 3) for _ in range(int(rng.integers(1, 12)))]
        assert _clusters(roots, 1.0) == _clusters_one_by_one(roots, 1.0)
    chain = [np.array([0.9e-6 * k, 0.0]) for k in (0, 3, 1, 2)]  # near only through each other
    assert _clusters(chain, 1.0) == [[0, 1, 2, 3]] and _clusters([], 1.0) == []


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
