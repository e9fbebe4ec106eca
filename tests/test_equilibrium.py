"""The equilibrium search: damped Newton where plain Newton fails, and singular charts reported as such."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy
from helpers import run_holocon

from holocon.analysis import linearize as engine
from holocon.analysis.linearize import LinearizeError, linearize, prepare
from holocon.io.load import load_system

HERE = Path(__file__).resolve().parent / "systems"
CHAIN = HERE / "spring-chain.yaml"
TOP = HERE / "euler-top.yaml"
FORCED = HERE / "forced-oscillator.yaml"


# ------------------------------------------------------------------------------- the damped Newton


def test_damped_newton_converges_where_the_full_step_overshoots():
    # arctan from x0 = 3: Newton's full step lands at -9.5, then further out each time (a textbook divergence)
    x, _r, ok = engine._damped_newton(
        lambda x: (np.arctan(x), np.array([[1 / (1 + x[0] ** 2)]]), np.eye(1)), lambda x, basis, step: x + step,
        np.array([3.0]), lambda r: abs(r[0]) < 1e-12)
    assert ok and abs(x[0]) < 1e-12
    full = 3.0 - math.atan(3.0) * (1 + 9.0)
    assert abs(full) > 3.0  # the undamped first step moves away


def test_damped_newton_does_not_claim_a_root_that_is_not_there():
    # x**2 + 1 has no real root: the search stalls at the minimum of |r| and says so
    _x, r, ok = engine._damped_newton(
        lambda x: (x ** 2 + 1, np.array([[2 * x[0]]]), np.eye(1)), lambda x, basis, step: x + step, np.array([0.7]),
        lambda r: abs(r[0]) < 1e-12)
    assert not ok and r[0] >= 1.0


def _chain_potential_gradient(result) -> np.ndarray:
    """dV/dtheta in the five rod angles (minimal coordinates, sympy), at the equilibrium holocon found."""
    theta = sympy.symbols("theta1:6")
    m, l, k, g = 1.0, 1.0, 40.0, 9.81
    x = y = sympy.Integer(0)
    potential = sympy.Integer(0)
    for i, angle in enumerate(theta, start=1):
        x, y = x + l * sympy.sin(angle), y - l * sympy.cos(angle)
        potential += m * g * y + k * (x - i * l) ** 2 / 2
    q = result.equilibrium
    angles, previous = {}, (0.0, 0.0)
    for i, angle in enumerate(theta, start=1):
        dx, dy = q[f"x{i}"] - previous[0], q[f"y{i}"] - previous[1]
        angles[angle] = math.atan2(dx, -dy)
        previous = (q[f"x{i}"], q[f"y{i}"])
    return np.array([float(sympy.diff(potential, angle).subs(angles)) for angle in theta])


@pytest.mark.slow
def test_spring_chain_converges_from_the_files_state_to_a_true_equilibrium():
    system = load_system(str(CHAIN))
    ready = prepare(system)
    result = linearize(system, prepared=ready)
    # the file's state is far away: plain Newton stops with a residual of order 10 (see the file's description)
    assert dict(result.start)["x4"] == pytest.approx(0.6) and dict(result.start)["y5"] == pytest.approx(-1.4)
    assert result.residual < 1e-8
    q = result.equilibrium
    previous = (0.0, 0.0)
    for i in range(1, 6):  # the rods keep their length
        assert math.hypot(q[f"x{i}"] - previous[0], q[f"y{i}"] - previous[1]) == pytest.approx(1.0, abs=1e-12)
        previous = (q[f"x{i}"], q[f"y{i}"])
    # independent check: the potential is stationary in the rod angles (the constraint manifold's own chart)
    assert np.abs(_chain_potential_gradient(result)).max() < 1e-8
    assert result.verdict == "stable" and min(result.omega_squared) > 0
    assert q["x5"] == pytest.approx(4.43005, abs=1e-5) and q["y5"] == pytest.approx(-2.2996, abs=1e-4)


@pytest.mark.slow
def test_spring_chain_on_the_command_line():
    done = run_holocon("linearize", str(CHAIN), "--no-cache", text=True)
    assert done.returncode == 0, done.stderr
    assert "  x5 = 4.43005\n  y5 = -2.2996\n" in done.stdout and "Traceback" not in done.stderr


# ----------------------------------------------------------------------------------- singular charts

TOP_MESSAGE = (
    "error: the coordinates are singular at theta = 0, phi = 0, psi = 0: the mass matrix has rank 2 of 3 there: the motion"
    " dot(phi) = 1, dot(psi) = -1 carries no kinetic energy, so the accelerations of phi, psi cannot be solved for (they are"
    " regular where theta != 0)\n"
    "  hint: describe the system in coordinates that are regular at this point (another chart: angles measured from another"
    " axis, or Cartesian coordinates with constraints), or look for another point with --about\n"
)


def test_heavy_top_at_theta_zero_reports_a_singular_chart():
    done = run_holocon("linearize", str(TOP), "--no-cache", text=True)
    assert done.returncode == 1
    assert done.stderr == f"{TOP}: {TOP_MESSAGE}"
    assert done.stdout == "" and "internal error" not in done.stderr and "Traceback" not in done.stderr


def test_heavy_top_upright_is_singular_too_and_names_that_point():
    system = load_system(str(TOP))
    with pytest.raises(LinearizeError) as caught:
        linearize(system, about={"theta": 3.0})  # Newton walks to theta = pi, the other pole of the chart
    assert caught.value.message.startswith("the coordinates are singular at theta = 3.14159, phi = 0, psi = 0:")
    assert "dot(phi) = 1, dot(psi) = 1 carries no kinetic energy" in caught.value.message
    assert "`about`" in caught.value.hint


def test_heavy_top_away_from_the_poles_is_not_singular():
    # tilted, the top is not at rest (gravity's torque): the search goes to a pole, so check the mass matrix directly
    system = load_system(str(TOP))
    ready = prepare(system)
    reduced = ready.reduced
    assert reduced is not None
    p = np.array([1.0, 0.2, 0.05, 0.02, 9.81])
    mass = np.asarray(reduced.matrices(np.array([0.4, 0.0, 0.0]), 0.0, 0.0, p)[0], dtype=float)
    assert np.linalg.matrix_rank(mass) == 3


def test_singular_mass_from_the_parameters_is_not_blamed_on_the_chart():
    system = load_system(str(FORCED))
    with pytest.raises(LinearizeError) as caught:
        linearize(system, parameters={"m": 0.0, "w": 1.5}, floquet=True)
    assert caught.value.message == (
        "the mass matrix is singular at x = 0 and nearby for the parameter values m = 0, k = 4, F = 0.5, w = 1.5: the mass"
        " matrix has rank 0 of 1 there: the motion dot(x) = 1 carries no kinetic energy, so the accelerations of x cannot be"
        " solved for")
    assert caught.value.hint == "check the masses and moments of inertia (`parameters`): every coordinate needs kinetic energy"
