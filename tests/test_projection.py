"""holocon.numeric.projection: one state put back on the constraint manifold, and the batched projection of
holocon.numeric.ensemble taking the same steps (same iterations and tolerance) to the same state."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SYSTEMS_DIR

from holocon.io.cache import cached_derive
from holocon.io.load import load_system
from holocon.numeric import ensemble, integrate, projection
from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values
from holocon.numeric.model import build_numeric_model


@pytest.fixture(scope="module")
def double_pendulum():
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    model = build_numeric_model(system, cached_derive(system, use_cache=False, explicit=False))
    values = parameter_values(system, {})
    p = np.array([values[parameter.name] for parameter in system.parameters])
    state = consistent_initial_state(model, p, initial_values(system, values), [])
    return system, model, p, state


def _residuals(model, t, q, qd, p):
    return (float(np.abs(model.constraint_values(t, q, p)).max()),
            float(np.abs(model.jacobian_matrix(t, q, p) @ qd + model.rate_values(t, q, p)).max()))


def test_project_returns_a_drifted_state_to_the_manifold(double_pendulum):
    _, model, p, state = double_pendulum
    rng = np.random.default_rng(5)
    q = state.q + 1e-4 * rng.standard_normal(model.n)
    qd = state.qd + 1e-3 * rng.standard_normal(model.n)
    assert min(_residuals(model, 0.3, q, qd, p)) > 1e-6  # off the manifold to begin with
    q_new, qd_new = projection.project(model, 0.3, q, qd, p)
    position, velocity = _residuals(model, 0.3, q_new, qd_new, p)
    assert position <= 1e-13 and velocity <= 1e-12
    assert float(np.abs(q_new - q).max()) < 1e-3  # the nearest state, not some other point of the manifold
    assert integrate.project is projection.project  # solve's projection is this one


def test_batched_projection_takes_the_same_steps(double_pendulum):
    system, model, p, state = double_pendulum
    assert ensemble.PROJECTION_ITERATIONS == projection.PROJECTION_ITERATIONS
    assert ensemble.POSITION_TOLERANCE == projection.POSITION_TOLERANCE
    rng = np.random.default_rng(11)
    count = 4
    q = state.q[:, None] + 1e-5 * rng.standard_normal((model.n, count))
    qd = state.qd[:, None] + 1e-4 * rng.standard_normal((model.n, count))
    t = np.full(count, 0.7)
    batch_q, batch_qd, ok = ensemble.project(model, ensemble.constraint_functions(system), t, q, qd, np.repeat(p[:, None], count, axis=1))
    assert ok.all()
    for run in range(count):
        single_q, single_qd = projection.project(model, 0.7, q[:, run], qd[:, run], p)
        np.testing.assert_allclose(batch_q[:, run], single_q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(batch_qd[:, run], single_qd, rtol=0, atol=1e-12)


def test_a_system_without_constraints_is_left_alone():
    system = load_system(SYSTEMS_DIR / "caldirola-kanai.yaml")
    model = build_numeric_model(system, cached_derive(system, use_cache=False, explicit=False))
    q, qd = np.array([0.4]), np.array([-0.2])
    p = np.zeros(len(system.parameters))
    q_new, qd_new = projection.project(model, 0.0, q, qd, p)
    assert q_new is q and qd_new is qd
