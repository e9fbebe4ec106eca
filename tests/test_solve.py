"""holocon.numeric.integrate against independent routes: the paper's closed form, the pendulum in its angle, the rotating wire."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy
from scipy.integrate import solve_ivp

from holocon.errors import SolveError, SystemFileError, UsageError
from holocon.io.load import load_system, load_system_text
from holocon.numeric.integrate import consistent_initial_state, solve
from holocon.numeric.model import build_numeric_model

DISK = load_system("disk")
PENDULUM = load_system("pendulum")
WIRE = load_system("rotating-wire")


def relative_error(numeric, exact) -> float:
    """Norm-wise: max |numeric - exact| / max |exact|."""
    numeric, exact = np.asarray(numeric), np.asarray(exact)
    return float(np.abs(numeric - exact).max() / np.abs(exact).max())


def disk_theta(t, mu, theta0, omega0, g=9.81, alpha=0.5235987755982988, R=0.5):
    """The paper's closed form (NOTES.md), written out by hand, and its mu = 0 limit."""
    c = 2 * g * math.sin(alpha) / (3 * R)
    t = np.asarray(t)
    if mu == 0:
        return theta0 + omega0 * t + c * t**2 / 2
    return theta0 + c * t / mu + (omega0 - c / mu) * (1 - np.exp(-mu * t)) / mu


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.0, 0.1, 0.5, 2.0])
def test_disk_numeric_matches_the_paper_closed_form(mu):
    initial = {"theta": 0.3, "dot(theta)": 1.2}
    numeric = solve(DISK, mu=mu, initial=initial, method="numeric")
    exact = disk_theta(numeric.times, mu, 0.3, 1.2)
    assert relative_error(numeric.samples["theta"], exact) < 1e-8
    assert relative_error(numeric.samples["y"], 0.5 * exact) < 1e-8
    later = np.asarray(numeric.times) >= 1.0  # pointwise too, away from the start where theta is small
    assert np.all(np.abs(np.asarray(numeric.samples["theta"])[later] / exact[later] - 1) < 1e-8)
    lam = -1.0 * 9.81 * math.sin(0.5235987755982988) / 3 * np.exp(mu * np.asarray(numeric.times))
    assert relative_error(numeric.samples["lambda_1"], lam) < 1e-9
    assert numeric.diagnostics["method"] == "DOP853"
    assert numeric.diagnostics["closed_form_max_relative_deviation"] < 1e-8


@pytest.mark.parametrize("mu", [0.0, 0.1])
def test_disk_closed_form_is_the_paper_formula(mu):
    solution = solve(DISK, mu=mu, initial={"theta": 0.3, "dot(theta)": 1.2})
    assert solution.diagnostics["method"] == "closed-form"
    t = sympy.Symbol("t", real=True)
    expressions = {name: expr for name, expr in solution.closed_form.items()}
    times = np.linspace(0, 10, 41)
    theta = sympy.lambdify(t, expressions["theta"])(times)
    assert relative_error(theta, disk_theta(times, mu, 0.3, 1.2)) < 1e-12
    assert sympy.simplify(expressions["y"] - expressions["theta"] / 2) == 0
    lam = np.broadcast_to(sympy.lambdify(t, expressions["lambda_1"])(times), times.shape)
    assert relative_error(lam, -9.81 * math.sin(0.5235987755982988) / 3 * np.exp(mu * times)) < 1e-12
    if mu == 0:
        assert not expressions["theta"].has(sympy.exp)  # the mu = 0 case is the parabola, not a 0/0
        assert solution.diagnostics["energy_relative_drift"] < 1e-12


