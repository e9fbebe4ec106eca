"""The batched integrator: agreement with holocon.numeric.integrate run by run, independence of the batch, failures that stay alone."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import SYSTEMS_DIR
from scipy.integrate import solve_ivp

from holocon.io.cache import cached_derive
from holocon.io.load import load_system
from holocon.numeric.ensemble import BatchInput, constraint_functions, integrate_batch, stacked_solve
from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values
from holocon.numeric.integrate import solve
from holocon.numeric.model import build_numeric_model


@pytest.fixture(scope="module")
def pendulum():
    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    model = build_numeric_model(system, cached_derive(system, use_cache=False, explicit=False))
    return system, model, constraint_functions(system)


def _batch(system, model, mus, xs, overrides=None):
    """A batch of pendulum runs with initial x values (y solved from the rod) and per-run parameters."""
    ps, states = [], []
    for i, x in enumerate(xs):
        values = parameter_values(system, (overrides or {}).get(i, {}))
        p = np.array([values[parameter.name] for parameter in system.parameters])
        ps.append(p)
        states.append(consistent_initial_state(model, p, initial_values(system, values, {"x": x}), ["x"]))
    return BatchInput(
        mu=np.array(mus, dtype=float), p=np.array(ps).T.copy(),
        q0=np.array([s.q for s in states]).T.copy(), qd0=np.array([s.qd for s in states]).T.copy(),
    )


def _state(result, run):
    return np.concatenate([result.q[-1][:, run], result.qd[-1][:, run]])


@pytest.mark.slow
def test_every_run_agrees_with_an_individual_solve(pendulum) -> None:
    """holocon solve's policy (one integration, dense output, projection past its bound): the same steps, every sample to ~1e-13."""
    system, model, constraints = pendulum
    rng = np.random.default_rng(5)
    xs, mus = rng.uniform(-0.95, 0.95, 12), rng.choice([0.0, 0.05, 0.2, 0.7], 12)
    times = np.linspace(0.0, 10.0, 21)
    result = integrate_batch(model, _batch(system, model, mus, xs), times, constraints=constraints)
    assert result.ok.all()
    deviations = []
    for run in range(12):
        reference = solve(system, mu=mus[run], initial={"x": xs[run]}, method="numeric", samples=21, model=model)
        expected = np.array([reference.samples[key] for key in ("x", "y", "dot(x)", "dot(y)")]).T
        ours = np.concatenate([result.q[:, :, run], result.qd[:, :, run]], axis=1)
        deviations.append(np.abs(ours - expected).max() / np.abs(expected).max())
        # the error estimate is a sum that cancels to ~1e-10 of its terms: numpy's order of additions against scipy's BLAS
        # moves h by ~1e-7 relative, so a projection can fall one step apart, moving the state by the drift it removes
        assert abs(result.steps[run] - reference.diagnostics["steps"]) <= 1
        assert abs(result.projections[run] - reference.diagnostics["projections"]) <= 1
        lam = np.array(reference.samples["lambda_1"])
        assert np.abs(result.multipliers[:, 0, run] - lam).max() <= 1e-9 * np.abs(lam).max()
        assert result.position_residual[run] <= 1e-8
    assert max(deviations) <= 1e-9
    # restarted at every sample, every run was ~1e-10 apart; now most share holocon solve's motion to rounding
    assert np.median(deviations) <= 1e-12


