"""The reduction modulo time-dependent trigonometric constraints (holocon.symbolic.trig_reduction).

Checked against an independent route: the same Lagrange system M qdd - J^T lambda = b + Q, J qdd = -c that the
derivation stores, solved in mpmath at 30 digits at random points of the manifold (put there by mpmath's Newton),
must agree with the reduced explicit accelerations and multipliers; and the reduced form of an expression must
equal the expression itself at such points.
"""

from __future__ import annotations

import random

import mpmath
import pytest
import sympy
from helpers import REPO

from holocon.io.load import load_system
from holocon.model import Derivation, System
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import Kinematics, choose_manifold, derive
from holocon.symbolic.trig_reduction import MAX_DEGREE, groebner_within, trigonometric_reduction

DIGITS = 30
HOOP_BEAD = REPO / "tests" / "systems" / "checked" / "hoop-bead.yaml"


def _jacobian(system: System) -> sympy.Matrix:
    return sympy.Matrix([[sympy.diff(f, q) for q in system.coordinates] for f in system.constraints])


def _manifold_points(system: System, independent: tuple[sympy.Symbol, ...], count: int, seed: int) -> list[dict[sympy.Symbol, sympy.Expr]]:
    """States on the manifold at 30 digits: random t, independent q and velocities, the dependent ones by Newton."""
    rng = random.Random(seed)
    kin = Kinematics.of(system)
    parameters = {p.symbol: sympy.Float(p.value, DIGITS) for p in system.parameters}
    dependent = [q for q in system.coordinates if q not in independent]
    rates = [sympy.diff(f, system.time) for f in system.constraints]
    jacobian = _jacobian(system)
    points = []
    with mpmath.workdps(DIGITS + 5):
        while len(points) < count:
            point = {system.time: sympy.Float(rng.uniform(0.1, 2.0), DIGITS), system.mu: sympy.Float(rng.uniform(0.05, 0.4), DIGITS), **parameters}
            point.update({q: sympy.Float(rng.uniform(-0.3, 0.3), DIGITS) for q in independent})
            guess = [rng.uniform(-0.4, 0.4) for _ in dependent]
            equations = [sympy.lambdify(dependent, f.xreplace(point), "mpmath") for f in system.constraints]
            try:
                values = mpmath.findroot(lambda *v, fs=equations: [e(*v) for e in fs], guess)
            except (ValueError, ZeroDivisionError):
                continue
            values = values if isinstance(values, mpmath.matrix) else [values]
            point.update({q: sympy.Float(values[i], DIGITS) for i, q in enumerate(dependent)})
            free = {kin.qd[i]: sympy.Float(rng.uniform(-1, 1), DIGITS) for i, q in enumerate(system.coordinates) if q in independent}
            # J_dep qd_dep = -(J_ind qd_ind + df/dt), solved in mpmath (sympy.solve on Floats keeps 17 digits)
            point.update(free)
            unknown_columns = [i for i, q in enumerate(system.coordinates) if q not in independent]
            block = mpmath.matrix([[mpmath.mpf(str(jacobian[k, i].xreplace(point).evalf(DIGITS + 5))) for i in unknown_columns]
                                   for k in range(jacobian.rows)])
            known = sum((jacobian[:, i] * kin.qd[i] for i in range(len(kin.qd)) if i not in unknown_columns), sympy.zeros(jacobian.rows, 1))
            rhs = mpmath.matrix([-mpmath.mpf(str((known[k] + rates[k]).xreplace(point).evalf(DIGITS + 5))) for k in range(jacobian.rows)])
            try:
                speeds = mpmath.lu_solve(block, rhs)
            except ZeroDivisionError:
                continue
            point.update({kin.qd[i]: sympy.Float(speeds[j], DIGITS) for j, i in enumerate(unknown_columns)})
            points.append(point)
    return points


def _value(expr: sympy.Expr, point: dict) -> sympy.Float:
    value = sympy.sympify(expr).xreplace(point).evalf(DIGITS)
    assert not value.free_symbols, value
    return value