def pendulum_by_angle(mu: float, theta0: float, t_end: float, times):
    """theta'' = -g/l sin(theta) - mu theta', integrated independently with tight tolerances."""
    g, l = 9.81, 1.0
    result = solve_ivp(
        lambda t, y: [y[1], -g / l * math.sin(y[0]) - mu * y[1]], (0, t_end), [theta0, 0.0],
        method="DOP853", rtol=1e-13, atol=1e-14, t_eval=times,
    )
    return result.y


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.0, 0.1])
def test_cartesian_pendulum_matches_the_angle_integration(mu):
    solution = solve(PENDULUM, mu=mu, t_end=10.0, samples=201)
    times = np.asarray(solution.times)
    theta, omega = pendulum_by_angle(mu, math.asin(0.5), 10.0, times)  # x = l sin(theta), y = -l cos(theta)
    assert np.abs(np.asarray(solution.samples["x"]) - np.sin(theta)).max() < 1e-7
    assert np.abs(np.asarray(solution.samples["y"]) + np.cos(theta)).max() < 1e-7
    assert np.abs(np.asarray(solution.samples["dot(x)"]) - np.cos(theta) * omega).max() < 1e-6
    # holocon: m xdd = 2 x Lambda, so lambda_1 = -T/(2 l) exp(mu t) with the rod tension T = m (l omega^2 + g cos(theta))
    tension = 1.0 * (1.0 * omega**2 + 9.81 * np.cos(theta))
    assert relative_error(solution.samples["lambda_1"], -tension / 2 * np.exp(mu * times)) < 1e-7
    assert solution.initial["y"] == pytest.approx(-math.sqrt(0.75), abs=1e-14)  # lowest potential energy
    assert any("lowest potential energy" in warning for warning in solution.warnings)


@pytest.mark.slow
def test_hundred_periods_residuals_and_energy():
    period = 2 * math.pi * math.sqrt(1.0 / 9.81) * 1.0174  # 30 degrees amplitude: K(sin 15 deg) correction
    solution = solve(PENDULUM, mu=0.0, t_end=100 * period, samples=101, method="numeric")
    d = solution.diagnostics
    assert d["max_constraint_residual"] < 1e-9
    assert d["max_velocity_constraint_residual"] < 1e-9
    assert d["energy_relative_drift"] < 1e-8
    x, y = np.asarray(solution.samples["x"]), np.asarray(solution.samples["y"])
    assert np.abs(x**2 + y**2 - 1).max() < 1e-12  # after projection
    assert d["rhs_evaluations"] > 1000


def wire_r(t, mu, omega, r0, v0):
    """r'' = omega^2 r - mu r': r = A exp(s1 t) + B exp(s2 t), s = (-mu +- sqrt(mu^2 + 4 omega^2))/2."""
    root = math.sqrt(mu**2 + 4 * omega**2)
    s1, s2 = (-mu + root) / 2, (-mu - root) / 2
    a = (v0 - s2 * r0) / (s1 - s2)
    b = r0 - a
    t = np.asarray(t)
    return a * np.exp(s1 * t) + b * np.exp(s2 * t), a * s1 * np.exp(s1 * t) + b * s2 * np.exp(s2 * t)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_time_dependent_constraint_rotating_wire(mu):
    initial = {"r": 0.1, "dot(r)": 0.05}
    numeric = solve(WIRE, mu=mu, initial=initial, t_end=3.0, method="numeric")
    closed = solve(WIRE, mu=mu, initial=initial, t_end=3.0)
    times = np.asarray(numeric.times)
    r, v = wire_r(times, mu, 2.0, 0.1, 0.05)
    for solution in (numeric, closed):
        assert relative_error(solution.samples["r"], r) < 1e-8
        assert relative_error(solution.samples["dot(r)"], v) < 1e-8
        assert np.abs(np.asarray(solution.samples["phi"]) - 2.0 * times).max() < 1e-9
        torque = 0.1 * 2.0 * r * (2 * v + mu * r) * np.exp(mu * times)  # d/dt(m r^2 phidot) + mu m r^2 phidot, times exp(mu t)
        assert relative_error(solution.samples["lambda_1"], torque) < 1e-7
    assert closed.diagnostics["method"] == "closed-form"
    assert closed.closed_form["r"].has(sympy.exp)
    assert numeric.initial["dot(phi)"] == pytest.approx(2.0)  # the dependent velocity from the moving constraint
    assert "energy_relative_drift" not in numeric.diagnostics  # the moving wire does work


@pytest.mark.slow
def test_atwood_closed_form_against_numeric():
    atwood = load_system("atwood")
    solution = solve(atwood, mu=0.05)
    assert solution.closed_form is not None and solution.diagnostics["closed_form_max_relative_deviation"] < 1e-8
    y1, y2 = np.asarray(solution.samples["y1"]), np.asarray(solution.samples["y2"])
    assert np.abs(y1 + y2 + 2.0).max() < 1e-9


