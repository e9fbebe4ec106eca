"""The large-system path of derive: the mass-matrix form, checked against the explicit solve and LagrangesMethod."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
import sympy
from conftest import REPO, derived

from holocon.io.load import load_system_text
from holocon.render.json import render_derivation
from holocon.symbolic.derive import EXPLICIT_MAX_TERMS, derive, explicit_estimate, implicit_reason, with_mu

sys.path.insert(0, str(REPO / "benchmarks"))
from chain import MU, Chain, chain_yaml, lagranges_method, parameter_values

DOUBLE = str(REPO / "systems" / "double-pendulum.yaml")


def _numbers(system, extra: dict | None = None) -> dict:
    values = {p.symbol: p.value for p in system.parameters}
    values.update(extra or {})
    return values


def _chain_state(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A point on the n-chain's manifold with velocities tangent to it (rods rotating at random rates)."""
    q, qd = Chain(n).moving_state(np.random.default_rng(seed).uniform(-1.5, 1.5, n))
    return np.array(q), np.array(qd)


def _implicit_solution(derivation, point: dict) -> tuple[np.ndarray, np.ndarray]:
    """qdd and Lambda from the mass-matrix form, by a numeric linear solve at one point."""
    n, m = derivation.mass_matrix.rows, derivation.constraint_jacobian.rows
    mass = np.array(derivation.mass_matrix.xreplace(point).evalf(), dtype=float)
    jacobian = np.array(derivation.constraint_jacobian.xreplace(point).evalf(), dtype=float).reshape(m, n)
    forcing = np.array([float(f.xreplace(point)) for f in derivation.forcing])
    bias = np.array([float(c.xreplace(point)) for c in derivation.constraint_bias])
    matrix = np.block([[mass, -jacobian.T], [jacobian, np.zeros((m, m))]])
    solution = np.linalg.solve(matrix, np.concatenate([forcing, -bias]))
    return solution[:n], solution[n:]


def _chain(n: int):
    return load_system_text(chain_yaml(n), f"chain-{n}.yaml")


def _estimate(derivation) -> int:
    return explicit_estimate(
        derivation.mass_matrix, derivation.forcing, derivation.constraint_jacobian, derivation.constraint_bias, None,
    )


def test_cost_estimate_picks_the_form() -> None:
    """The estimate of the exact solve, not a count of unknowns, decides; the note says why and how to force it."""
    double = derived(DOUBLE)
    assert _estimate(double) <= EXPLICIT_MAX_TERMS
    assert double.form == "explicit" and len(double.accelerations) == 4
    large = derive(_chain(3))
    assert _estimate(large) > EXPLICIT_MAX_TERMS
    assert large.form == "mass_matrix"
    reason = implicit_reason(large)
    assert f"{_estimate(large):,} terms > {EXPLICIT_MAX_TERMS:,}" in reason
    assert "use --explicit" in json.loads(render_derivation(large))["form_note"]
    assert large.accelerations == () and large.multipliers == () and large.mu_zero.accelerations == ()
    assert len(large.forcing) == 6 and len(large.constraint_bias) == 3
    assert large.mu_zero.agrees_with_natural_lagrangian