def _linear_solution(derivation: Derivation, point: dict) -> list[sympy.Float]:
    """accelerations and lambda_k from the stored linear system, solved at the point (the independent route)."""
    n, m = len(derivation.system.coordinates), derivation.constraint_jacobian.rows
    grow = sympy.exp(derivation.system.mu * derivation.system.time)
    mass = derivation.mass_matrix.xreplace(point).evalf(DIGITS)
    jacobian = derivation.constraint_jacobian.xreplace(point).evalf(DIGITS)
    block = sympy.zeros(n + m, n + m)
    block[:n, :n], block[:n, n:], block[n:, :n] = mass, -jacobian.T, jacobian
    rhs = sympy.Matrix([_value(f, point) for f in derivation.forcing] + [-_value(c, point) for c in derivation.constraint_bias])
    solution = block.LUsolve(rhs)
    # the stored multipliers carry exp(mu t); the linear system's Lambda_k do not
    return [solution[i] for i in range(n)] + [solution[n + k] * _value(grow, point) for k in range(m)]


def _agrees(derivation: Derivation, points: list[dict]) -> None:
    for point in points:
        expected = _linear_solution(derivation, point)
        found = [_value(v, point) for v in (*derivation.accelerations, *derivation.multipliers)]
        for a, b in zip(found, expected, strict=True):
            assert abs(a - b) <= sympy.Float("1e-24") * max(1, abs(b)), (a, b)


@pytest.fixture(scope="module")
def hoop_bead() -> Derivation:
    """The Cartesian hoop bead's derivation, shared by the tests below (a derive is most of each test's time)."""
    return derive(load_system(HOOP_BEAD))


def test_hoop_bead_denominators_are_the_hoop_radius(hoop_bead: Derivation) -> None:
    """F7: every acceleration and multiplier of the Cartesian hoop bead is over R^2 (2 R^2), not the Gram determinant."""
    derivation = hoop_bead
    R = next(p.symbol for p in derivation.system.parameters if p.name == "R")
    for value in (*derivation.accelerations, *derivation.multipliers):
        denominator = sympy.fraction(sympy.together(value))[1]
        assert denominator.free_symbols <= {R}, denominator
    assert sum(operation_count(v) for v in (*derivation.accelerations, *derivation.multipliers)) < 200
    points = _manifold_points(derivation.system, derivation.independent, 3, seed=26)
    _agrees(derivation, points)


def test_hoop_bead_gram_determinant_reduces_to_r_squared() -> None:
    """The F7 denominator itself reduces to R^2, and its reduced form equals it on the manifold at 30 digits."""
    system = load_system(HOOP_BEAD)
    kin = Kinematics.of(system)
    manifold = choose_manifold(system, kin, _jacobian(system))
    assert manifold.trigonometric is not None
    symbols = {s.name: s for s in (*system.coordinates, system.time, *(p.symbol for p in system.parameters))}
    x, y, z, t, w, R = (symbols[name] for name in ("x", "y", "z", "t", "w", "R"))
    s, c = sympy.sin(w * t), sympy.cos(w * t)
    gram = R**2 * c**2 + 2 * x * y * s * c + y**2 * (s**2 - c**2) + z**2 * s**2
    assert manifold.trigonometric.reduce(gram) == R**2
    assert manifold.reduce(gram, kin.q) == R**2
    # an expression of the state that does not reduce to a constant: equal on the manifold, not longer
    rng = random.Random(7)
    monomials = [x * y * s, x**2 * c**2, y * z * s * c, kin.qd[0] * x * c, kin.qd[1] * y * s**2, z**2, x * kin.qd[2]]
    expr = sum(rng.randint(-3, 3) * monomial for monomial in monomials) / (gram + x * s)
    reduced = manifold.trigonometric.reduce(expr)
    assert reduced != expr and operation_count(reduced) < operation_count(expr)
    for point in _manifold_points(system, manifold.independent, 4, seed=3):
        a, b = _value(reduced, point), _value(expr, point)
        assert abs(a - b) <= sympy.Float("1e-25") * max(1, abs(b)), (a, b)


def test_driven_pivot_agrees_with_the_linear_system_on_the_manifold() -> None:
    """Kapitza's pendulum, Cartesian: reduced results equal the Lagrange system's solution at manifold points (30 digits)."""
    system = load_system(REPO / "tests" / "systems" / "checked" / "kapitza.yaml")
    derivation = derive(system)
    assert derivation.form == "explicit"
    kin = Kinematics.of(system)
    assert choose_manifold(system, kin, _jacobian(system)).trigonometric is not None
    _agrees(derivation, _manifold_points(derivation.system, derivation.independent, 3, seed=7))