def test_double_pendulum_numeric_only_and_consistent():
    solution = solve(load_system("double-pendulum"), t_end=3.0, samples=31)
    assert solution.closed_form is None and solution.diagnostics["method"] == "DOP853"
    assert solution.initial["y1"] == pytest.approx(-0.8) and solution.initial["y2"] == pytest.approx(-1.6)
    assert solution.diagnostics["max_constraint_residual"] < 1e-9


def test_initial_values_projected_when_rounded_refused_when_wrong():
    model = build_numeric_model(PENDULUM)
    p = np.array([1.0, 1.0, 9.81])
    state = consistent_initial_state(model, p, {"x": 0.5, "y": -0.866})
    assert abs(state.q @ state.q - 1) < 1e-13 and state.warnings and "projected" in state.warnings[0]
    with pytest.raises(UsageError, match="violate constraint 1"):
        consistent_initial_state(model, p, {"x": 0.5, "y": 0.5}, overrides=["y"])
    with pytest.raises(UsageError, match="is outside what constraint 1"):
        solve(PENDULUM, initial={"x": 2.0})


def test_file_initial_values_that_violate_the_constraint_are_a_file_error():
    text = PENDULUM.text.replace("  dot(x): 0", "  dot(x): 0\n  y: 0.3")
    with pytest.raises(SystemFileError, match="violate constraint 1") as caught:
        solve(load_system_text(text, "bad.yaml"))
    assert caught.value.position is not None and caught.value.position.file == "bad.yaml"


@pytest.mark.slow
def test_parameter_without_value_and_unknown_names():
    text = DISK.text.replace("g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}", "g: {unit: m/s^2}")
    system = load_system_text(text, "open.yaml")
    with pytest.raises(SystemFileError, match="parameter 'g' has no value"):
        solve(system)
    assert solve(system, parameters={"g": 9.81}, samples=3).samples["theta"][-1] > 0
    with pytest.raises(UsageError, match="no parameter 'G'") as caught:
        solve(DISK, parameters={"G": 1.0})
    assert caught.value.hint == "did you mean 'g'?"
    with pytest.raises(UsageError, match="no coordinate or velocity") as caught:
        solve(DISK, initial={"dot(theat)": 1.0})
    assert caught.value.hint == "did you mean 'dot(theta)'?"


def test_integration_failure_names_the_time():
    text = """
name: vanishing-mass
coordinates: [x]
kinetic: (1 - t)*dot(x)**2/2
potential: x**2/2
initial: {x: 1}
"""
    with pytest.raises(SolveError, match=r"integration failed at t = (1|0\.99\d*): "):
        solve(load_system_text(text, "vanishing.yaml"), t_end=2.0, method="numeric", rtol=1e-6, atol=1e-8)


def test_a_parameter_that_divides_by_zero_is_a_solve_error_not_an_internal_one():
    """Generated code on Python floats raises ZeroDivisionError where numpy would give inf: reported with the time."""
    text = """
name: zero-stiffness
coordinates: [x]
parameters:
  k: 0.0
kinetic: dot(x)**2/2
potential: x**2/(2*k)
initial: {x: 0.1, dot(x): 0}
"""
    with pytest.raises(SolveError, match=r"integration failed at t = 0: the equations of motion cannot be evaluated here \(float division by zero"):
        solve(load_system_text(text, "zero-stiffness.yaml"), method="numeric")


@pytest.mark.slow
def test_a_zero_divisor_in_the_affine_part_is_the_same_solve_error():
    """A long chain computes gravity's terms as coefficients once per solve: a zero divisor there is reported alike."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    from chain import chain_yaml

    text = chain_yaml(30).replace("parameters:\n", "parameters:\n  k: 0.0\n", 1).replace("potential: ", "potential: (1/k)*(", 1)
    text = text.replace("\nconstraints:", ")\nconstraints:", 1)
    system = load_system_text(text, "zero-chain.yaml")
    model = build_numeric_model(system)
    assert model.code.linear is not None
    with pytest.raises(SolveError, match=r"integration failed at t = 0: the equations of motion cannot be evaluated here \(float division by zero"):
        solve(system, model=model, method="numeric", t_end=0.1)


def test_closed_form_method_refused_without_one():
    with pytest.raises(SolveError, match="no closed form"):
        solve(PENDULUM, method="closed-form")


# --- stiffness, dense output ---------------------------------------------------------------------------

STIFF = """
name: stiff-spring-pendulum
title: Pendulum bob carrying a second mass on a very stiff damped spring
coordinates: [x1, y1, x2, y2]
parameters: {m1: 1.0, m2: 1.0, l: 1.0, L: 0.5, k: {K}, c: {C}, g: 9.81}
mu: 0
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: m1*g*y1 + m2*g*y2 + k*((x2 - x1)**2 + (y2 - y1 + L)**2)/2
constraints:
  - x1**2 + y1**2 = l**2