def test_mass_matrix_form_agrees_with_the_explicit_accelerations() -> None:
    explicit = derived(DOUBLE)
    implicit = derive(explicit.system, explicit=False)
    assert implicit.form == "mass_matrix" and implicit.mu_zero.agrees_with_natural_lagrangian
    system = explicit.system
    # the double pendulum's bobs at angles 0.4 and -0.7, rods turning at 1.3 and -0.6 rad/s, mu = 0.3
    a, b, wa, wb = 0.4, -0.7, 1.3, -0.6
    x1, y1 = math.sin(a), -math.cos(a)
    x2, y2 = x1 + math.sin(b), y1 - math.cos(b)
    vx1, vy1 = math.cos(a) * wa, math.sin(a) * wa
    vx2, vy2 = vx1 + math.cos(b) * wb, vy1 + math.sin(b) * wb
    t = 0.8
    state = dict(zip(system.coordinates, (x1, y1, x2, y2))) | dict(zip(system.velocities, (vx1, vy1, vx2, vy2)))
    point = _numbers(system, {**state, system.mu: 0.3, system.time: t})
    qdd, scaled = _implicit_solution(implicit, point)
    expected_qdd = [float(e.xreplace(point)) for e in explicit.accelerations]
    expected_lambda = [float(e.xreplace(point)) for e in explicit.multipliers]
    assert np.allclose(qdd, expected_qdd, rtol=1e-9, atol=1e-9)
    assert np.allclose(scaled * math.exp(0.3 * t), expected_lambda, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_three_chain_matches_lagranges_method() -> None:
    n = 3
    derivation = derive(_chain(n))
    system = derivation.system
    q, qd = _chain_state(n)
    t = 1.1
    point = _numbers(system, dict(zip(system.coordinates, q)) | dict(zip(system.velocities, qd)) | {system.mu: MU, system.time: t})
    qdd, scaled = _implicit_solution(derivation, point)

    method, lm_q, lm_qd, lm_t, lm_mu, lm_parameters = lagranges_method(n)
    method.form_lagranges_equations()
    values = parameter_values(n)
    numbers = {lm_mu: MU, lm_t: t, **{s: values[s.name] for s in lm_parameters}}
    numbers |= dict(zip(lm_qd, qd)) | dict(zip(lm_q, q))
    # LagrangesMethod's full system solves for [qd; qdd; lambda]. Its equations are M qdd - J^T lambda = f
    # (mass_matrix = [M, -J^T]) with L including exp(mu t), so here its lambda is holocon's, sign included
    matrix = np.array(method.mass_matrix_full.subs(numbers), dtype=float)
    rhs = np.array(method.forcing_full.subs(numbers), dtype=float).reshape(-1)
    reference = np.linalg.solve(matrix, rhs)[2 * n :]
    assert np.allclose(qdd, reference[: 2 * n], rtol=1e-9, atol=1e-9)
    assert np.allclose(scaled * math.exp(MU * t), reference[2 * n :], rtol=1e-9, atol=1e-9)


def test_json_keys_of_the_mass_matrix_form_read_back() -> None:
    derivation = derive(_chain(3))
    document = json.loads(render_derivation(derivation))
    assert document["form"] == "mass_matrix"
    assert document["accelerations"] == {} and document["multipliers"] == {}
    assert len(document["mass_matrix"]) == 6 and all(len(row) == 6 for row in document["mass_matrix"])
    assert len(document["constraint_jacobian"]) == 3 and all(len(row) == 6 for row in document["constraint_jacobian"])
    assert list(document["forcing"]) == list(document["coordinates"]) and len(document["constraint_bias"]) == 3
    system = derivation.system
    names = {s.name: s for s in (*system.coordinates, *(p.symbol for p in system.parameters), system.mu, system.time)}
    dot = {f"dot({q.name})": v for q, v in zip(system.coordinates, system.velocities)}
    locals_ = {**names, "dot": sympy.Function("dot")}

    def read(text: str) -> sympy.Expr:
        expr = sympy.sympify(text, locals=locals_)
        return expr.replace(lambda e: isinstance(e, sympy.Function) and e.func.__name__ == "dot", lambda e: dot[f"dot({e.args[0]})"])

    for i, q in enumerate(system.coordinates):
        assert sympy.expand(read(document["forcing"][q.name]) - derivation.forcing[i]) == 0
    for k, text in enumerate(document["constraint_bias"]):
        assert sympy.expand(read(text) - derivation.constraint_bias[k]) == 0
    assert sympy.Matrix([[read(e) for e in row] for row in document["constraint_jacobian"]]) == derivation.constraint_jacobian


def test_with_mu_reaches_the_forcing() -> None:
    derivation = with_mu(derive(_chain(3)), 0.25)
    assert derivation.form == "mass_matrix"
    assert not any(f.has(derivation.system.mu) for f in derivation.forcing)
    assert any(f.has(derivation.system.velocities[0]) for f in derivation.forcing)


@pytest.mark.parametrize("explicit", [True, False])
def test_forced_form_is_honoured_on_small_systems(explicit: bool) -> None:
    system = derived(str(REPO / "systems" / "disk.yaml")).system
    assert derive(system, explicit=explicit).form == ("explicit" if explicit else "mass_matrix")
