"""The derivation engine: the paper's disk exactly (equations 11-16, 22-28), then the engine's features."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import sympy
from conftest import SYSTEM_FILES, SYSTEMS_DIR, derived, loaded

from holocon.errors import DerivationError
from holocon.io.load import load_system_text
from holocon.symbolic.calculus import derivative_matrix, total_derivative
from holocon.symbolic.derive import (
    GenericValues,
    Kinematics,
    choose_manifold,
    derive,
    generic_point,
    generic_rank,
    reduced_solve,
    solve_exactly,
    solve_schur_on_manifold,
    with_mu,
)
from holocon.symbolic.simplify import quick_cancel

DISK = str(SYSTEMS_DIR / "disk.yaml")


def _same(a: sympy.Expr, b: sympy.Expr) -> bool:
    """Symbolic equality after simplification."""
    return sympy.simplify(sympy.sympify(a) - sympy.sympify(b)) == 0


@pytest.fixture(scope="module")
def disk():
    """The disk's derivation and its symbols by name."""
    derivation = derived(DISK)
    system = derivation.system
    symbols = {symbol.name: symbol for symbol in (*system.coordinates, *system.velocities, *system.accelerations)}
    symbols |= {parameter.name: parameter.symbol for parameter in system.parameters}
    symbols |= {"t": system.time, "mu": system.mu, "lambda_1": derivation.multiplier_symbols[0]}
    return derivation, symbols


# --- the paper's disk ------------------------------------------------------------------------------


def test_disk_lagrangian_is_equation_9(disk) -> None:
    d, s = disk
    m, R, g, alpha, mu, t = s["m"], s["R"], s["g"], s["alpha"], s["mu"], s["t"]
    expected = (m * s["dot(y)"] ** 2 / 2 + m * R**2 * s["dot(theta)"] ** 2 / 4 + m * g * s["y"] * sympy.sin(alpha)) * sympy.exp(mu * t)
    assert _same(d.lagrangian, expected)
    assert d.system.constraints == (s["y"] - R * s["theta"],)  # equation 10


def test_disk_y_equation_is_equation_11(disk) -> None:
    d, s = disk
    m, g, alpha, mu, t = s["m"], s["g"], s["alpha"], s["mu"], s["t"]
    y_equation = d.equations[0]
    assert y_equation.coordinate == s["y"]
    assert _same(y_equation.lhs, (m * mu * s["dot(y)"] + m * s["ddot(y)"] - m * g * sympy.sin(alpha)) * sympy.exp(mu * t))
    assert y_equation.rhs == s["lambda_1"]


def test_disk_theta_equation_is_equation_15(disk) -> None:
    d, s = disk
    m, R, mu, t = s["m"], s["R"], s["mu"], s["t"]
    theta_equation = d.equations[1]
    assert theta_equation.coordinate == s["theta"]
    expected = (mu * m * R**2 * s["dot(theta)"] / 2 + m * R**2 * s["ddot(theta)"] / 2) * sympy.exp(mu * t)
    assert _same(theta_equation.lhs, expected)
    assert _same(theta_equation.rhs, -R * s["lambda_1"])


def test_eliminating_lambda_gives_equation_16(disk) -> None:
    d, s = disk
    m, R, g, alpha, mu, t = s["m"], s["R"], s["g"], s["alpha"], s["mu"], s["t"]
    y_eq, theta_eq = d.equations
    # R * (y-equation) + (theta-equation): the lambda terms cancel; then roll, y = R theta.
    combined_rhs = sympy.expand(R * y_eq.rhs + theta_eq.rhs)
    assert combined_rhs == 0
    rolling = {s["dot(y)"]: R * s["dot(theta)"], s["ddot(y)"]: R * s["ddot(theta)"]}
    combined = (R * y_eq.lhs + theta_eq.lhs).xreplace(rolling) * sympy.exp(-mu * t)
    equation_16 = sympy.Rational(3, 2) * m * R**2 * (s["ddot(theta)"] + mu * s["dot(theta)"]) - m * g * R * sympy.sin(alpha)
    assert _same(combined, equation_16)


