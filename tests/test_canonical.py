"""The canonical method: Hamiltonian, Hamilton's equations, reduced equations and the energy balance."""

from __future__ import annotations

import dataclasses
import functools
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy
from conftest import SYSTEMS_DIR, derived
from helpers import run_holocon

from holocon.io.load import load_system_text
from holocon.model import Derivation
from holocon.numeric.integrate import solve
from holocon.render.json import render_derivation
from holocon.symbolic.calculus import total_derivative
from holocon.symbolic.canonical import Canonical, canonical, momentum_symbol
from holocon.symbolic.derive import derive, with_mu

OSCILLATOR = """
name: caldirola-kanai-inline
coordinates: [q]
parameters:
  m: 1.0
  k: 4.0
mu: 0.2
kinetic: m*dot(q)**2/2
potential: k*q**2/2
"""


@functools.cache
def canonical_of(path: str) -> Canonical:
    """The canonical part of a shipped system, computed once (unbounded: these tests check results, not effort)."""
    return canonical(derived(path), seconds=None)


def vanishes(expr: sympy.Expr) -> bool:
    """Exactly zero: expanded, cancelled, and simplified only if still needed (trigonometric identities)."""
    expr = sympy.expand(sympy.powsimp(sympy.expand(expr)))
    if expr == 0:
        return True
    expr = sympy.cancel(sympy.together(expr))
    return expr == 0 or sympy.simplify(expr) == 0


def names(expr: sympy.Expr) -> set[str]:
    return {symbol.name for symbol in expr.free_symbols}


def symbols_of(derivation: Derivation) -> dict[str, sympy.Symbol]:
    system = derivation.system
    found = {s.name: s for s in (system.time, system.mu, *system.coordinates, *system.velocities, *system.accelerations)}
    found.update({p.name: p.symbol for p in system.parameters})
    return found


# --- Hamilton's equations against the Euler-Lagrange equations, for every shipped system ---------------


@pytest.mark.slow
def test_hamilton_equations_are_the_euler_lagrange_equations(system_path: Path) -> None:
    derivation = derived(str(system_path))
    system = derivation.system
    transform = canonical_of(str(system_path)).hamiltonian.transform
    assert transform is not None, canonical_of(str(system_path)).hamiltonian.note
    assert transform.momentum_symbols == tuple(momentum_symbol(q) for q in system.coordinates)
    # Substitute p = dL/d(dot(q)) (the derivation's momenta) into Hamilton's equations.
    to_state = dict(zip(transform.momentum_symbols, derivation.momenta))
    for i, (hamilton, equation) in enumerate(zip(transform.equations, derivation.equations)):
        assert hamilton.coordinate == equation.coordinate == system.coordinates[i]
        assert vanishes(hamilton.coordinate_rate.xreplace(to_state) - system.velocities[i]), hamilton.coordinate
        momentum = derivation.momenta[i]
        dot_p = total_derivative(momentum, system.time, system.coordinates, system.velocities, system.accelerations)
        # dot(p_i) - (-dH/dq_i + exp(mu t) Q_i + sum lambda_k df_k/dq_i) is the Euler-Lagrange residual lhs - rhs.
        residual = dot_p - hamilton.momentum_rate.xreplace(to_state)
        assert vanishes(residual - (equation.lhs - equation.rhs)), hamilton.coordinate


