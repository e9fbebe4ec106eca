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
    FAR_DIGITS,
    MERGE_DISTANCE,
    TIDY_ULPS,
    TIDY_ZERO,
    _array_pow,
    _batch_function,
    _batch_merged,
    _clusters,
    _elementwise,
    _Evaluator,
    _far_roundings,
    _merged,
    _stacked_lstsq,
    _tidy_candidate_pairs,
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


def _against_singles(system, model, runs) -> tuple[list, list, list, list]:
    """Runs (parameter values, given values), each alone and all in one batch: asserts the same bits.

    Returns the batch's parameter rows, values and overrides, and the single runs' states or errors.
    """
    ps, values, overrides = [], [], []
    for parameters, given in runs:
        numbers = parameter_values(system, parameters)
        ps.append(np.array([numbers[parameter.name] for parameter in system.parameters]))
        values.append(initial_values(system, numbers, given))
        overrides.append(list(given))
    singles = [_one(model, p, v, o) for p, v, o in zip(ps, values, overrides)]
    batched = consistent_initial_states(model, ps, values, overrides)
    assert [_same(a, b) for a, b in zip(singles, batched)] == [True] * len(singles)
    return ps, values, overrides, singles


# runs that succeed with a root choice, runs that fail (a diagnosis), tangencies (x = +-l: the single-run path),
# a second parameter row, velocities given, and a model whose Jacobian has `**` (evaluated one state at a time)
CASES = {
    "double-pendulum": ({"x1": (0.3, 0.9), "x2": (0.5, 1.2)}, ({}, {"l2": 0.7})),  # x1 = 0.3, x2 = 1.2 fails at l2 = 0.7
    # velocities given, the solved ones not 0: a stack of solves and roundings
    "double-pendulum-moving": ({"x1": (-0.4, 0.2), "x2": (0.1,), "dot(x1)": (0.7, -0.2), "dot(x2)": (1.1,)}, ({},)),
    "pendulum": ({"x": (-1.2, -1.0, 0.2, 1.0), "dot(y)": (0.0, 0.5)}, ({},)),
    "helix": ({"z": (-1.0, 0.4)}, ({},)),
    "atwood": ({"y2": (-1.0, 0.5)}, ({}, {"m1": 2.0})),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_batched_states_are_the_single_run_states_to_the_bit(name: str) -> None:
    system, model = _model(name.removesuffix("-moving"))
    grid, parameter_sets = CASES[name]
    runs = [(parameters, dict(zip(grid, point))) for parameters in parameter_sets for point in itertools.product(*grid.values())]
    singles = _against_singles(system, model, runs)[3]
    if name in ("double-pendulum", "pendulum"):  # the grid covers both outcomes
        assert any(isinstance(state, HoloconError) for state in singles)
        assert any(not isinstance(state, HoloconError) and state.warnings for state in singles)
    if name.endswith("-moving"):  # the solved velocities are not 0
        assert all(not isinstance(state, HoloconError) and np.count_nonzero(state.qd) == 4 for state in singles)


SPHERE = """
name: sphere-held
coordinates: [x, y, z]
parameters:
  l: {value: 1.0}
potential: 9.81*y
kinetic: (dot(x)**2 + dot(y)**2 + dot(z)**2)/2
constraints:
  - x**2 + y**2 + z**2 = l**2
initial:
  x: 0.5
"""


def test_batched_positions_name_the_coordinates_held_at_zero_and_ties_as_the_single_run() -> None:
    # x alone given: y is solved (two roots), z held at 0, in the constraint: the warning names it; with a
    # potential that does not tell the roots apart, a tie
    system = holocon.load_system_text(SPHERE)
    model = build_numeric_model(system)
    velocities = ({}, {"dot(x)": -1.5}, {"dot(x)": -1.5, "dot(y)": 0.25})
    runs = [({"l": l}, {"x": x, **velocity}) for l, x, velocity in itertools.product((1.0, 2.0), (-0.8, 0.0, 0.35, 0.999), velocities)]
    ps, values, overrides, singles = _against_singles(system, model, runs)
    solved = [state for state in singles if not isinstance(state, HoloconError)]
    assert all("with z = 0 (not given)" in state.warnings[0] and "a tie" not in state.warnings[0] for state in solved)
    # dot(x) and dot(y) both given fix dot(y) too (dot(z) has no slope at z = 0): refused, projected or consistent
    assert len(solved) == 2 * len(singles) // 3 and any(state.qd[1] != 0 for state in solved)
    flat = holocon.load_system_text(SPHERE.replace("potential: 9.81*y", "potential: 0"))
    model = build_numeric_model(flat)
    tie = consistent_initial_states(model, ps[:2], values[:2], overrides[:2])
    assert [_same(_one(model, p, v, o), state) for p, v, o, state in zip(ps[:2], values[:2], overrides[:2], tie)] == [True, True]
    assert "a tie" in tie[0].warnings[0]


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
    runs = [({"c": c}, {"x": x, **velocity}) for c in (0.7, 1.9) for x, velocity in itertools.product(xs, ({}, {"dot(x)": 0.3}))]
    singles = _against_singles(system, model, runs)[3]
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
    assert far.shape == (len(values), FAR_DIGITS) and far.any() and not far.all()
    assert far[:, FAR_DIGITS - 1].any()  # the last digits looked at do rule roundings out
    for scale in (1.0, 1e20):
        expected = [_candidates_formatting_all(value, scale) for value in values]
        assert [_tidy_candidates(value, scale, skip) for value, skip in zip(values, far.tolist())] == expected
        # the batch's pairs: every value's roundings, in order, the same floats to the bit
        owner, rounded = _tidy_candidate_pairs(values, [scale] * len(values))
        pairs = [(k, candidate.hex()) for k, candidate in zip(owner.tolist(), rounded.tolist())]
        assert pairs == [(k, candidate.hex()) for k, listed in enumerate(expected) for candidate in listed]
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


def test_merged_roots_of_many_runs_are_each_runs_merged_roots() -> None:
    # clusters of 1 to 12 members (np.mean over more than 8), roots a whole cluster apart, runs of 1 to 14 roots
    system, model = _model("double-pendulum")
    evaluator = _Evaluator(model, 0.0)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    rng = np.random.default_rng(12)
    runs, guesses = [], []
    for _ in range(60):
        guess = np.array([rng.uniform(-0.4, 0.4), 0.0, rng.uniform(-0.4, 0.4), 0.0]) * rng.choice([1.0, 5.0])
        centres = guess + rng.uniform(-1.0, 1.0, size=(int(rng.integers(1, 4)), 4))
        roots = [centres[int(rng.integers(len(centres)))] + rng.uniform(-1.5e-6, 1.5e-6, 4) * rng.choice([0.0, 1.0])
                 for _ in range(int(rng.integers(1, 15)))]
        runs.append(roots)
        guesses.append(guess)
    slots = np.repeat(np.arange(len(runs)), [len(roots) for roots in runs])
    merged = _batch_merged(evaluator, np.concatenate(runs), slots, np.tile(p, (len(runs), 1)), np.array(guesses))
    for slot, (roots, guess) in enumerate(zip(runs, guesses)):
        expected = _merged(model, 0.0, roots, p, max(1.0, float(np.abs(guess).max())))
        assert [root.tobytes() for root in merged[slot]] == [root.tobytes() for root in expected]
    assert any(len(merged[slot]) < len(runs[slot]) for slot in merged)  # some clusters did merge


def test_stacked_products_are_each_blocks_product_to_the_bit() -> None:
    # the batched velocities' J qd and its solve: one matmul and one solve call for the stack, the same numbers
    rng = np.random.default_rng(3)
    for m, k in [(1, 1), (1, 3), (2, 2), (3, 7), (5, 40), (40, 160)]:
        blocks, vectors = rng.normal(size=(30, m, k)), rng.normal(size=(30, k))
        vectors[rng.random(vectors.shape) < 0.4] = 0.0
        vectors[rng.random(vectors.shape) < 0.2] = -0.0
        expected = np.array([block @ vector for block, vector in zip(blocks, vectors)])
        assert (blocks @ vectors[:, :, None])[:, :, 0].tobytes() == expected.tobytes()
    squares, right = rng.normal(size=(30, 4, 4)), rng.normal(size=(30, 4))
    from numpy.linalg import _umath_linalg

    stacked = _umath_linalg.solve1(squares, right, signature="dd->d")
    assert stacked.tobytes() == np.array([np.linalg.solve(a, b) for a, b in zip(squares, right)]).tobytes()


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