def test_disk_accelerations_are_equations_22_23_exactly(disk) -> None:
    d, s = disk
    R, g, alpha, mu = s["R"], s["g"], s["alpha"], s["mu"]
    y_dd, theta_dd = d.accelerations
    assert _same(theta_dd, sympy.Rational(2, 3) * g / R * sympy.sin(alpha) - mu * s["dot(theta)"])
    assert _same(y_dd, sympy.Rational(2, 3) * g * sympy.sin(alpha) - R * mu * s["dot(theta)"])
    # Written on the manifold: dot(y) = R dot(theta) eliminated, no exp(mu t) left.
    assert d.independent == (s["theta"],)
    assert dict(d.dependent_velocities) == {s["dot(y)"]: R * s["dot(theta)"]}
    for acceleration in d.accelerations:
        assert not acceleration.has(s["dot(y)"], s["y"], sympy.exp)


def test_disk_multiplier_is_minus_a_third_of_m_g_sin_alpha(disk) -> None:
    d, s = disk
    m, g, alpha, mu, t = s["m"], s["g"], s["alpha"], s["mu"], s["t"]
    (lam,) = d.multipliers
    expected = -m * g * sympy.sin(alpha) * sympy.exp(mu * t) / 3
    assert sympy.expand(lam - expected) == 0  # equal as written, not only after simplify
    assert lam.free_symbols == {m, g, alpha, mu, t}  # no velocities, no coordinates
    forces = d.constraint_forces
    assert _same(forces[0], expected) and _same(forces[1], -s["R"] * expected)


def test_disk_mu_zero_limits_are_equations_24_26(disk) -> None:
    d, s = disk
    m, R, g, alpha = s["m"], s["R"], s["g"], s["alpha"]
    limit = d.mu_zero
    assert _same(limit.multipliers[0], -m * g * sympy.sin(alpha) / 3)  # (24)
    assert _same(limit.accelerations[1], sympy.Rational(2, 3) * g / R * sympy.sin(alpha))  # (25)
    assert _same(limit.accelerations[0], sympy.Rational(2, 3) * g * sympy.sin(alpha))  # (26)
    assert limit.agrees_with_natural_lagrangian is True


def test_disk_momenta_are_equations_27_28(disk) -> None:
    d, s = disk
    m, R, mu, t = s["m"], s["R"], s["mu"], s["t"]
    p_y, p_theta = d.momenta
    assert _same(p_y, m * s["dot(y)"] * sympy.exp(mu * t))
    assert _same(p_theta, m * R**2 * s["dot(theta)"] * sympy.exp(mu * t) / 2)


def test_disk_closed_form_solves_the_acceleration(disk) -> None:
    """NOTES.md's theta(t) = theta0 + c t/mu + (omega0 - c/mu)(1 - exp(-mu t))/mu solves theta'' = c - mu theta'."""
    d, s = disk
    R, g, alpha, mu, t = s["R"], s["g"], s["alpha"], s["mu"], s["t"]
    theta0, omega0 = sympy.symbols("theta0 omega0", real=True)
    c = sympy.Rational(2, 3) * g / R * sympy.sin(alpha)
    theta = theta0 + c * t / mu + (omega0 - c / mu) * (1 - sympy.exp(-mu * t)) / mu
    acceleration = d.accelerations[1].xreplace({s["dot(theta)"]: sympy.diff(theta, t)})
    assert _same(sympy.diff(theta, t, 2), acceleration)
    assert _same(theta.subs(t, 0), theta0) and _same(sympy.diff(theta, t).subs(t, 0), omega0)


def test_disk_with_numeric_mu(disk) -> None:
    d, s = disk
    fixed = with_mu(d, 0.1)
    assert fixed.mu == sympy.Rational(1, 10) and fixed.mu_value == pytest.approx(0.1)
    assert _same(fixed.accelerations[1], sympy.Rational(2, 3) * s["g"] / s["R"] * sympy.sin(s["alpha"]) - s["dot(theta)"] / 10)
    assert _same(fixed.multipliers[0], -s["m"] * s["g"] * sympy.sin(s["alpha"]) * sympy.exp(s["t"] / 10) / 3)
    assert d.mu_value is None
    for derivation in (fixed, derive(d.system, mu=0.1)):
        for expr in (*derivation.accelerations, *derivation.multipliers, *derivation.momenta, derivation.lagrangian):
            assert s["mu"] not in expr.free_symbols
    direct = derive(d.system, mu=0.1)
    for a, b in zip(direct.accelerations + direct.multipliers, fixed.accelerations + fixed.multipliers):
        assert _same(a, b)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "0.1"])
def test_with_mu_refuses_non_finite_numbers(disk, bad) -> None:
    d, _ = disk
    with pytest.raises(DerivationError, match="finite number"):
        with_mu(d, bad)