@pytest.mark.slow
def test_hamilton_equations_are_the_derivatives_of_the_hamiltonian(system_path: Path) -> None:
    """dot(q) = dH/dp and dot(p) = -dH/dq + exp(mu t) Q + sum lambda_k df_k/dq, differentiating the H shown.

    holocon writes them through the Legendre duality (dH/dp = dot(q)(q, p), dH/dq = -dL/dq), not by
    differentiating H: this checks that shortcut against the definition.
    """
    derivation = derived(str(system_path))
    system = derivation.system
    transform = canonical_of(str(system_path)).hamiltonian.transform
    hamiltonian, grow = transform.hamiltonian, sympy.exp(derivation.mu * system.time)
    if transform.implicit:  # H and the rates are written in the velocities solving M dot(q) = rhs: solve it here
        solved = transform.mass_matrix.LUsolve(sympy.Matrix(transform.velocity_rhs))
        velocity_of = dict(zip(system.velocities, solved))
        hamiltonian = hamiltonian.xreplace(velocity_of)
    else:
        velocity_of = dict(zip(system.velocities, transform.velocities))
    for i, hamilton in enumerate(transform.equations):
        q, p = hamilton.coordinate, hamilton.momentum
        if transform.implicit:
            hamilton = dataclasses.replace(
                hamilton, coordinate_rate=hamilton.coordinate_rate.xreplace(velocity_of),
                momentum_rate=hamilton.momentum_rate.xreplace(velocity_of),
            )
        assert vanishes(hamilton.coordinate_rate - sympy.diff(hamiltonian, p)), q
        constraint_term = sum(
            (lam * derivation.constraint_jacobian[k, i] for k, lam in enumerate(derivation.multiplier_symbols)), sympy.Integer(0)
        )
        expected = -sympy.diff(hamiltonian, q) + grow * system.forces[i].xreplace(velocity_of) + constraint_term
        assert vanishes(hamilton.momentum_rate - expected), q


def test_hamiltonian_is_the_energy_function_in_canonical_variables(system_path: Path) -> None:
    derivation = derived(str(system_path))
    found = canonical_of(str(system_path))
    to_state = dict(zip(found.hamiltonian.transform.momentum_symbols, derivation.momenta))
    transform = found.hamiltonian.transform
    assert vanishes(transform.hamiltonian.xreplace(to_state) - found.energy.energy_function)
    if transform.implicit:  # H in (q, p, t) and the velocities solving M dot(q) = p exp(-mu t) - a, which are dot(q) at p(q, dot(q))
        velocities = sympy.Matrix(derivation.system.velocities)
        rhs = sympy.Matrix([value.xreplace(to_state) for value in transform.velocity_rhs])
        assert all(vanishes(entry) for entry in transform.mass_matrix * velocities - rhs)
    else:  # the Hamiltonian is a function of (q, p, t) only
        assert not transform.hamiltonian.has(*derivation.system.velocities)


@pytest.mark.slow
def test_reduced_system_agrees_with_the_full_derivation(system_path: Path) -> None:
    derivation = derived(str(system_path))
    system = derivation.system
    reduced = canonical_of(str(system_path)).reduced
    linear = all(
        not sympy.Matrix([f]).jacobian([q for q in system.coordinates if q not in derivation.independent]).has(*system.coordinates)
        for f in system.constraints
    )
    if not linear:
        assert not reduced.available
        assert "do not solve explicitly" in reduced.note and reduced.lagrangian is None
        return
    assert reduced.available, reduced.note
    assert reduced.independent == derivation.independent
    assert derivation.form == "explicit" and len(derivation.accelerations) == len(system.coordinates)
    index = {q: i for i, q in enumerate(system.coordinates)}
    dependent_rates = {qd: value for qd, value in derivation.dependent_velocities.items()}
    for q, acceleration in zip(reduced.independent, reduced.accelerations):
        full = derivation.accelerations[index[q]].xreplace(dependent_rates).xreplace(dict(reduced.dependent))
        assert vanishes(acceleration - full), q
    # The reduced Hamilton equations are the reduced Euler-Lagrange equations.
    transform = reduced.hamiltonian
    assert transform is not None, reduced.hamiltonian_note
    to_state = dict(zip(transform.momentum_symbols, transform.momenta))
    q_ind = reduced.independent
    qd_ind = tuple(system.velocities[index[q]] for q in q_ind)
    qdd_ind = tuple(system.accelerations[index[q]] for q in q_ind)
    for hamilton, equation, qd in zip(transform.equations, reduced.equations, qd_ind):
        assert vanishes(hamilton.coordinate_rate.xreplace(to_state) - qd)
        dot_p = total_derivative(to_state[hamilton.momentum], system.time, q_ind, qd_ind, qdd_ind)
        assert vanishes(dot_p - hamilton.momentum_rate.xreplace(to_state) - (equation.lhs - equation.rhs))


