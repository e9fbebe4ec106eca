"""The batched integrator: agreement with holocon.numeric.integrate run by run, independence of the batch, failures that stay alone."""

from __future__ import annotations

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
    system, model, constraints = pendulum
    rng = np.random.default_rng(5)
    xs, mus = rng.uniform(-0.95, 0.95, 12), rng.choice([0.0, 0.05, 0.2, 0.7], 12)
    times = np.linspace(0.0, 10.0, 21)
    result = integrate_batch(model, _batch(system, model, mus, xs), times, constraints=constraints)
    assert result.ok.all()
    for run in range(12):
        reference = solve(system, mu=mus[run], initial={"x": xs[run]}, method="numeric", samples=21, model=model)
        expected = np.array([reference.samples[key][-1] for key in ("x", "y", "dot(x)", "dot(y)")])
        assert np.abs(_state(result, run) - expected).max() <= 1e-8 * np.abs(expected).max()
        lam = np.array(reference.samples["lambda_1"])
        assert np.abs(result.multipliers[:, 0, run] - lam).max() <= 1e-8 * np.abs(lam).max()
        assert result.position_residual[run] <= 1e-8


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