# --- the engine ------------------------------------------------------------------------------------


def _symbols(system) -> dict[str, sympy.Symbol]:
    found = {symbol.name: symbol for symbol in (*system.coordinates, *system.velocities, *system.accelerations)}
    return found | {p.name: p.symbol for p in system.parameters} | {"t": system.time, "mu": system.mu}


DRIVEN = """
name: driven-oscillator
coordinates: [x]
parameters: {m: 2.0, k: 3.0, F: 1.0, w: 1.5, c: 0.1}
mu: 0.2
kinetic: m*dot(x)**2/2
potential: k*x**2/2
forces:
  x: F*cos(w*t) - c*dot(x)
"""


def test_forces_enter_as_exp_mu_t_times_q() -> None:
    system = load_system_text(DRIVEN, "driven.yaml")
    d = derive(system)
    s = _symbols(system)
    x, xd, m, k, F, w, c, mu, t = (s[name] for name in ("x", "dot(x)", "m", "k", "F", "w", "c", "mu", "t"))
    force = F * sympy.cos(w * t) - c * xd
    (equation,) = d.equations
    assert _same(equation.rhs, sympy.exp(mu * t) * force)
    assert _same(equation.lhs, (m * s["ddot(x)"] + m * mu * xd + k * x) * sympy.exp(mu * t))
    assert _same(d.accelerations[0], (force - k * x) / m - mu * xd)
    assert d.multipliers == () and d.constraint_forces == (0,)


def test_forces_with_a_constraint_leave_the_multiplier_of_a_perpendicular_force() -> None:
    """Drag on the pendulum is perpendicular to the rod: lambda is the drag-free one."""
    with_drag = derived(str(SYSTEMS_DIR / "drag-pendulum.yaml"))
    plain = derived(str(SYSTEMS_DIR / "pendulum.yaml"))
    s = _symbols(with_drag.system)
    c, mu, t = s["c"], s["mu"], s["t"]
    x_eq, y_eq = with_drag.equations
    lam = with_drag.multiplier_symbols[0]
    assert _same(x_eq.rhs, sympy.exp(mu * t) * (-c * s["dot(x)"]) + 2 * s["x"] * lam)
    assert _same(y_eq.rhs, sympy.exp(mu * t) * (-c * s["dot(y)"]) + 2 * s["y"] * lam)
    # On the manifold (x dot(x) + y dot(y) = 0, x^2 + y^2 = l^2) the two multipliers are equal.
    difference = with_drag.multipliers[0] - plain.multipliers[0].xreplace(
        {plain.system.coordinates[i]: with_drag.system.coordinates[i] for i in range(2)}
        | {plain.system.velocities[i]: with_drag.system.velocities[i] for i in range(2)}
        | {p.symbol: s[p.name] for p in plain.system.parameters}
    )
    x, y, xd, l_ = s["x"], s["y"], s["dot(x)"], s["l"]
    phi, omega = sympy.symbols("phi omega", real=True)
    on_circle = {x: l_ * sympy.sin(phi), y: -l_ * sympy.cos(phi), xd: l_ * omega * sympy.cos(phi), s["dot(y)"]: l_ * omega * sympy.sin(phi)}
    assert sympy.simplify(difference.xreplace(on_circle)) == 0


def test_time_dependent_constraint_rotating_wire() -> None:
    d = derived(str(SYSTEMS_DIR / "rotating-wire.yaml"))
    s = _symbols(d.system)
    r, rd, m, omega, mu, t = s["r"], s["dot(r)"], s["m"], s["omega"], s["mu"], s["t"]
    assert d.system.constraints == (s["phi"] - omega * t,)
    assert dict(d.dependent_velocities) == {s["dot(phi)"]: omega}
    r_dd, phi_dd = d.accelerations
    assert _same(r_dd, r * omega**2 - mu * rd)
    assert phi_dd == 0
    # The torque the wire applies: d/dt(m r^2 omega) + mu m r^2 omega, times exp(mu t).
    assert _same(d.multipliers[0], m * (2 * r * rd * omega + mu * r**2 * omega) * sympy.exp(mu * t))
    assert d.mu_zero.agrees_with_natural_lagrangian


DEFINITIONS = """
name: pendulum-by-definitions
coordinates: [phi]
parameters: {m: 1.0, l: 1.0, g: 9.81, a: 0.1, nu: 5.0}
definitions:
  h: a*cos(nu*t)
  px: l*sin(phi)
  py: h - l*cos(phi)
  v2: dot(px)**2 + dot(py)**2
kinetic: m*v2/2
potential: m*g*py
"""