def test_a_drifting_run_is_projected_during_the_integration_and_survives(pendulum) -> None:
    """At a loose tolerance the rod's length drifts past holocon solve's bound within a few steps: projected and restarted
    there as holocon solve does (the same steps and projections), every stored sample on the manifold."""
    system, model, constraints = pendulum
    xs, mus = np.array([0.3, 0.8, -0.6]), np.array([0.0, 0.2, 0.05])
    times = np.linspace(0.0, 10.0, 41)
    options = {"rtol": 1e-6, "atol": 1e-8}
    batch = _batch(system, model, mus, xs)
    result = integrate_batch(model, batch, times, constraints=constraints, **options)
    assert result.ok.all() and (result.reached == len(times)).all()
    assert (result.projections >= 5).all()
    for run in range(3):
        reference = solve(system, mu=mus[run], initial={"x": xs[run]}, method="numeric", samples=41, t_end=10.0, model=model, **options)
        # measured: the same counts; one apart is the rounding of the error estimate (see the test above)
        assert abs(result.steps[run] - reference.diagnostics["steps"]) <= 1
        assert abs(result.projections[run] - reference.diagnostics["projections"]) <= 1
        expected = np.array([reference.samples[key] for key in ("x", "y", "dot(x)", "dot(y)")]).T
        ours = np.concatenate([result.q[:, :, run], result.qd[:, :, run]], axis=1)
        assert np.abs(ours - expected).max() <= 1e-9 * np.abs(expected).max()
        # measured independently, by the model's numpy functions on the stored samples
        for sample, t in enumerate(times):
            position, velocity = model.residuals(float(t), result.q[sample][:, run], result.qd[sample][:, run], batch.p[:, run])
            assert np.abs(position).max() <= 1e-8 and np.abs(velocity).max() <= 1e-8
    # the drift measured before the projections is reported (it is what made them necessary)
    assert (result.position_residual > 1e-10).all()
    # and a run's projections do not depend on its batch
    alone = integrate_batch(model, _batch(system, model, mus[1:2], xs[1:2]), times, constraints=constraints, **options)
    assert alone.q[:, :, 0].tobytes() == result.q[:, :, 1].tobytes()
    assert (alone.projections[0], alone.evaluations[0]) == (result.projections[1], result.evaluations[1])


def test_the_samples_do_not_steer_the_integration(pendulum) -> None:
    """One integration over [0, t_end]: the steps are the same for any sample grid, a sample the same bits on every grid
    that has it, and the sample at t_end the step's end state (the 2-sample grid interpolates nothing)."""
    system, model, constraints = pendulum
    batch = _batch(system, model, [0.1, 0.0], [0.5, -0.9])
    fine, coarse, ends = (integrate_batch(model, batch, np.linspace(0.0, 4.0, count), constraints=constraints) for count in (41, 5, 2))
    assert (fine.steps == coarse.steps).all() and (coarse.steps == ends.steps).all()
    assert (fine.evaluations > coarse.evaluations).all()  # the extra stages of the dense output, only for steps with a sample
    assert fine.q[::10].tobytes() == coarse.q.tobytes() and fine.qd[::10].tobytes() == coarse.qd.tobytes()
    assert ends.q[-1].tobytes() == coarse.q[-1].tobytes()
    # 12 per attempt, 2 for the first step, 1 per restart: no dense output at all, where every sample ends a step
    assert ((ends.evaluations - 2 - ends.projections) % 12 == 0).all() and (ends.evaluations >= 12 * ends.steps).all()


def test_fewer_evaluations_than_a_restart_at_every_sample(pendulum) -> None:
    """The pendulum with benchmarks/sweep.py's sample spacing (0.1), counted: the same engine restarted at each sample (the
    former policy, chained interval by interval from the projected samples) needs far more evaluations."""
    system, model, constraints = pendulum
    batch = _batch(system, model, [0.0, 0.3], [0.4, 0.95])
    times = np.linspace(0.0, 5.0, 51)
    continuous = integrate_batch(model, batch, times, constraints=constraints)
    restarted = np.zeros(2, dtype=np.intp)
    q, qd = batch.q0, batch.qd0
    for start, end in itertools.pairwise(times):
        piece = integrate_batch(model, BatchInput(batch.mu, batch.p, q, qd), np.array([start, end]), constraints=constraints)
        restarted += piece.evaluations
        q, qd = np.ascontiguousarray(piece.q[-1]), np.ascontiguousarray(piece.qd[-1])
    assert continuous.ok.all()
    assert (restarted > 1.3 * continuous.evaluations).all()
    assert np.abs(q - continuous.q[-1]).max() < 1e-8  # the same motion either way