forces:
  x1: c*(dot(x2) - dot(x1))
  y1: c*(dot(y2) - dot(y1))
  x2: -c*(dot(x2) - dot(x1))
  y2: -c*(dot(y2) - dot(y1))
initial: {x1: 0.6, y1: -0.8, x2: 0.6, y2: -1.3}
"""


def stiff_system(k: str, c: str):
    return load_system_text(STIFF.replace("{K}", k).replace("{C}", c), "stiff.yaml")


@pytest.mark.slow
def test_a_stiff_spring_switches_to_lsoda_with_a_note_and_agrees_with_dop853():
    """k = 1e8 with critical damping: DOP853's step is held at its stability limit (h rho ~ 5.5), so auto goes on with LSODA."""
    system = stiff_system("100000000.0", "20000.0")
    model = build_numeric_model(system)
    auto = solve(system, t_end=0.5, samples=6, model=model)
    note = auto.diagnostics["stiffness_note"]
    assert auto.diagnostics["method"] == "DOP853+LSODA"
    assert "h*rho" in note and "continued with LSODA" in note
    explicit = solve(system, t_end=0.5, samples=6, model=model, integrator="DOP853")
    assert "stiffness_note" not in explicit.diagnostics
    assert explicit.diagnostics["rhs_evaluations"] > 4 * auto.diagnostics["rhs_evaluations"]
    for name in ("x1", "y1", "x2", "y2"):
        assert relative_error(auto.samples[name], explicit.samples[name]) < 1e-5
    assert auto.diagnostics["max_constraint_residual"] < 2e-8


@pytest.mark.slow
def test_an_undamped_stiff_spring_is_resolved_not_switched():
    """Without damping the fast mode is an oscillation that accuracy must follow: h rho ~ 1, so DOP853 stays."""
    system = stiff_system("1000000.0", "0")
    solution = solve(system, t_end=3.0, samples=4, rtol=1e-9, atol=1e-11)
    assert solution.diagnostics["method"] == "DOP853"
    assert "stiffness_note" not in solution.diagnostics


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["RK45", "Radau", "LSODA"])
def test_explicitly_chosen_integrators_agree_on_the_pendulum(integrator):
    reference = solve(PENDULUM, t_end=2.0, samples=5, method="numeric")
    other = solve(PENDULUM, t_end=2.0, samples=5, method="numeric", integrator=integrator, rtol=1e-9, atol=1e-11)
    assert other.diagnostics["method"] == integrator
    assert relative_error(other.samples["x"], reference.samples["x"]) < 1e-6
    with pytest.raises(UsageError, match="unknown integrator"):
        solve(PENDULUM, integrator="Euler")


def test_dense_points_lie_on_the_samples_curve():
    """Solution.dense comes from the dense output: at the sample times it matches the samples, in between the angle solution."""
    solution = solve(PENDULUM, t_end=2.0, samples=3, method="numeric", plot_points=401)
    dense = solution.dense
    assert len(dense["t"]) == 401 and set(solution.samples) <= set(dense)
    for i, t in enumerate(solution.times):
        j = int(np.argmin(np.abs(np.array(dense["t"]) - t)))
        assert dense["x"][j] == pytest.approx(solution.samples["x"][i], abs=1e-8)
    x, y = np.array(dense["x"]), np.array(dense["y"])
    assert np.abs(x**2 + y**2 - 1.0).max() < 1e-8  # on the rod between the samples too (l = 1)
    assert solve(PENDULUM, t_end=1.0, samples=3).dense == {}