@pytest.mark.slow
def test_definitions_dot_is_the_total_derivative() -> None:
    """dot() of a definition is its total time derivative, through earlier definitions and explicit t."""
    system = load_system_text(DEFINITIONS, "definitions.yaml")
    s = _symbols(system)
    phi, phid, m, l_, g, a, nu, t = (s[name] for name in ("phi", "dot(phi)", "m", "l", "g", "a", "nu", "t"))
    px_dot = l_ * sympy.cos(phi) * phid
    py_dot = -a * nu * sympy.sin(nu * t) + l_ * sympy.sin(phi) * phid
    expected = m * (px_dot**2 + py_dot**2) / 2 - m * g * (a * sympy.cos(nu * t) - l_ * sympy.cos(phi))
    assert _same(system.lagrangian0, expected)
    names = {symbol.name for symbol in system.lagrangian0.free_symbols}
    assert not names & {"h", "px", "py", "v2"}, "outputs are written in coordinates, never in definitions"
    d = derive(system)
    # The pendulum with a vertically driven support, in its angle: the textbook result
    # (gravity g + h'' with h = a cos(nu t)) at mu = 0; for
    # mu != 0 the mu*dL0/dqdot term also carries the support's velocity, -m*l*a*nu*sin(nu t)*sin(phi).
    mu = s["mu"]
    want = -(g + sympy.diff(a * sympy.cos(nu * t), t, 2)) * sympy.sin(phi) / l_ - mu * phid + mu * a * nu * sympy.sin(nu * t) * sympy.sin(phi) / l_
    assert _same(d.accelerations[0], want)
    assert _same(d.mu_zero.accelerations[0], -(g + sympy.diff(a * sympy.cos(nu * t), t, 2)) * sympy.sin(phi) / l_)


SPHERICAL = """
name: spherical
coordinates: [x, y, z]
parameters: {m: 1.0, l: 1.0, g: 9.81}
kinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2
potential: m*g*z
constraints:
  - x**2 + y**2 + z**2 = l**2
"""

DISK_BY_Y = (SYSTEMS_DIR / "disk.yaml").read_text() + "independent: [y]\n"


@pytest.mark.slow
def test_independent_is_honoured() -> None:
    plain = derive(load_system_text(SPHERICAL, "spherical.yaml"))
    chosen = derive(load_system_text(SPHERICAL + "independent: [x, y]\n", "spherical.yaml"))
    s = _symbols(chosen.system)
    assert chosen.independent == (s["x"], s["y"])
    assert set(chosen.dependent_velocities) == {s["dot(z)"]}
    assert _same(chosen.dependent_velocities[s["dot(z)"]], -(s["x"] * s["dot(x)"] + s["y"] * s["dot(y)"]) / s["z"])
    for expr in (*chosen.accelerations, *chosen.multipliers):
        assert s["dot(z)"] not in expr.free_symbols
    assert plain.independent != chosen.independent or plain.dependent_velocities

    disk_y = derive(load_system_text(DISK_BY_Y, "disk.yaml"))
    d = _symbols(disk_y.system)
    assert disk_y.independent == (d["y"],)
    assert _same(disk_y.dependent_velocities[d["dot(theta)"]], d["dot(y)"] / d["R"])
    assert _same(disk_y.accelerations[0], sympy.Rational(2, 3) * d["g"] * sympy.sin(d["alpha"]) - d["mu"] * d["dot(y)"])
    for expr in disk_y.accelerations:
        assert d["dot(theta)"] not in expr.free_symbols


def test_agrees_with_natural_lagrangian_for_every_system(system_path: Path) -> None:
    d = derived(str(system_path))
    assert d.mu_zero.agrees_with_natural_lagrangian is True
    mu = d.system.mu
    rng = random.Random(system_path.stem)
    for limit, full in zip(d.mu_zero.accelerations + d.mu_zero.multipliers, d.accelerations + d.multipliers):
        assert mu not in limit.free_symbols
        # Equal as functions (tidy may pick a different trigonometric form): compare at random points.
        for _ in range(3):
            point = {symbol: sympy.Rational(rng.randint(1, 99), rng.randint(10, 60)) for symbol in full.free_symbols}
            assert abs(float((limit - full.subs(mu, 0)).xreplace(point).evalf(30))) < 1e-20