@pytest.mark.slow
def test_minimal_coordinates_agree(pendulum) -> None:
    """An independent route: theta'' = -(g/l) sin(theta) - mu theta' in the angle alone, x = l sin(theta)."""
    system, model, constraints = pendulum
    thetas, mus = np.array([0.2, 1.0, 1.5]), np.array([0.0, 0.3, 0.1])
    times = np.linspace(0.0, 10.0, 11)
    result = integrate_batch(model, _batch(system, model, mus, np.sin(thetas)), times, constraints=constraints)
    for run, (theta, mu) in enumerate(zip(thetas, mus)):
        exact = solve_ivp(lambda t, y, mu=mu: [y[1], -9.81 * np.sin(y[0]) - mu * y[1]], (0, 10), [theta, 0.0],
                          method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times)
        assert np.abs(result.q[:, 0, run] - np.sin(exact.y[0])).max() < 1e-7
        assert np.abs(result.q[:, 1, run] + np.cos(exact.y[0])).max() < 1e-7


@pytest.mark.slow
def test_a_run_does_not_depend_on_its_batch(pendulum) -> None:
    system, model, constraints = pendulum
    xs, mus = np.array([0.1, 0.9, -0.5, 0.3, 0.7]), np.array([0.0, 2.0, 0.1, 0.0, 0.5])
    times = np.linspace(0.0, 5.0, 11)
    together = integrate_batch(model, _batch(system, model, mus, xs), times, constraints=constraints)
    for run in range(5):
        alone = integrate_batch(model, _batch(system, model, mus[run : run + 1], xs[run : run + 1]), times, constraints=constraints)
        assert np.array_equal(alone.q[:, :, 0], together.q[:, :, run])
        assert np.array_equal(alone.qd[:, :, 0], together.qd[:, :, run])
        assert np.array_equal(alone.multipliers[:, :, 0], together.multipliers[:, :, run], equal_nan=True)
        assert alone.steps[0] == together.steps[run]
        assert (alone.projections[0], alone.evaluations[0]) == (together.projections[run], together.evaluations[run])
        assert alone.position_residual[0] == together.position_residual[run]
    # error control per run: the run with mu = 2 takes its own steps, the others theirs
    assert len(set(together.steps.tolist())) > 1


def test_a_failing_run_fails_alone(pendulum) -> None:
    system, model, constraints = pendulum
    # m = 0: the augmented matrix [M -J^T; J 0] is singular from the start for that run only
    batch = _batch(system, model, [0.1, 0.1, 0.1], [0.2, 0.4, 0.6], overrides={1: {"m": 0.0}})
    times = np.linspace(0.0, 2.0, 5)
    result = integrate_batch(model, batch, times, constraints=constraints)
    assert result.ok.tolist() == [True, False, True]
    assert "singular" in result.messages[1] and "t = 0" in result.messages[1]
    assert np.isnan(result.q[-1][:, 1]).all()
    good = integrate_batch(model, _batch(system, model, [0.1, 0.1], [0.2, 0.6]), times, constraints=constraints)
    assert np.array_equal(good.q[:, :, 1], result.q[:, :, 2])


def test_step_size_collapse_is_reported(pendulum) -> None:
    system, model, constraints = pendulum
    batch = _batch(system, model, [0.0], [0.5])
    result = integrate_batch(model, batch, np.linspace(0.0, 1.0, 3), rtol=1e-30, atol=1e-300, constraints=constraints)
    assert not result.ok[0]
    assert "step size collapsed" in result.messages[0]


def test_stacked_solve_isolates_singular_matrices() -> None:
    matrices = np.array([np.eye(2) * 2, np.zeros((2, 2)), [[1.0, 2.0], [3.0, 4.0]]])
    right = np.array([[2.0, 4.0], [1.0, 1.0], [5.0, 11.0]])
    solution, ok = stacked_solve(matrices, right)
    assert ok.tolist() == [True, False, True]
    assert np.allclose(solution[0], [1.0, 2.0]) and np.allclose(solution[2], [1.0, 2.0])
    assert np.isnan(solution[1]).all()
