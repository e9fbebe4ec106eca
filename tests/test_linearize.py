"""holocon.analysis.linearize against independent routes: textbook formulas, minimal coordinates, sympy.physics.mechanics."""

from __future__ import annotations

import dataclasses
import functools
import math
import subprocess
import sys

import numpy as np
import pytest
import sympy
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

from holocon.analysis.linearize import Linearization, LinearizeError, floquet_sweep, linearize, prepare
from holocon.io.load import load_system, load_system_text
from tests.conftest import SYSTEM_FILES


@functools.cache
def prepared(name: str):
    """A shipped system's linearization pieces, generated once per session."""
    return prepare(load_system(name))


def run(name: str, **options) -> Linearization:
    ready = prepared(name)
    return linearize(ready.system, prepared=ready, **options)


def roots(mu: float, omega_squared: float) -> list[complex]:
    """The two eigenvalues of s'' + mu s' + omega**2 s = 0: -mu/2 +- sqrt(mu**2/4 - omega**2)."""
    root = complex(mu * mu / 4 - omega_squared) ** 0.5
    return [-mu / 2 + root, -mu / 2 - root]


def assert_same_eigenvalues(found, expected, tolerance=1e-9) -> None:
    """The same multiset of complex numbers: each expected value matched to its nearest unused found one."""
    left = list(found)
    assert len(left) == len(expected)
    scale = max(1.0, max(abs(v) for v in expected))
    for value in expected:
        nearest = min(left, key=lambda v: abs(v - value))
        assert abs(nearest - value) <= tolerance * scale, (found, expected)
        left.remove(nearest)


# ------------------------------------------------------------------------------ equilibria, chart route


def test_cartesian_pendulum_frequency_is_sqrt_g_over_l():
    result = run("pendulum", parameters={"l": 2.0, "m": 0.7}, mu=0.0)
    assert result.route == "chart" and result.independent == ("x",)
    assert result.equilibrium["x"] == pytest.approx(0.0, abs=1e-12)
    assert result.equilibrium["y"] == pytest.approx(-2.0, rel=1e-12)  # lowest potential: the bottom
    assert result.natural_frequencies[0] == pytest.approx(math.sqrt(9.81 / 2.0), rel=1e-12)
    assert result.mass_matrix[0][0] == pytest.approx(0.7, rel=1e-12)  # dy = 0 to first order: M = m in x
    assert result.stiffness_matrix[0][0] == pytest.approx(0.7 * 9.81 / 2.0, rel=1e-12)  # m g / l
    assert result.verdict == "marginal" and result.stable is None  # mu = 0: undamped
    assert "Lagrange-Dirichlet" in result.reason
    assert result.residual < 1e-12


def test_pendulum_inverted_is_unstable_with_the_textbook_growth_rate():
    result = run("pendulum", about={"x": 0.0, "y": 1.0}, mu=0.1)
    assert result.equilibrium["y"] == pytest.approx(1.0, rel=1e-12)
    assert result.omega_squared[0] == pytest.approx(-9.81, rel=1e-12)
    assert result.natural_frequencies == (None,)
    assert result.verdict == "unstable" and result.stable is False
    assert_same_eigenvalues(result.eigenvalues, roots(0.1, -9.81))


def test_newton_starts_from_the_file_initial_state_and_reports_it():
    result = run("pendulum")  # initial x = 0.5, y solved from the constraint (lowest potential)
    assert result.start["x"] == 0.5 and result.start["y"] == pytest.approx(-math.sqrt(0.75), rel=1e-12)
    assert result.equilibrium["x"] == pytest.approx(0.0, abs=1e-12)
    assert result.verdict == "stable" and result.stable is True  # the file's mu = 0.1


def test_cartesian_double_pendulum_against_the_angle_form():
    m1, m2, l1, l2, g = 1.5, 0.7, 1.2, 0.8, 9.81
    result = run("double-pendulum", parameters={"m1": m1, "m2": m2, "l1": l1, "l2": l2}, about={"x1": 0.01, "x2": -0.02}, mu=0.0)
    assert result.route == "chart" and result.independent == ("x1", "x2")
    # textbook small oscillations in the angles: M_a theta'' + K_a theta = 0
    mass_a = np.array([[(m1 + m2) * l1**2, m2 * l1 * l2], [m2 * l1 * l2, m2 * l2**2]])
    stiffness_a = np.diag([(m1 + m2) * g * l1, m2 * g * l2])
    expected = np.sqrt(eigh(stiffness_a, mass_a, eigvals_only=True))
    assert np.allclose(result.natural_frequencies, expected, rtol=1e-10)
    # and the matrices themselves: x1 = l1 theta1, x2 = l1 theta1 + l2 theta2 to first order, x = T theta
    T = np.array([[l1, 0.0], [l1, l2]])
    inverse = np.linalg.inv(T)
    assert np.allclose(result.mass_matrix, inverse.T @ mass_a @ inverse, rtol=1e-10, atol=1e-12)
    assert np.allclose(result.stiffness_matrix, inverse.T @ stiffness_a @ inverse, rtol=1e-10, atol=1e-12)