def test_every_system_is_documented(system_path: Path) -> None:
    """Issues 8 and 24: name, title, description, parameter descriptions and units, mu, initial values."""
    system = loaded(str(system_path))
    assert system.name and system.title and len(system.description) > 40
    for parameter in system.parameters:
        assert parameter.description, f"{parameter.name} has no description"
        assert parameter.unit, f"{parameter.name}: give its unit"
        assert parameter.value is not None
    assert "mu:" in system.text and system.mu_value > 0
    assert system.initial, "initial values for solve"


# --- the engine's cheap building blocks --------------------------------------------------------------

X, Y, Z = sympy.symbols("x y z", real=True)


@pytest.mark.slow
def test_generic_rank_of_blocks_matches_sympy_rank() -> None:
    """One evaluation of the matrix serves the rank of any block; a dependent row is found."""
    matrix = sympy.Matrix([
        [X, Y, sympy.sin(Z)],
        [2 * X, 2 * Y, 2 * sympy.sin(Z)],  # twice the first row
        [sympy.exp(X), sympy.cosh(Y) * Z, sympy.log(1 + X**2)],
    ])
    values = GenericValues.of(matrix)
    assert values.rows is not None
    assert values.rank() == 2 == matrix.rank(simplify=True)
    assert values.rank([0, 2], [0, 1]) == 2
    assert values.rank([0, 1], [0, 1, 2]) == 1
    assert values.rank([], [0]) == 0
    assert generic_rank(matrix) == 2


def test_generic_rank_falls_back_to_sympy_for_functions_without_a_cmath_twin() -> None:
    """sec, atan2, Abs and sign are evaluated by sympy: a matrix of them still gets its true rank."""
    matrix = sympy.Matrix([[sympy.sec(X), sympy.atan2(Y, X)], [sympy.Abs(X - 5) * sympy.sec(X), sympy.Abs(X - 5) * sympy.atan2(Y, X)]])
    assert generic_rank(matrix) == 1
    assert generic_rank(matrix.row_join(sympy.Matrix([sympy.sign(X - Y), 1]))) == 2


def test_generic_rank_moves_off_a_singular_point() -> None:
    """An entry infinite at the first pseudo-random point (1/(x - x0)) makes the test take another point.

    det = 1/(x - x0) is nonzero wherever it is defined, so the generic rank is 2 (sympy's own rank at the
    first point raised "Invalid NaN comparison" before).
    """
    x0 = generic_point({X, Y})[X]
    matrix = sympy.Matrix([[1 / (X - x0) + Y, 1], [Y, 1]])
    values = GenericValues.of(matrix)
    assert values.rows is not None and values.point[X] != x0
    assert values.rank() == 2 == generic_rank(matrix)


def test_derivative_matrix_is_the_jacobian() -> None:
    exprs = [X**2 * Y, sympy.sin(Z), sympy.Integer(3), X + Z]
    assert derivative_matrix(exprs, [X, Y, Z]) == sympy.Matrix(exprs).jacobian([X, Y, Z])


def test_total_derivative_at_rest_drops_the_acceleration_terms() -> None:
    t = sympy.Symbol("t", real=True)
    xd, xdd = sympy.symbols("xd xdd", real=True)
    expr = X**2 * xd + sympy.cos(t) * X
    full = total_derivative(expr, t, [X], [xd], [xdd])
    assert sympy.expand(full - (2 * X * xd**2 + X**2 * xdd - sympy.sin(t) * X + sympy.cos(t) * xd)) == 0
    assert sympy.expand(total_derivative(expr, t, [X], [xd], None) - full.subs(xdd, 0)) == 0


def test_generic_rank_of_what_cannot_be_evaluated_is_the_symbolic_rank() -> None:
    """No number comes out of an undefined function: the rank is then sympy's symbolic one."""
    f = sympy.Function("f")
    matrix = sympy.Matrix([[f(X), 1], [2 * f(X), 2]])
    assert GenericValues.of(matrix).rows is None
    assert generic_rank(matrix) == 1
    assert generic_rank(matrix.row_join(sympy.Matrix([f(Y), 0]))) == 2