def test_energy_split_is_the_time_derivative_of_the_energy(system_path: Path) -> None:
    """dE/dt = mu part + forces + constraints + explicit, identically in q, dot(q), ddot(q) and the multipliers."""
    derivation = derived(str(system_path))
    system = derivation.system
    energy = canonical_of(str(system_path)).energy
    t, q, qd, qdd = system.time, system.coordinates, system.velocities, system.accelerations
    mu = derivation.mu
    direct = total_derivative(energy.energy, t, q, qd, qdd)
    h0 = sum((v * sympy.diff(system.lagrangian0, v) for v in qd), sympy.Integer(0)) - system.lagrangian0
    remainder = total_derivative(energy.energy - h0, t, q, qd, qdd)  # 0 unless T has terms not quadratic in dot(q)
    # On the motion E_i = Q_i + sum_k Lambda_k df_k/dq_i and sum_i df_k/dq_i dot(q_i) = -df_k/dt.
    grow = sympy.exp(mu * t)
    lambdas = derivation.multiplier_symbols
    motion = sum(
        (qd[i] * ((e.lhs - e.rhs) / grow) for i, e in enumerate(derivation.equations)), sympy.Integer(0)
    )  # = sum qd_i (E_i - Q_i - sum Lambda J), zero on the motion
    velocity_constraints = sum(
        (lam / grow * total_derivative(f, t, q, qd, qdd) for lam, f in zip(lambdas, system.constraints)), sympy.Integer(0)
    )  # = sum Lambda_k (J qd + df/dt), zero on the motion
    split = (
        -mu * sum((v * sympy.diff(system.lagrangian0, v) for v in qd), sympy.Integer(0))
        + sum((force * v for force, v in zip(system.forces, qd)), sympy.Integer(0))
        + energy.constraints_in_multipliers
        + energy.explicit_time
    )
    balance = direct - motion - velocity_constraints - split - remainder
    # the explicit-time part may be written on the constraint manifold (the slider-crank's holds the rod's
    # angle solved from its constraint): then the identity holds there, at any accelerations and multipliers
    assert vanishes(balance) or _vanishes_on_the_manifold(system_path, system, balance)


def _vanishes_on_the_manifold(path: Path, system, expr: sympy.Expr, points: int = 4) -> bool:
    """expr is zero at random states on the manifold, given by the minimal-coordinate chart of test_systems."""
    import random

    from test_systems import CHARTS

    chart = CHARTS[path.stem]
    t = system.time
    by_name = {parameter.name: parameter.symbol for parameter in system.parameters}
    minimal = sympy.symbols(f"s0:{len(chart.minimal)}", real=True)
    rates = sympy.symbols(f"v0:{len(chart.minimal)}", real=True)
    embedding = chart.embed(by_name, t, minimal)
    rng = random.Random(7)
    for _ in range(points):
        values: dict[sympy.Basic, float] = {parameter.symbol: parameter.value for parameter in system.parameters}
        values[t] = rng.uniform(0.1, 1.5)
        for symbol, name in zip(minimal, chart.minimal):
            low, high = chart.ranges.get(name, (0.3, 1.2))
            values[symbol] = rng.uniform(low, high)
        values.update({rate: rng.uniform(-1.0, 1.0) for rate in rates})
        state: dict[sympy.Basic, float] = {}
        for q, qd in zip(system.coordinates, system.velocities):
            position = embedding[q.name]
            velocity = sympy.diff(position, t) + sum((sympy.diff(position, s) * v for s, v in zip(minimal, rates)), sympy.Integer(0))
            state[q], state[qd] = float(position.subs(values)), float(velocity.subs(values))
        rest = {symbol: rng.uniform(-1.0, 1.0) for symbol in expr.free_symbols if symbol not in state and symbol not in values}
        value = complex(expr.subs({**values, **state, **rest}).evalf(30))
        if abs(value) > 1e-9:
            return False
    return True


# --- The paper's disk and the Caldirola-Kanai oscillator -------------------------------------------------


