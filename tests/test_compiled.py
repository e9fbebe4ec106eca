"""The compiled engine (numba): agreement with the DOP853 engine, batch independence, projection, failures per run."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled engine needs numba (pip install '.[fast]'); .ci/run installs it")
# the integrator compiles once per process (a few s of CPU), then about 1 s per system: xdist_group keeps every
# compiling test on one worker under the README's `--dist loadgroup`
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("numba")]

from conftest import SYSTEM_FILES, SYSTEM_IDS, SYSTEMS_DIR
from helpers import file_state_batch

from holocon.analysis.sweep import Engine, Settings, execute, make_plan, prepare
from holocon.errors import UsageError
from holocon.io.load import load_system
from holocon.numeric.compiled import _integrator, _no_pattern, _plan_arrays, compile_model, integrate_batch_compiled
from holocon.numeric.ensemble import BatchInput, integrate_batch
from holocon.settings import SweepSettings

TIMES = np.linspace(0.0, 2.0, 21)
# shipped systems with motion: Cartesian (diagonal M) with one and two constraints, a rolling disk, and a
# linkage whose M is full (the mass-matrix form with its dense solve)
SYSTEMS = ("pendulum", "double-pendulum", "disk", "four-bar")


@pytest.fixture(scope="module", params=SYSTEMS)
def prepared(request):
    system = load_system(SYSTEMS_DIR / f"{request.param}.yaml")
    return prepare(system, use_cache=False, numeric="compiled")


MUS = [0.0, 0.05, 0.1, 0.2, 0.35, 0.5]


def _part(batch: BatchInput, runs: slice) -> BatchInput:
    return BatchInput(batch.mu[runs], np.ascontiguousarray(batch.p[:, runs]), np.ascontiguousarray(batch.q0[:, runs]),
                      np.ascontiguousarray(batch.qd0[:, runs]))


def test_agrees_with_the_dop853_engine(prepared):
    batch = file_state_batch(prepared, MUS)
    reference = integrate_batch(prepared.model, batch, TIMES, constraints=prepared.constraints)
    result = integrate_batch_compiled(prepared.compiled, batch, TIMES)
    assert result.messages == reference.messages == ("",) * len(MUS)
    assert np.ptp(result.q[-1], axis=1).max() > 1e-3  # the runs move, and differently
    # the same accepted steps, dense-output stages and projections: the same method, operation for operation
    for name in ("steps", "evaluations", "projections", "reached"):
        assert getattr(result, name).tolist() == getattr(reference, name).tolist(), name
    for ours, theirs in ((result.q, reference.q), (result.qd, reference.qd), (result.multipliers, reference.multipliers)):
        # only the constraint functions' rounding differs (generated code against sympy's lambdify): measured <= 3e-15
        assert np.all(np.abs(ours - theirs) <= 1e-12 * np.maximum(1.0, np.abs(theirs)))
    assert (result.reached == len(TIMES)).all()
    assert prepared.compiled.compile_seconds > 0


def test_output_is_byte_identical_whatever_the_batch(prepared):
    batch = file_state_batch(prepared, MUS)
    whole = integrate_batch_compiled(prepared.compiled, batch, TIMES)
    pieces = [integrate_batch_compiled(prepared.compiled, _part(batch, runs), TIMES) for runs in (slice(0, 1), slice(1, 4), slice(4, 6))]
    for name in ("q", "qd", "multipliers"):
        joined = np.concatenate([getattr(piece, name) for piece in pieces], axis=2)
        assert joined.tobytes() == getattr(whole, name).tobytes()
    for name in ("position_residual", "velocity_residual", "steps", "evaluations", "projections"):
        assert np.concatenate([getattr(piece, name) for piece in pieces]).tobytes() == getattr(whole, name).tobytes()


def test_a_drifting_run_is_projected_the_same_way_by_both_engines(prepared):
    """At a loose tolerance the constraints drift past holocon solve's bound during the integration: both engines project
    and restart at the same steps, keep every sample on the manifold, and do so whatever the batch."""
    model = prepared.model
    if not model.m:
        pytest.skip("no constraints")
    batch = file_state_batch(prepared, MUS)
    options = {"rtol": 1e-6, "atol": 1e-8}
    reference = integrate_batch(prepared.model, batch, TIMES, constraints=prepared.constraints, **options)
    result = integrate_batch_compiled(prepared.compiled, batch, TIMES, **options)
    assert result.ok.all()
    # every curved constraint drifts past the bound at this tolerance; a linear one (the disk's rolling) is kept by any
    # Runge-Kutta method to rounding, and never needs a projection
    drifts = reference.position_residual.max() > 1e-12
    assert (result.projections.sum() > 0) == drifts
    for name in ("steps", "evaluations", "projections"):
        assert getattr(result, name).tolist() == getattr(reference, name).tolist(), name
    for ours, theirs in ((result.q, reference.q), (result.qd, reference.qd), (result.multipliers, reference.multipliers)):
        assert np.all(np.abs(ours - theirs) <= 1e-10 * np.maximum(1.0, np.abs(theirs)))
    for sample, t in enumerate(TIMES):
        for run in range(len(MUS)):
            position, velocity = model.residuals(float(t), result.q[sample][:, run], result.qd[sample][:, run], batch.p[:, run])
            assert np.abs(position).max() <= 1e-8 and np.abs(velocity).max() <= 1e-8
    pieces = [integrate_batch_compiled(prepared.compiled, _part(batch, runs), TIMES, **options) for runs in (slice(0, 2), slice(2, 6))]
    for name in ("q", "qd", "multipliers", "projections", "position_residual"):
        assert np.concatenate([getattr(piece, name) for piece in pieces], axis=-1).tobytes() == getattr(result, name).tobytes()


def test_projection_keeps_the_residuals_small(prepared):
    model = prepared.model
    if not model.m:
        pytest.skip("no constraints")
    batch = file_state_batch(prepared, MUS)
    result = integrate_batch_compiled(prepared.compiled, batch, TIMES)
    # measured independently, by the model's numpy functions on the stored samples
    for sample, t in enumerate(TIMES):
        for run in range(len(MUS)):
            position, velocity = model.residuals(float(t), result.q[sample][:, run], result.qd[sample][:, run], batch.p[:, run])
            assert np.abs(position).max() <= 1e-8 and np.abs(velocity).max() <= 1e-8
    assert result.position_residual.max() < 1e-6  # drift between samples, before each projection


def test_a_failing_run_is_reported_alone():
    prepared = prepare(load_system(SYSTEMS_DIR / "pendulum.yaml"), use_cache=False, numeric="compiled")
    batch = file_state_batch(prepared, [0.1, 0.1, 0.1], {1: {"m": 0.0}})  # no mass: [M -J^T; J 0] is singular
    result = integrate_batch_compiled(prepared.compiled, batch, TIMES)
    reference = integrate_batch(prepared.model, batch, TIMES, constraints=prepared.constraints)
    assert result.messages[0] == result.messages[2] == ""
    assert "singular" in result.messages[1] and result.messages == reference.messages
    assert result.ok.tolist() == [True, False, True]
    assert np.isnan(result.q[1:, :, 1]).all() and np.isfinite(result.q[:, :, [0, 2]]).all()
    assert result.q[:, :, 0].tobytes() == integrate_batch_compiled(prepared.compiled, _part(batch, slice(0, 1)), TIMES).q[:, :, 0].tobytes()


def test_the_sweep_rows_agree_and_name_the_engine():
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    plan = make_plan(system, mu=[0.0, 0.1, 0.2, 0.3, 0.4], settings=Settings(2.0, 11))
    compiled = [execute(system, plan, engine=Engine(numeric="compiled"), batch_size=size, use_cache=False) for size in (2, 5)]
    reference = execute(system, plan, batch_size=5, use_cache=False)
    assert compiled[0].engine == "compiled" and compiled[0].compile_seconds > 0 and reference.engine == "dop853"

    def rows(result):
        return {column: [value for batch in result.rows for value in batch.columns[column]] for column in result.columns}

    first, second, theirs = rows(compiled[0]), rows(compiled[1]), rows(reference)
    assert repr(first) == repr(second)  # the same numbers (NaN included), batch size 2 or 5
    for column in result_columns(first):
        assert np.allclose(first[column], theirs[column], rtol=1e-8, atol=1e-8, equal_nan=True), column
    assert first["status"] == ["ok"] * 5


def result_columns(rows: dict) -> list[str]:
    """The numeric columns of a sweep's rows."""
    return [column for column, values in rows.items() if all(isinstance(value, float) for value in values)]