@pytest.mark.parametrize("kinetic, potential", [
    ("(1 + mu)*m*dot(x)**2/2", "k*x**2/2"),  # mu in the mass matrix
    ("m*dot(x)**2/2", "(1 + mu)*k*x**2/2"),  # mu in the forcing only
])
def test_a_lagrangian_that_involves_mu_does_not_agree_with_its_natural_limit(kinetic: str, potential: str) -> None:
    """The mu -> 0 check compares the equations at mu = 0 with those of L0 itself: mu inside L0 breaks it."""
    text = f"name: mu-inside\ncoordinates: [x]\nparameters: {{m: 1.0, k: 2.0}}\nmu: 0.1\nkinetic: {kinetic}\npotential: {potential}\n"
    assert derive(load_system_text(text)).mu_zero.agrees_with_natural_lagrangian is False
    plain = text.replace("(1 + mu)*", "")
    assert derive(load_system_text(plain)).mu_zero.agrees_with_natural_lagrangian is True


# The shipped systems that take the reduced route, written out so that collecting the tests derives nothing (every
# worker collects them); the test after the next one checks that this is the list derive's choices give.
REDUCED_ROUTE_NAMES = (
    "atwood", "cone", "cylinders", "disk", "double-atwood", "helix", "hoop", "rotating-parabola", "rotating-wire",
    "slider-crank", "sphere", "spinning-hoop", "spring-incline", "varying-length", "yoyo",
)
REDUCED_ROUTE = [path for path in SYSTEM_FILES if path.stem in REDUCED_ROUTE_NAMES]


@pytest.mark.slow
@pytest.mark.parametrize("path", REDUCED_ROUTE, ids=[path.stem for path in REDUCED_ROUTE])
def test_reduced_route_equals_the_full_solve(path: Path) -> None:
    """The null-space route solves the same linear system: its accelerations and Lambda_k are the same rational functions.

    The system [M -J^T; J 0] [qdd; Lambda] = [b + Q; -c] has a unique solution (check_solvable), so the reduced
    route, solving only the (n - m) reduced equations, must give exactly what the full solve gives, before the
    results are rewritten on the manifold.
    """
    derivation = derived(str(path))
    system = derivation.system
    n, m = len(system.coordinates), len(system.constraints)
    mass, jacobian = derivation.mass_matrix, derivation.constraint_jacobian
    forcing, bias = sympy.Matrix(derivation.forcing), sympy.Matrix(derivation.constraint_bias)
    dependent = [i for i, q in enumerate(system.coordinates) if q not in derivation.independent]
    reduced = reduced_solve(mass, forcing, jacobian, bias, dependent)
    assert reduced.matrix.shape == (n - m, n - m)  # only the independent accelerations are solved for
    full = solve_exactly(mass, forcing, jacobian, bias, dependent, route="full")
    routed = solve_exactly(mass, forcing, jacobian, bias, dependent)
    assert len(full) == len(routed) == n + m
    for k, (a, b) in enumerate(zip(full, routed)):
        assert sympy.cancel(sympy.together(a - b)) == 0, f"unknown {k}: {a} != {b}"


def test_every_shipped_system_with_a_coordinate_free_block_takes_the_reduced_route() -> None:
    names = {path.stem for path in SYSTEM_FILES if derived(str(path)).dependent_velocities and derived(str(path)).form == "explicit"}
    assert names == set(REDUCED_ROUTE_NAMES)
    # linear in the dependent coordinates (rolling, pulleys, rotating wires), or the helix's y and x
    assert {"disk", "atwood", "double-atwood", "helix", "rotating-parabola", "yoyo", "cylinders"} <= names
    assert not names & {"pendulum", "double-pendulum", "spherical", "circling-pivot"}  # no coordinate-free block


def _double_pendulum_state(angles: tuple[float, float], rates: tuple[float, float], lengths: tuple[float, float]) -> dict:
    """Cartesian positions and velocities of the double pendulum's bobs from its angles (a point on the manifold)."""
    (a1, a2), (w1, w2), (l1, l2) = [tuple(sympy.Float(v, 30) for v in pair) for pair in (angles, rates, lengths)]
    x1, y1 = l1 * sympy.sin(a1), -l1 * sympy.cos(a1)
    vx1, vy1 = l1 * w1 * sympy.cos(a1), l1 * w1 * sympy.sin(a1)
    return {
        "x1": x1, "y1": y1, "x2": x1 + l2 * sympy.sin(a2), "y2": y1 - l2 * sympy.cos(a2),
        "dot(x1)": vx1, "dot(y1)": vy1, "dot(x2)": vx1 + l2 * w2 * sympy.cos(a2), "dot(y2)": vy1 + l2 * w2 * sympy.sin(a2),
    }