def test_oscillator_hamiltonian_is_caldirola_kanai_exactly() -> None:
    derivation = derive(load_system_text(OSCILLATOR))
    found = canonical(derivation)
    s = symbols_of(derivation)
    q, t, mu, m, k = s["q"], s["t"], s["mu"], s["m"], s["k"]
    p = sympy.Symbol("p_q", real=True)
    expected = sympy.exp(-mu * t) * p**2 / (2 * m) + sympy.exp(mu * t) * k * q**2 / 2
    transform = found.hamiltonian.transform
    assert transform.momentum_symbols == (p,)
    assert transform.hamiltonian == expected  # structurally, not only up to simplification
    (equation,) = transform.equations
    assert equation.coordinate_rate == sympy.exp(-mu * t) * p / m
    assert equation.momentum_rate == -sympy.exp(mu * t) * k * q
    # Without constraints the reduced system is the system itself.
    assert found.reduced.available and found.reduced.hamiltonian.hamiltonian == expected
    # The energy function h = exp(mu t) E, and dh/dt = -dL/dt = -mu L.
    assert vanishes(found.energy.energy_function - sympy.exp(mu * t) * (m * s["dot(q)"] ** 2 / 2 + k * q**2 / 2))
    assert vanishes(found.energy.energy_function_rate + mu * derivation.lagrangian)
    assert vanishes(found.energy.rate + mu * m * s["dot(q)"] ** 2)


def test_disk_momenta_and_hamiltonian_are_the_papers() -> None:
    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    found = canonical_of(str(SYSTEMS_DIR / "disk.yaml"))
    s = symbols_of(derivation)
    m, R, g, alpha, mu, t = s["m"], s["R"], s["g"], s["alpha"], s["mu"], s["t"]
    grow = sympy.exp(mu * t)
    transform = found.hamiltonian.transform
    # Equations 27 and 28: p_y = m dot(y) exp(mu t), p_theta = m R**2 dot(theta) exp(mu t) / 2.
    assert vanishes(transform.momenta[0] - m * s["dot(y)"] * grow)
    assert vanishes(transform.momenta[1] - m * R**2 * s["dot(theta)"] * grow / 2)
    p_y, p_theta = transform.momentum_symbols
    expected = sympy.exp(-mu * t) * (p_y**2 / (2 * m) + p_theta**2 / (m * R**2)) - grow * m * g * s["y"] * sympy.sin(alpha)
    assert vanishes(transform.hamiltonian - expected)
    # dot(p_theta) carries the constraint term lambda_1 df/dtheta = -R lambda_1.
    lam = derivation.multiplier_symbols[0]
    assert vanishes(transform.equations[1].momentum_rate + R * lam)
    assert vanishes(found.hamiltonian.multipliers[0] + m * g * sympy.sin(alpha) * grow / 3)


def test_disk_reduced_equation_is_equation_16() -> None:
    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    reduced = canonical_of(str(SYSTEMS_DIR / "disk.yaml")).reduced
    s = symbols_of(derivation)
    m, R, g, alpha, mu, t = s["m"], s["R"], s["g"], s["alpha"], s["mu"], s["t"]
    theta, theta_d, theta_dd = s["theta"], s["dot(theta)"], s["ddot(theta)"]
    assert reduced.available and reduced.independent == (theta,)
    assert reduced.dependent == {s["y"]: R * theta}
    (equation,) = reduced.equations
    equation16 = sympy.Rational(3, 2) * m * R**2 * (theta_dd + mu * theta_d) - m * g * R * sympy.sin(alpha)
    assert vanishes((equation.lhs - equation.rhs) - sympy.exp(mu * t) * equation16)
    assert vanishes(reduced.accelerations[0] - (sympy.Rational(2, 3) * g / R * sympy.sin(alpha) - mu * theta_d))
    p_theta = sympy.Symbol("p_theta", real=True)
    expected = sympy.exp(-mu * t) * p_theta**2 / (3 * m * R**2) - sympy.exp(mu * t) * m * g * R * theta * sympy.sin(alpha)
    assert vanishes(reduced.hamiltonian.hamiltonian - expected)
    assert not reduced.hamiltonian.hamiltonian.has(s["y"], s["dot(theta)"])