def test_an_unknown_engine_is_refused():
    with pytest.raises(UsageError, match="engine"):
        SweepSettings(engine="rk4")


def test_one_integrator_serves_every_model():
    import numba

    first, second = (prepare(load_system(SYSTEMS_DIR / f"{name}.yaml"), use_cache=False, numeric="compiled") for name in SYSTEMS[:2])
    again = compile_model(first.model)
    # the model's functions are arguments of one fixed type: another model must not specialise the integrator again
    assert len(_integrator(numba).overloads) == 1
    assert again.functions[0] is not first.compiled.functions[0]  # each call compiles its model's functions anew
    batch = file_state_batch(first, MUS[:2])
    assert integrate_batch_compiled(again, batch, TIMES).q.tobytes() == integrate_batch_compiled(first.compiled, batch, TIMES).q.tobytes()
    assert integrate_batch_compiled(second.compiled, file_state_batch(second, MUS[:2]), TIMES).ok.all()


def test_the_elimination_plan_covers_the_whole_pattern(prepared):
    """The plan is ensemble's (J's mirror included), so the pattern solve, not the dense fallback, solves a regular system."""
    model = prepared.model
    size = model.n + model.m
    arrays = _plan_arrays(model)
    rows, columns = np.concatenate([arrays[0], arrays[2]]), np.concatenate([arrays[1], arrays[3]])
    assert sorted(rows * size + columns) == sorted(int(i) for i in model.pattern)
    filled = set(arrays[14].tolist())
    assert {int(i) for i in model.pattern} <= filled and {i * (size + 1) for i in range(size)} <= filled
    # the elimination on the filled entries alone reproduces numpy's solve of the whole matrix at the initial state
    batch = file_state_batch(prepared, [0.1])
    q, qd, p = batch.q0[:, 0], batch.qd0[:, 0], batch.p[:, 0]
    values = np.array([float(np.asarray(v)) for v in model.dynamics(0.0, q, qd, 0.1, p)])
    matrix = np.zeros(size * size)
    count = len(model.nonzero)
    matrix[model.nonzero] = values[:count]
    matrix[model.mirror] = -values[count - len(model.mirror) : count]
    expected = np.linalg.solve(matrix.reshape(size, size), values[count:])
    work = np.zeros(size * size)
    work[sorted(filled)] = matrix[sorted(filled)]
    work = work.reshape(size, size)
    b = values[count:].copy()
    for k, i, start, stop in zip(arrays[6], arrays[7], arrays[8][:-1], arrays[8][1:]):
        factor = work[i, k] / work[k, k]
        work[i, arrays[9][start:stop]] -= factor * work[k, arrays[9][start:stop]]
        b[i] -= factor * b[k]
    x = np.zeros(size)
    for i in range(size - 1, -1, -1):
        columns = arrays[11][arrays[10][i] : arrays[10][i + 1]]
        x[i] = (b[i] - work[i, columns] @ x[columns]) / work[i, i]
    assert np.allclose(x, expected, rtol=1e-10, atol=1e-12)
    if model.m:  # and the compiled engine's multipliers at the first sample are that solve's
        result = integrate_batch_compiled(prepared.compiled, batch, np.array([0.0]))
        assert np.allclose(result.multipliers[0][:, 0], expected[model.n :], rtol=1e-10, atol=1e-12)