@pytest.mark.slow
def test_schur_route_on_the_manifold_equals_the_full_solve_there() -> None:
    """J M^-1 J^T and its right side reduced modulo the constraints before the solve: the same accelerations and
    Lambda_k as the full solve of the (n + m) system at points of the manifold (not off it: that is the point)."""
    derivation = derived(str(SYSTEMS_DIR / "double-pendulum.yaml"))
    system = derivation.system
    mass, jacobian = derivation.mass_matrix, derivation.constraint_jacobian
    forcing, bias = sympy.Matrix(derivation.forcing), sympy.Matrix(derivation.constraint_bias)
    manifold = choose_manifold(system, Kinematics.of(system), jacobian)
    schur = solve_schur_on_manifold(mass, forcing, jacobian, bias, manifold.polynomial_constraints, manifold.state)
    assert schur is not None
    routed = [value.as_expr() for value in schur.accelerations + schur.multipliers]
    full = solve_exactly(mass, forcing, jacobian, bias, None, route="full")
    names = {symbol.name: symbol for symbol in (*system.coordinates, *system.velocities)}
    parameters = {parameter.name: parameter.symbol for parameter in system.parameters}
    rng = random.Random(12)
    off_manifold = False
    for _ in range(4):
        lengths = (rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0))
        state = _double_pendulum_state((rng.uniform(-3, 3), rng.uniform(-3, 3)), (rng.uniform(-2, 2), rng.uniform(-2, 2)), lengths)
        point = {names[name]: value for name, value in state.items()}
        point |= {parameters["l1"]: lengths[0], parameters["l2"]: lengths[1], parameters["g"]: 9.81}
        point |= {parameters["m1"]: rng.uniform(0.5, 3), parameters["m2"]: rng.uniform(0.5, 3), system.mu: rng.uniform(0, 1)}
        for k, (a, b) in enumerate(zip(full, routed)):
            expected, value = complex(a.xreplace(point).evalf(30)), complex(b.xreplace(point).evalf(30))
            assert abs(value - expected) <= 1e-12 * (1 + abs(expected)), f"unknown {k}: {value} != {expected}"
        shifted = {symbol: value * 1.1 if symbol in (names["x2"], names["y2"]) else value for symbol, value in point.items()}
        off_manifold |= any(abs(complex((a - b).xreplace(shifted).evalf(30))) > 1e-6 for a, b in zip(full, routed))
    assert off_manifold  # the reduction used the constraints: the two differ where they do not hold


def test_the_schur_route_on_the_manifold_reduces_its_matrix_first() -> None:
    """4 (x1**2 + y1**2) m2 is 4 l1**2 m2 on the manifold, and the second rod's own square is l2**2: only the
    entry that couples the rods keeps coordinates, and the results lose the off-manifold terms (fewer operations)."""
    derivation = derived(str(SYSTEMS_DIR / "double-pendulum.yaml"))
    system = derivation.system
    symbols = {symbol.name: symbol for symbol in system.coordinates}
    parameters = {parameter.name: parameter.symbol for parameter in system.parameters}
    mass, jacobian = derivation.mass_matrix, derivation.constraint_jacobian
    forcing, bias = sympy.Matrix(derivation.forcing), sympy.Matrix(derivation.constraint_bias)
    manifold = choose_manifold(system, Kinematics.of(system), jacobian)
    schur = solve_schur_on_manifold(mass, forcing, jacobian, bias, manifold.polynomial_constraints, manifold.state)
    full = solve_exactly(mass, forcing, jacobian, bias, None, route="full")
    lam2 = schur.multipliers[1].as_expr()
    assert not lam2.has(system.mu)  # equal drag on both bobs does no work along the rod: mu drops out on the manifold
    assert sympy.count_ops(lam2) < sympy.count_ops(quick_cancel(full[5]))
    for k in range(2):  # the multipliers' denominator: l1, l2 and the coupling x1*x2 + y1*y2 only
        denominator = schur.multipliers[k].denom.as_expr()
        assert denominator.free_symbols <= {symbols["x1"], symbols["y1"], symbols["x2"], symbols["y2"], *parameters.values()}
        assert not sympy.Poly(denominator, symbols["x1"]).degree() > 2


def test_the_schur_route_on_the_manifold_leaves_functions_to_the_expression_route() -> None:
    x, y, t, m, w = sympy.symbols("x y t m omega")
    mass = sympy.diag(m, m)
    jacobian = sympy.Matrix([[2 * x, 2 * y], [1, -sympy.sin(w * t)]])
    assert solve_schur_on_manifold(mass, sympy.Matrix([0, -m]), jacobian, sympy.Matrix([0, 0]), (), (x, y)) is None