def test_circling_pivot_reduces_and_agrees() -> None:
    """A pivot driven on a circle: the rod's length in the driven frame appears as l^2 after the reduction."""
    system = load_system(REPO / "systems" / "circling-pivot.yaml")
    derivation = derive(system)
    l = next(p.symbol for p in system.parameters if p.name == "l")
    denominators = [sympy.fraction(sympy.together(v))[1] for v in (*derivation.accelerations, *derivation.multipliers)]
    assert all(not d.has(*system.coordinates) for d in denominators), denominators
    assert any(d.has(l) for d in denominators)
    _agrees(derivation, _manifold_points(system, derivation.independent, 3, seed=5))


def test_untouched_where_coordinates_are_eliminated_or_nothing_depends_on_time() -> None:
    """rotating-wire (phi = omega t eliminated), spherical-cart (time-free), the rotating ellipse (printed through its
    rotating frame's definitions), slider-crank (sines of a coordinate)."""
    for name in ("systems/rotating-wire.yaml", "tests/systems/checked/spherical-cart.yaml", "systems/rotating-ellipse.yaml"):
        path = REPO / name
        system = load_system(path)
        assert choose_manifold(system, Kinematics.of(system), _jacobian(system)).trigonometric is None, path
    crank = load_system(REPO / "systems" / "slider-crank.yaml")
    kin = Kinematics.of(crank)
    # sin(phi), cos(phi) are not polynomial in phi: those constraints take no part
    assert trigonometric_reduction(crank.constraints, kin, velocity_forms=False) is None


def test_reduction_keeps_what_it_cannot_shorten_and_functions_of_the_state() -> None:
    """An expression with sin(x) of a coordinate, or one that no divisor shortens, comes back as it was."""
    system = load_system(HOOP_BEAD)
    kin = Kinematics.of(system)
    reduction = choose_manifold(system, kin, _jacobian(system)).trigonometric
    assert reduction is not None
    x, y, z = system.coordinates
    for expr in (sympy.sin(x) * y + x**2, z / (1 + z**3), sympy.Integer(3)):
        assert reduction.reduce(expr) == expr


def test_groebner_basis_falls_back_to_the_polynomials_past_its_bounds() -> None:
    """Too high a degree: the polynomials as given (a correct, unreduced set of divisors)."""
    x, y = sympy.symbols("x y")
    given = (x ** (MAX_DEGREE + 1) - y, x * y - 1)
    assert groebner_within(given, (x, y)) == given
    assert groebner_within((x**2 - y, x * y - 1), (x, y)) != (x**2 - y, x * y - 1)
    assert groebner_within((x - 1, x - 2), (x,)) == (x - 1, x - 2)  # inconsistent: no basis {1}


def test_no_basis_past_the_coordinate_bound() -> None:
    """A pivot-driven triple pendulum (6 coordinates): its lex basis did not end in minutes; the rods are the divisors."""
    t, a = sympy.symbols("t a", real=True)
    q = sympy.symbols("x1 y1 x2 y2 x3 y3", real=True)
    kin = Kinematics(t, q, tuple(sympy.Symbol(f"dot({s})", real=True) for s in q), tuple(sympy.Symbol(f"ddot({s})", real=True) for s in q))
    x1, y1, x2, y2, x3, y3 = q
    rods = [(x1 - a * sympy.cos(t)) ** 2 + (y1 - a * sympy.sin(t)) ** 2 - 1, (x2 - x1) ** 2 + (y2 - y1) ** 2 - 1, (x3 - x2) ** 2 + (y3 - y2) ** 2 - 1]
    reduction = trigonometric_reduction(rods, kin, velocity_forms=True)
    assert reduction is not None and len(reduction.pairs) == 1 and len(reduction.velocity_forms) == 3
    assert reduction.divisors == reduction.positions + reduction.velocity_forms
    sine, cosine = reduction.pairs[0][1:]
    assert reduction.positions[-1] == sine**2 + cosine**2 - 1
