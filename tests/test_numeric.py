"""holocon.numeric: the generated per-step linear system against the derivation's explicit solution."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import derived, loaded
from holocon.derive import derive
from holocon.numeric import build_numeric_model
from holocon.solve import consistent_initial_state, initial_values, parameter_values


def _manifold_state(path: Path):
    """The model, the parameter vector and the file's initial state made consistent with the constraints."""
    system = loaded(str(path))
    model = build_numeric_model(system)
    values = parameter_values(system, None)
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    state = consistent_initial_state(model, p, initial_values(system, values, None), [])
    return system, model, values, p, state


def test_accelerations_are_the_explicit_ones_on_the_manifold(system_path: Path) -> None:
    """Scattering the nonzero entries into [M -J^T; J 0] and solving gives derive's explicit qdd and lambda."""
    system, model, values, p, state = _manifold_state(system_path)
    derivation = derived(str(system_path))
    if derivation.form != "explicit":  # derive stops at the mass-matrix form above its size limit
        derivation = derive(system, explicit=True)
    assert derivation.form == "explicit"
    mu, t = 0.3, 0.0  # at t = 0 the file's initial state lies on time-dependent constraints too
    qdd, scaled = model.accelerations(t, state.q, state.qd, mu, p)
    point = {parameter.symbol: values[parameter.name] for parameter in system.parameters}
    point |= dict(zip(system.coordinates, state.q)) | dict(zip(system.velocities, state.qd))
    point |= {system.mu: mu, system.time: t}
    expected_qdd = np.array([float(a.xreplace(point)) for a in derivation.accelerations])
    expected_lambda = np.array([float(lam.xreplace(point)) for lam in derivation.multipliers])
    scale = max(1.0, float(np.abs(expected_qdd).max(initial=0.0)))
    assert np.abs(qdd - expected_qdd).max() < 1e-9 * scale
    if model.m:
        lam_scale = max(1.0, float(np.abs(expected_lambda).max()))
        assert np.abs(scaled * math.exp(mu * t) - expected_lambda).max() < 1e-9 * lam_scale


def test_only_nonzero_entries_are_generated() -> None:
    """The Cartesian pendulum's [M -J^T; J 0] is 3 x 3 with two zeros (M is diagonal, no J-J block)."""
    system = loaded("pendulum")
    model = build_numeric_model(system)
    size = model.n + model.m
    assert size == 3
    # M = diag(m, m), J = [2x 2y]: entries (0,0), (1,1), (0,2), (1,2), (2,0), (2,1) are nonzero
    assert sorted(int(k) for k in model.nonzero) == sorted(i * size + j for i, j in [(0, 0), (1, 1), (0, 2), (1, 2), (2, 0), (2, 1)])


def test_a_system_without_constraints_solves_with_the_mass_matrix_alone() -> None:
    """The Caldirola-Kanai oscillator: m qdd = -k q - m mu qdot, with no multipliers."""
    system = loaded("caldirola-kanai")
    model = build_numeric_model(system)
    assert model.m == 0
    values = {parameter.name: parameter.value for parameter in system.parameters}
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    q, qd, mu = np.array([0.4]), np.array([-1.1]), 0.25
    qdd, scaled = model.accelerations(0.0, q, qd, mu, p)
    assert scaled.shape == (0,)
    expected = -values["k"] / values["m"] * q[0] - mu * qd[0]
    assert qdd[0] == pytest.approx(expected, rel=1e-12)