def test_the_straight_line_elimination_is_the_loops_bit_for_bit(prepared):
    import dataclasses

    import numba

    compiled = prepared.compiled
    assert compiled.unrolled == 1  # the shipped systems' plans are small enough to be unrolled
    loops = dataclasses.replace(compiled, pattern=_no_pattern(numba), unrolled=0)
    batch = file_state_batch(prepared, MUS)
    ours, theirs = integrate_batch_compiled(compiled, batch, TIMES), integrate_batch_compiled(loops, batch, TIMES)
    for name in ("q", "qd", "multipliers", "position_residual", "evaluations"):
        assert getattr(ours, name).tobytes() == getattr(theirs, name).tobytes()


@pytest.mark.parametrize("path", SYSTEM_FILES, ids=SYSTEM_IDS)
def test_every_shipped_system_agrees_with_the_dop853_engine(path):
    """Issue 25's check on every shipped file, from its initial state at three mu: 1e-8, the same messages."""
    prepared = prepare(load_system(path), use_cache=False, numeric="compiled")
    batch = file_state_batch(prepared, [0.0, 0.1, 0.3])
    reference = integrate_batch(prepared.model, batch, TIMES, constraints=prepared.constraints)
    result = integrate_batch_compiled(prepared.compiled, batch, TIMES)
    assert (reference.reached == len(TIMES)).all()  # every run moves through the whole interval: the check is not empty
    assert result.messages == reference.messages
    assert (result.reached == reference.reached).all()
    # the same steps (and projections, and dense-output stages) on every shipped system
    for name in ("steps", "evaluations", "projections"):
        assert getattr(result, name).tolist() == getattr(reference, name).tolist(), name
    for ours, theirs in ((result.q, reference.q), (result.qd, reference.qd), (result.multipliers, reference.multipliers)):
        finite = np.isfinite(theirs)
        assert (np.isfinite(ours) == finite).all()
        # issue 25 asks for 1e-8; measured at most 7e-12 (the shaken pendulum's 900 steps and 10 projections)
        assert np.all(np.abs(ours[finite] - theirs[finite]) <= 1e-10 * np.maximum(1.0, np.abs(theirs[finite])))