def test_sympy_lagranges_method_linearize_on_the_nonminimal_pendulum():
    # sympy's own test (test_linearize_pendulum_lagrange_nonminimal): gravity along N.x, q1 along it
    from sympy.physics.mechanics import LagrangesMethod, Lagrangian, Particle, Point, ReferenceFrame, dynamicsymbols

    q1, q2 = dynamicsymbols("q1:3")
    q1d, q2d = dynamicsymbols("q1:3", level=1)
    L, m, t = sympy.symbols("L, m, t")
    g = 9.8
    N = ReferenceFrame("N")
    pN = Point("N*")
    pN.set_vel(N, 0)
    P = pN.locatenew("P1", q1 * N.x + q2 * N.y)
    P.set_vel(N, P.pos_from(pN).dt(N))
    pP = Particle("pP", P, m)
    method = LagrangesMethod(Lagrangian(N, pP), [q1, q2], hol_coneqs=sympy.Matrix([q1**2 + q2**2 - L**2]),
                             forcelist=[(P, m * g * N.x)], frame=N)
    method.form_lagranges_equations()
    op_point = {q1: L, q2: 0, q1d: 0, q2d: 0, q1d.diff(t): 0, q2d.diff(t): 0}
    op_point.update(method.solve_multipliers(op_point=op_point))
    A, _, _ = method.linearize([q2], [q2d], [q1], [q1d], op_point=op_point, A_and_B=True)
    length = 1.7
    expected = np.array(A.subs(L, length).evalf(), dtype=float)

    system = load_system_text(
        "name: nonminimal\ncoordinates: [q1, q2]\nparameters:\n  m: 1.3\n  L: 1.7\n  g: 9.8\nmu: 0\n"
        "kinetic: m*(dot(q1)**2 + dot(q2)**2)/2\npotential: -m*g*q1\nconstraints:\n  - q1**2 + q2**2 = L**2\n",
        "nonminimal.yaml",
    )
    result = linearize(system, about={"q2": 0.0})
    assert result.independent == ("q2",) and result.equilibrium["q1"] == pytest.approx(length, rel=1e-12)
    assert np.allclose(result.state_matrix, expected, rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------------- reduced (symbolic) route


def test_disk_on_an_incline_has_no_equilibrium():
    with pytest.raises(LinearizeError) as caught:
        run("disk")
    message = caught.value.message
    assert "has no equilibrium" in message and "-R*g*m*sin(alpha)" in message and "do not involve the coordinates" in message


def test_spinning_hoop_bifurcates_at_omega_squared_g_over_r():
    R, g = 0.5, 9.81
    critical = math.sqrt(g / R)
    for omega in (0.6 * critical, 0.9 * critical):  # below: the bottom is the stable equilibrium
        bottom = run("spinning-hoop", about={"theta": 0.3}, parameters={"omega": omega}, mu=0.2)
        assert bottom.equilibrium["theta"] == pytest.approx(0.0, abs=1e-10)
        assert bottom.omega_squared[0] == pytest.approx(g / R - omega**2, rel=1e-10)
        assert bottom.verdict == "stable"
    for omega in (1.1 * critical, 2.0 * critical):  # above: the bottom is unstable, the bead sits off axis
        bottom = run("spinning-hoop", about={"theta": 0.0}, parameters={"omega": omega}, mu=0.2)
        assert bottom.verdict == "unstable" and bottom.omega_squared[0] == pytest.approx(g / R - omega**2, rel=1e-10)
        side = run("spinning-hoop", about={"theta": 1.2}, parameters={"omega": omega}, mu=0.2)
        assert math.cos(side.equilibrium["theta"]) == pytest.approx(g / (R * omega**2), rel=1e-10)
        assert side.omega_squared[0] == pytest.approx(omega**2 - g**2 / (R**2 * omega**2), rel=1e-9)
        assert side.verdict == "stable"
        assert side.velocities["phi"] == pytest.approx(omega, rel=1e-12)  # a relative equilibrium: the hoop turns
    # exactly: K at the bottom is m R (g - R omega**2), which changes sign at omega**2 = g/R
    symbols = {symbol.name: symbol for symbol in load_system("spinning-hoop").parameters and
               [p.symbol for p in load_system("spinning-hoop").parameters]}
    bottom = run("spinning-hoop", about={"theta": 0.0}, mu=0.2)
    m, R_, g_, omega_ = (symbols[name] for name in ("m", "R", "g", "omega"))
    assert sympy.simplify(bottom.symbolic["stiffness_matrix"][0, 0] - m * R_ * (g_ - R_ * omega_**2)) == 0
    assert sympy.simplify(bottom.symbolic["mass_matrix"][0, 0] - m * R_**2) == 0


def test_equilibria_are_refused_where_the_reduced_equations_depend_on_t():
    pulled = load_system_text(
        "name: pulled\ncoordinates: [r, phi]\nparameters:\n  m: 1\n  g: 9.81\n  v: 0.1\nmu: 0\n"
        "kinetic: m*(dot(r)**2 + r**2*dot(phi)**2)/2\npotential: -m*g*r*cos(phi)\nconstraints:\n  - r = 1 + v*t\n",
        "pulled.yaml",
    )
    with pytest.raises(LinearizeError, match="depend on t and not periodically"):
        linearize(pulled)
    with pytest.raises(LinearizeError, match="periodically") as caught:
        run("varying-length")
    assert "`floquet`" in caught.value.hint  # the library names its setting; the CLI shows --floquet
    with pytest.raises(LinearizeError, match="`floquet` needs periodic driving"):
        run("pendulum", floquet=True)


# ------------------------------------------------------------------------------------- the mu/2 rule

WITH_EQUILIBRIUM = {"caldirola-kanai", "cylinders", "double-pendulum", "drag-pendulum", "four-bar", "pendulum", "rotating-parabola",
                    "rotating-wire", "spherical", "spinning-hoop", "triangle"}
# the file's initial positions of the triangle over-determine it and miss its third side by 0.03: start from three of its coordinates
STARTS = {"triangle": {"x1": 0.0, "y1": 0.0, "x2": 0.8}}
PERIODIC = {"shaken-pendulum", "varying-length"}


def shipped_names() -> list[str]:
    return [path.stem for path in SYSTEM_FILES]


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_names())
def test_mu_over_two_rule_on_every_shipped_system_with_an_equilibrium(name):
    if name in PERIODIC:
        with pytest.raises(LinearizeError, match="periodically"):
            run(name)
        return
    try:
        natural = run(name, mu=0.0, about=STARTS.get(name))
    except LinearizeError as error:
        assert name not in WITH_EQUILIBRIUM, error.message
        assert "no equilibrium" in error.message
        return
    assert name in WITH_EQUILIBRIUM
    system = prepared(name).system
    drag = system.parameter_values.get("c", 0.0) / system.parameter_values["m"] if name == "drag-pendulum" else 0.0
    for mu in (0.0, 0.3, 9.0):  # 9: beyond 2 omega for the slow modes, overdamped
        result = run(name, mu=mu, about=dict(natural.equilibrium))
        expected = [value for w2 in natural.omega_squared for value in roots(mu + drag, w2)]
        assert_same_eigenvalues(result.eigenvalues, expected, tolerance=1e-7)