def test_pendulum_says_it_has_no_explicit_reduction() -> None:
    derivation = derived(str(SYSTEMS_DIR / "pendulum.yaml"))
    found = canonical_of(str(SYSTEMS_DIR / "pendulum.yaml"))
    assert not found.reduced.available
    assert found.reduced.lagrangian is None and found.reduced.hamiltonian is None and found.reduced.equations == ()
    assert "do not solve explicitly" in found.reduced.note and "branch" in found.reduced.note
    # The unreduced Hamiltonian still exists, with the multiplier in dot(p).
    x, _ = derivation.system.coordinates
    lam = derivation.multiplier_symbols[0]
    p_x_rate = found.hamiltonian.transform.equations[0].momentum_rate
    assert vanishes(p_x_rate - 2 * lam * x)


def test_singular_lagrangian_says_so() -> None:
    """A coordinate with no kinetic term, fixed by a constraint: no Hamiltonian in all coordinates, a reduced one."""
    text = """
name: massless-coordinate
coordinates: [x, s]
parameters: {m: 1.0, a: 2.0}
kinetic: m*dot(x)**2/2
potential: x**2/2
constraints:
  - s = a*t
"""
    derivation = derive(load_system_text(text))
    found = canonical(derivation)
    assert found.hamiltonian.transform is None and "singular" in found.hamiltonian.note
    assert found.reduced.available and found.reduced.hamiltonian is not None
    document = json.loads(render_derivation(dataclasses.replace(derivation, canonical=found)))
    assert document["hamiltonian"]["available"] is False and document["hamilton_equations"] == []
    assert document["reduced"]["hamiltonian"]["hamiltonian"] is not None


def test_numeric_mu_is_substituted() -> None:
    derivation = with_mu(derive(load_system_text(OSCILLATOR)), 0.5)
    found = canonical(derivation)
    s = symbols_of(derivation)
    p = sympy.Symbol("p_q", real=True)
    half = sympy.Rational(1, 2)
    expected = sympy.exp(-half * s["t"]) * p**2 / (2 * s["m"]) + sympy.exp(half * s["t"]) * s["k"] * s["q"] ** 2 / 2
    assert found.hamiltonian.transform.hamiltonian == expected
    assert not found.energy.rate.has(s["mu"])


# --- dE/dt against a numerical solution -------------------------------------------------------------------


def _along_path(derivation: Derivation, expr: sympy.Expr, times: np.ndarray, samples: dict[str, np.ndarray], mu: float) -> np.ndarray:
    """Evaluate an expression in (t, q, dot(q), lambda_k, parameters) along sampled values."""
    system = derivation.system
    values = {p.symbol: p.value for p in system.parameters}
    expr = sympy.sympify(expr).xreplace(values).xreplace({system.mu: mu})
    state = [system.time, *system.coordinates, *system.velocities, *derivation.multiplier_symbols]
    columns = [times] + [samples[s.name] for s in state[1:]]
    function = sympy.lambdify(state, expr, "numpy")
    return np.broadcast_to(np.asarray(function(*columns), dtype=float), times.shape)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["disk", "rotating-wire", "varying-length"])