@pytest.mark.slow
def test_schur_route_equals_the_full_solve_for_the_cartesian_double_pendulum() -> None:
    """Point masses (diagonal M) with two rods: the Schur complement route gives the full solve's rational functions."""
    derivation = derived(str(SYSTEMS_DIR / "double-pendulum.yaml"))
    mass, jacobian = derivation.mass_matrix, derivation.constraint_jacobian
    forcing, bias = sympy.Matrix(derivation.forcing), sympy.Matrix(derivation.constraint_bias)
    assert mass.is_diagonal() and jacobian.rows == 2 and not derivation.dependent_velocities
    full = solve_exactly(mass, forcing, jacobian, bias, None, route="full")
    routed = solve_exactly(mass, forcing, jacobian, bias, None)
    assert len(full) == len(routed) == 6
    for k, (a, b) in enumerate(zip(full, routed)):
        assert quick_cancel(sympy.together(a - b)) == 0, f"unknown {k}"


RADICAL_SYSTEM = """
name: radicals
coordinates: [x, y]
parameters: {m: {value: 1.0}, g: {value: 9.8}, l: {value: 1.0}}
kinetic: m*(dot(x)**2 + dot(y)**2)/2 + sqrt(2)*m*dot(x)*dot(y)/pi
potential: g*m*y*sqrt(l)
constraints: ["y = x*sqrt(3)"]
"""
ROOT_OF_STATE_SYSTEM = """
name: bead-on-parabola-in-a-root-potential
coordinates: [x, y]
parameters: {m: {value: 1.0}, g: {value: 9.8}}
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: g*m*sqrt(x**2 + 1)
constraints: ["y = x**2"]
"""


def test_radicals_and_number_symbols_give_the_textbook_accelerations_and_multipliers() -> None:
    """sqrt(2)/pi, sqrt(3), sqrt(l) and sqrt(x**2 + 1) are left to sympy's own field conversion (their generators
    are Dummies there): the adjugate solve and the reduced route's sums over one denominator must put them back and
    keep every factor. Checked against the bead's minimal-coordinate equation and a numeric solve of the full system."""
    x0, xd0, value = sympy.Rational(3, 7), sympy.Rational(5, 11), sympy.Rational(7, 5)

    def at_point(derivation, y_of_x, yd_of) -> list[float]:
        x, y = derivation.system.coordinates
        xd, yd = derivation.system.velocities
        point = {x: x0, y: y_of_x(x0), xd: xd0, yd: yd_of(x0, xd0)}
        results = []
        for expr in (*derivation.accelerations, *derivation.multipliers):
            expr = expr.subs(point)
            expr = expr.subs({s: value for s in expr.free_symbols if s.name != "t"}).subs(derivation.system.time, 0)
            results.append(float(expr))
        return results

    # y = x**2: (1 + 4x^2) xdd = -4 x xd^2 - g x / sqrt(x^2 + 1) - mu (1 + 4x^2) xd
    bead = derive(load_system_text(ROOT_OF_STATE_SYSTEM))
    xdd = at_point(bead, lambda x: x**2, lambda x, xd: 2 * x * xd)[0]
    x, xd, g, mu = 3 / 7, 5 / 11, 1.4, 1.4
    assert xdd == pytest.approx((-4 * x * xd**2 - g * x / (x * x + 1) ** 0.5) / (1 + 4 * x * x) - mu * xd, rel=1e-12)

    # M qdd - J^T Lambda = forcing, J qdd = -c, solved numerically with the same numbers
    radicals = derive(load_system_text(RADICAL_SYSTEM))
    got = at_point(radicals, lambda x: x * sympy.sqrt(3), lambda x, xd: xd * sympy.sqrt(3))
    c, m, s3 = 2**0.5 / 3.141592653589793, 1.4, 3**0.5
    yd = xd * s3
    matrix = [[m, m * c, s3], [m * c, m, -1.0], [-s3, 1.0, 0.0]]
    rhs = [-mu * m * (xd + c * yd), -mu * m * (c * xd + yd) - g * m * 1.4**0.5, 0.0]
    expected = [float(v) for v in sympy.Matrix(matrix).solve(sympy.Matrix(rhs))]
    assert got == pytest.approx(expected, rel=1e-10)