# ------------------------------------------------------------------------------------------- Floquet


def kapitza_multipliers(nu: float, mu: float, a: float = 0.05, l: float = 0.5, g: float = 9.81) -> np.ndarray:
    """Minimal coordinate: phi from the upward vertical, phi'' + mu phi' - (g + y_p'' + mu y_p')/l phi = 0, y_p = a cos(nu t)."""
    def rhs(t, y):
        forcing = (g - a * nu**2 * math.cos(nu * t) - mu * a * nu * math.sin(nu * t)) / l
        phi, dphi = y[:2], y[2:]
        return np.concatenate([dphi, forcing * phi - mu * dphi])

    period = 2 * math.pi / nu
    end = solve_ivp(rhs, (0, period), [1.0, 0.0, 0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    return np.linalg.eigvals(np.array([[end[0], end[1]], [end[2], end[3]]]))


INVERTED = {"x": 0.0, "y": 0.55}  # l + a at t = 0


@pytest.mark.parametrize("nu, mu", [(40.0, 0.0), (100.0, 0.0), (100.0, 0.5)])
def test_kapitza_multipliers_against_the_angle_equation(nu, mu):
    result = run("shaken-pendulum", about=INVERTED, parameters={"nu": nu}, mu=mu, floquet=True)
    assert result.route == "chart" and result.independent == ("x",)
    assert result.period == pytest.approx(2 * math.pi / nu, rel=1e-12)
    assert result.equilibrium["y"] == pytest.approx(0.55, rel=1e-9)
    expected = sorted(kapitza_multipliers(nu, mu), key=lambda v: (abs(v), v.imag))
    found = sorted(result.floquet_multipliers, key=lambda v: (abs(v), v.imag))
    assert np.allclose(found, expected, atol=1e-7), (found, expected)


@pytest.mark.slow
def test_kapitza_threshold_within_ten_percent_of_a2_w2_equal_2gl():
    ready = prepared("shaken-pendulum")

    def unstable(nu: float) -> bool:
        return linearize(ready.system, about=INVERTED, parameters={"nu": nu}, mu=0.0, floquet=True, prepared=ready).verdict == "unstable"

    low, high = 30.0, 120.0
    assert unstable(low) and not unstable(high)
    for _ in range(12):
        middle = (low + high) / 2
        low, high = (middle, high) if unstable(middle) else (low, middle)
    approximate = math.sqrt(2 * 9.81 * 0.5) / 0.05  # a**2 nu**2 = 2 g l
    assert abs(high / approximate - 1) < 0.10, (high, approximate)


def test_driven_length_pendulum_resonates_at_twice_the_natural_frequency():
    omega0 = math.sqrt(9.81)
    resonant = run("varying-length", about={"phi": 0.0}, mu=0.0, parameters={"nu": 2 * omega0}, floquet=True)
    off = run("varying-length", about={"phi": 0.0}, mu=0.0, parameters={"nu": 1.3 * omega0}, floquet=True)
    assert resonant.route == "reduced" and resonant.verdict == "unstable"
    assert off.verdict == "marginal"
    # at mu = 0 the reduced equation has no first-derivative term after r**2: det(monodromy) = (r(0)/r(T))**2 = 1
    assert abs(np.prod(resonant.floquet_multipliers) - 1) < 1e-8


def test_floquet_sweep_reuses_one_preparation():
    results = floquet_sweep(prepared("shaken-pendulum").system, "nu", [40.0, 100.0], about=INVERTED, mu=0.0,
                            prepared=prepared("shaken-pendulum"))
    assert [point.failed for point in results] == [False, False]
    assert [point.result.verdict for point in results] == ["unstable", "marginal"]
    assert [point.result.parameters["nu"] for point in results] == [40.0, 100.0] == [point.value for point in results]


# ------------------------------------------------------------------------------------------ the record


def test_record_is_frozen_and_import_holocon_stays_free_of_numpy():
    result = run("caldirola-kanai")
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.mu = 1.0  # type: ignore[misc]
    code = "import sys, holocon; assert 'numpy' not in sys.modules; f = holocon.linearize; assert callable(f); print(f.__module__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "holocon._api"


def test_about_names_must_be_coordinates():
    from holocon.errors import UsageError

    with pytest.raises(UsageError, match="give coordinates only"):
        run("pendulum", about={"dot(x)": 1.0})
    with pytest.raises(UsageError, match="has no coordinate 'X'") as caught:
        run("pendulum", about={"X": 1.0})
    assert "'x'" in caught.value.hint  # did you mean


CARTESIAN_VARYING_LENGTH = """\
name: varying-length-cartesian
coordinates: [x, y]
parameters:
  m: 1.0
  l0: 1.0
  epsilon: 0.1
  nu: 6.26
  g: 9.81
mu: 0.1
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = (l0*(1 + epsilon*sin(nu*t)))**2
"""


@pytest.mark.slow
@pytest.mark.parametrize("nu", [6.26, 4.0])
def test_floquet_chart_route_agrees_with_the_reduced_route(nu):
    # the length-driven pendulum in polar coordinates (r eliminated: reduced route) and in Cartesian ones (chart route)
    polar = run("varying-length", about={"phi": 0.0}, parameters={"nu": nu}, mu=0.1, floquet=True)
    cartesian = linearize(load_system_text(CARTESIAN_VARYING_LENGTH, "cartesian.yaml"), about={"x": 0.0, "y": -1.0},
                          parameters={"nu": nu}, floquet=True)
    assert polar.route == "reduced" and cartesian.route == "chart" and cartesian.independent == ("x",)
    assert cartesian.period == pytest.approx(polar.period, rel=1e-12)
    # x = r sin(phi): at phi = 0 the multipliers of (x, x') and (phi, phi') are the same (r(T) = r(0))
    assert_same_eigenvalues(cartesian.floquet_multipliers, polar.floquet_multipliers, tolerance=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name, about, parameters", [
    ("shaken-pendulum", INVERTED, {"nu": 100.0}),
    ("shaken-pendulum", INVERTED, {"nu": 40.0}),
    ("varying-length", {"phi": 0.0}, {}),
    ("circling-pivot", {"x": 0.1}, {"omega": 1.0}),
])
def test_liouville_det_of_the_monodromy_is_exp_minus_d_mu_t(name, about, parameters):
    # p = exp(mu t) dL0/dqdot makes the flow canonical (volume-preserving in q, p), so on a periodic orbit the
    # monodromy in (s, s') has det = exp(-d mu T), d the independent coordinates
    mu = 0.3
    result = run(name, about=about, parameters=parameters, mu=mu, floquet=True)
    d = len(result.independent)
    assert abs(np.prod(result.floquet_multipliers) - math.exp(-d * mu * result.period)) < 1e-8