def test_energy_rate_matches_a_numerical_solution(name: str) -> None:
    path = str(SYSTEMS_DIR / f"{name}.yaml")
    derivation = derived(path)
    energy = canonical_of(path).energy
    system = derivation.system
    mu = system.mu_value
    solution = solve(system, method="numeric", t_end=2.0, samples=2001, rtol=1e-11, atol=1e-12)
    times = np.array(solution.times)
    samples = {key: np.array(value) for key, value in solution.samples.items()}
    step = times[1] - times[0]
    for quantity, rate, parts in (
        (energy.energy, energy.rate, (energy.dissipation, energy.forces, energy.constraints, energy.explicit_time, energy.remainder)),
        (
            energy.energy_function,
            energy.energy_function_rate,
            (energy.energy_function_explicit_time, energy.energy_function_forces, energy.energy_function_constraints),
        ),
    ):
        value = _along_path(derivation, quantity, times, samples, mu)
        # Fourth-order central differences at interior samples: truncation error ~ step**4 * d5E/dt5 / 30.
        finite_difference = (value[:-4] - 8 * value[1:-3] + 8 * value[3:-1] - value[4:]) / (12 * step)
        predicted = _along_path(derivation, rate, times, samples, mu)[2:-2]
        scale = np.abs(predicted).max()
        assert scale > 1e-3  # the balance is not trivially 0 = 0
        assert np.abs(finite_difference - predicted).max() < 1e-5 * scale + 1e-9
        parts_sum = sum(_along_path(derivation, part, times, samples, mu) for part in parts)[2:-2]
        assert np.allclose(parts_sum, predicted, rtol=1e-9, atol=1e-12)
    # The constraint power from the solver's own multipliers equals the one from the derived multipliers.
    from_solver = _along_path(derivation, energy.constraints_in_multipliers, times, samples, mu)
    derived_power = _along_path(derivation, energy.constraints, times, samples, mu)
    assert np.allclose(from_solver, derived_power, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(derived_power).max()))
    if name != "disk":  # the time-dependent constraints do work
        assert np.abs(derived_power).max() > 1e-3


# --- JSON ---------------------------------------------------------------------------------------------------


def test_json_keys_and_shapes() -> None:
    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    document = json.loads(render_derivation(dataclasses.replace(derivation, canonical=canonical_of(str(SYSTEMS_DIR / "disk.yaml")))))
    hamiltonian = document["hamiltonian"]
    assert hamiltonian["available"] is True
    assert list(hamiltonian["momenta"]) == ["p_y", "p_theta"]
    assert list(hamiltonian["velocities"]) == ["dot(y)", "dot(theta)"]
    assert list(hamiltonian["multipliers"]) == ["lambda_1"]
    assert [e["momentum"] for e in document["hamilton_equations"]] == ["p_y", "p_theta"]
    assert set(document["hamilton_equations"][0]) == {"coordinate", "momentum", "dot_coordinate", "dot_momentum"}
    reduced = document["reduced"]
    assert reduced["available"] is True and reduced["independent"] == ["theta"] and reduced["dependent"] == {"y": "R*theta"}
    assert list(reduced["accelerations"]) == ["theta"] and list(reduced["hamiltonian"]["momenta"]) == ["p_theta"]
    energy = document["energy"]
    assert set(energy["rate"]) == {"dissipation", "forces", "constraints", "constraints_in_multipliers", "explicit_time", "remainder", "total"}
    assert set(energy["energy_function_rate"]) == {"explicit_time", "forces", "constraints", "total"}
    # Every expression reads back (sympify of holocon's own output) to the same expression.
    locals_ = {name: sympy.Symbol(name, real=True) for name in ("m", "R", "g", "alpha", "mu", "t", "y", "theta", "p_y", "p_theta", "lambda_1")}
    back = sympy.sympify(hamiltonian["hamiltonian"], locals=locals_)
    assert vanishes(back - canonical_of(str(SYSTEMS_DIR / "disk.yaml")).hamiltonian.transform.hamiltonian)
    assert "dot(theta)" in reduced["equations"][0]["lhs"] and "ddot(theta)" in reduced["equations"][0]["lhs"]


def test_json_of_a_non_reducible_system() -> None:
    path = str(SYSTEMS_DIR / "pendulum.yaml")
    document = json.loads(render_derivation(dataclasses.replace(derived(path), canonical=canonical_of(path))))
    reduced = document["reduced"]
    assert reduced["available"] is False and "do not solve explicitly" in reduced["note"]
    assert reduced["lagrangian"] is None and reduced["hamiltonian"] is None and reduced["equations"] == []
    assert reduced["dependent"] == {}


# --- The command line -----------------------------------------------------------------------------------------


def _holocon(*arguments: str) -> subprocess.CompletedProcess:
    return run_holocon(*arguments, text=True)


def _read_back(text: str) -> sympy.Expr:
    """holocon's own text output as sympy (ddot/dot names first, so that the plain names stay symbols)."""
    for kind in ("ddot", "dot"):
        text = re.sub(rf"\b{kind}\((\w+)\)", rf"\1_{kind}", text)
    return sympy.sympify(text, locals={name: sympy.Symbol(name) for name in ("R", "m", "g", "alpha", "mu", "t", "theta", "p_theta", "E")})


@pytest.mark.slow
def test_cli_prints_equation_16_and_the_reduced_hamiltonian() -> None:
    result = _holocon("derive", str(SYSTEMS_DIR / "disk.yaml"), "--section", "reduced", "--section", "hamiltonian", "--no-cache")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.index("Reduced system") < out.index("Hamiltonian H(q, p, t)")
    assert "Energy balance" not in out and "Accelerations" not in out  # only the chosen sections
    lines = [line.strip() for line in out.splitlines()]
    (equation,) = [line for line in lines if line.startswith("theta:") and "ddot(theta)" in line]
    lhs, rhs = equation.removeprefix("theta:").split(" = ")
    R, m, g, alpha, mu, t = sympy.symbols("R m g alpha mu t")
    theta, theta_d, theta_dd = sympy.symbols("theta theta_dot theta_ddot")
    equation16 = sympy.Rational(3, 2) * m * R**2 * (theta_dd + mu * theta_d) - m * g * R * sympy.sin(alpha)
    assert vanishes(_read_back(lhs) - _read_back(rhs) - sympy.exp(mu * t) * equation16)
    (hamiltonian,) = [line for line in lines if line.startswith("H_red [J] = ")]
    p_theta = sympy.Symbol("p_theta")
    expected = sympy.exp(-mu * t) * p_theta**2 / (3 * m * R**2) - sympy.exp(mu * t) * m * g * R * theta * sympy.sin(alpha)
    assert vanishes(_read_back(hamiltonian.removeprefix("H_red [J] = ")) - expected)


@pytest.mark.slow
def test_cli_json_carries_the_canonical_keys_and_refuses_sections() -> None:
    result = _holocon("derive", str(SYSTEMS_DIR / "rotating-wire.yaml"), "--format", "json", "--no-cache")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert {"hamiltonian", "hamilton_equations", "reduced", "energy"} <= set(document)
    assert document["reduced"]["dependent"] == {"phi": "omega*t"}
    assert document["energy"]["rate"]["constraints"] != "0"  # the wire does work on the bead
    refused = _holocon("derive", str(SYSTEMS_DIR / "disk.yaml"), "--format", "json", "--section", "energy", "--no-cache")
    assert refused.returncode == 2 and "--section" in refused.stderr
    unknown = _holocon("derive", str(SYSTEMS_DIR / "disk.yaml"), "--section", "hamiltonain", "--no-cache")
    assert unknown.returncode == 2 and "hamiltonian" in unknown.stderr


# --- Lagrangians with velocity-linear terms --------------------------------------------------------------------


def test_magnetic_lagrangian_momenta_have_the_linear_term() -> None:
    """L0 = m v**2/2 + B (x dot(y) - y dot(x))/2 (given as `lagrangian`): p = exp(mu t)(m v + A), E is h0."""
    text = """
name: charge-in-field
coordinates: [x, y]
parameters: {m: 1.0, B: 0.5}
lagrangian: m*(dot(x)**2 + dot(y)**2)/2 + B*(x*dot(y) - y*dot(x))/2
"""
    derivation = derive(load_system_text(text))
    found = canonical(derivation)
    s = symbols_of(derivation)
    m, B, mu, t, x, y = s["m"], s["B"], s["mu"], s["t"], s["x"], s["y"]
    p_x, p_y = found.hamiltonian.transform.momentum_symbols
    grow = sympy.exp(mu * t)
    expected = ((p_x + grow * B * y / 2) ** 2 + (p_y - grow * B * x / 2) ** 2) / (2 * m * grow)
    assert vanishes(found.hamiltonian.transform.hamiltonian - expected)
    assert found.energy.kinetic is None and "energy function" in found.energy.source
    assert found.energy.remainder == 0
    # E = h0 = m v**2/2; its rate from the derived accelerations is the mu part -mu dot(q).p0 (p0 includes the field term).
    system = derivation.system
    assert vanishes(found.energy.energy - m * (s["dot(x)"] ** 2 + s["dot(y)"] ** 2) / 2)
    direct = total_derivative(found.energy.energy, t, system.coordinates, system.velocities, system.accelerations)
    direct = direct.xreplace(dict(zip(system.accelerations, derivation.accelerations)))
    assert vanishes(found.energy.rate - direct)
    assert vanishes(found.energy.dissipation + mu * (m * (s["dot(x)"] ** 2 + s["dot(y)"] ** 2) + B * (x * s["dot(y)"] - y * s["dot(x)"]) / 2))


def test_energy_rate_when_t_is_not_quadratic() -> None:
    """T = m (dot(x) - u)**2/2 (a moving frame): E = T + V differs from h0 and the remainder makes up the rate."""
    text = """
name: moving-frame
coordinates: [x]
parameters: {m: 1.0, k: 3.0, u: 0.7}
kinetic: m*(dot(x) - u)**2/2
potential: k*x**2/2
"""
    derivation = derive(load_system_text(text))
    energy = canonical(derivation).energy
    system = derivation.system
    assert energy.remainder != 0
    direct = total_derivative(energy.energy, system.time, system.coordinates, system.velocities, system.accelerations)
    direct = direct.xreplace(dict(zip(system.accelerations, derivation.accelerations)))
    assert vanishes(energy.rate - direct)


def test_mass_matrix_form_keeps_the_multipliers_symbolic() -> None:
    """With accelerations and multipliers left implicit, the constraint power is written in lambda_k, never dropped."""
    derivation = derive(derived(str(SYSTEMS_DIR / "rotating-wire.yaml")).system, explicit=False)
    assert derivation.form == "mass_matrix" and derivation.multipliers == ()
    energy = canonical(derivation).energy
    lam = derivation.multiplier_symbols[0]
    assert energy.constraints.has(lam) and vanishes(energy.constraints - energy.constraints_in_multipliers)
    assert vanishes(energy.rate - energy.dissipation - energy.constraints)


# --- bounded effort: a part that does not finish is unavailable, never a failure ---------------------------


def test_parts_past_their_bound_are_unavailable_with_a_note_in_every_format() -> None:
    from holocon.render import latex, text

    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    part = canonical(derivation, seconds=1e-4)  # far less than any part needs
    assert part.hamiltonian.transform is None and "--unbounded" in part.hamiltonian.note
    assert not part.reduced.available and "did not finish within its effort bound" in part.reduced.note
    assert not part.energy.available and part.energy.energy is None and "--unbounded" in part.energy.note
    bounded = dataclasses.replace(derivation, canonical=part)
    document = json.loads(render_derivation(bounded))
    for key in ("hamiltonian", "reduced", "energy"):
        assert document[key]["available"] is False, key
        assert "not available" in document[key]["note"] and "--unbounded" in document[key]["note"], key
    assert document["energy"]["rate"] is None and document["hamilton_equations"] == []
    assert document["accelerations"]  # the equations of motion are unaffected
    report = " ".join(text.render_derivation(bounded, styled=False).split())
    assert report.count("did not finish within its effort bound of 0.0001 s") == 3
    fragment = " ".join(latex.render_derivation(bounded).split())
    assert fragment.count("did not finish within its effort bound") == 3


def test_effort_bound_keeps_the_files_time_limit() -> None:
    """Inside the --timeout alarm, a section bound re-arms the outer alarm with what is left of it."""
    import signal
    import time

    from holocon.budget import time_limit
    from holocon.symbolic.calculus import within

    with time_limit(30):
        with within(0.05) as bound:
            started = time.monotonic()
            while time.monotonic() - started < 1:
                pass
        left = signal.getitimer(signal.ITIMER_REAL)[0]
    assert not bound.finished
    assert 28 < left < 30
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0  # and the file's limit is gone after it


@pytest.mark.slow
def test_unbounded_option_computes_every_part() -> None:
    result = _holocon("derive", "disk", "--format", "json", "--no-cache", "--unbounded")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["hamiltonian"]["available"] and document["reduced"]["available"] and document["energy"]["available"]
    assert document["energy"]["note"] == "" and document["form_note"] == ""
