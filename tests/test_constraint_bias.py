"""The bias c_k = d^2 f_k/dt^2 at ddot(q) = 0 (derive's _constraint_bias, calculus.second_derivative_at_rest) and the
definitions' rates the loader forms only when an expression uses them, each against sympy's own route with q(t)."""

from __future__ import annotations

import pytest
import sympy

from holocon.errors import SystemFileError
from holocon.io.load import load_system, load_system_text
from holocon.symbolic.calculus import second_derivative_at_rest
from holocon.symbolic.derive import Kinematics, _constraint_bias, _mass_and_jacobian, velocity_derivatives
from tests.conftest import SYSTEM_FILES


def _along_motion(expr: sympy.Expr, system: object, order: int) -> sympy.Expr:
    """d^order/dt^order of expr with q -> q(t), then ddot(q) -> 0 and dot(q) -> the velocity symbols (sympy alone)."""
    t = system.time
    paths = {q: sympy.Function(q.name, real=True)(t) for q in system.coordinates}
    derived = sympy.diff(expr.xreplace(paths), t, order)
    # one top-down replacement: a derivative is matched whole before the q(t) inside it
    back = {
        **{sympy.Derivative(path, (t, 2)): 0 for path in paths.values()},
        **{sympy.Derivative(path, t): v for path, v in zip(paths.values(), system.velocities)},
        **{path: q for q, path in paths.items()},
    }
    return derived.xreplace(back)


# the kinds of constraint the shipped systems have: rods, a driven loop, rotating curves, a helix, a rolling disk
CONSTRAINED = [path for path in SYSTEM_FILES if path.stem in {
    "double-pendulum", "slider-crank", "four-bar", "rotating-ellipse", "circling-pivot", "helix", "disk", "rotating-parabola",
}]


@pytest.mark.parametrize("path", CONSTRAINED, ids=[path.stem for path in CONSTRAINED])
def test_bias_is_the_second_derivative_at_rest(path: object) -> None:
    """Every shipped constraint's c_k agrees with sympy's d^2 f_k/dt^2 of f_k(q(t), t) at ddot(q) = 0."""
    system = load_system(path)
    kin = Kinematics.of(system)
    _, jacobian = _mass_and_jacobian(system, velocity_derivatives(system.lagrangian0, system.velocities))
    bias = _constraint_bias(system, kin, jacobian)
    for constraint, value in zip(system.constraints, bias):
        assert sympy.expand(value - _along_motion(constraint, system, 2)) == 0, constraint


def test_bias_where_the_tree_has_no_rule() -> None:
    """atan2 (two arguments) has no rule in second_derivative_at_rest: the Jacobian route gives c_k, and it is right."""
    system = load_system_text(
        "name: bead\ncoordinates: [x, y]\nparameters: {m: 1, w: 2, r: 1}\nkinetic: m*(dot(x)**2 + dot(y)**2)/2\n"
        "constraints:\n  - atan2(y, x) = w*t\n  - x**2 + y**2 = r**2\n"
    )
    t, (x, y) = system.time, system.coordinates
    assert second_derivative_at_rest(system.constraints[0], t, system.coordinates, system.velocities) is None
    kin = Kinematics.of(system)
    _, jacobian = _mass_and_jacobian(system, velocity_derivatives(system.lagrangian0, system.velocities))
    bias = _constraint_bias(system, kin, jacobian)
    for constraint, value in zip(system.constraints, bias):
        assert sympy.simplify(sympy.expand(value - _along_motion(constraint, system, 2))) == 0
    assert bias[0].has(sympy.Symbol("dot(x)", real=True)) and not bias[0].has(sympy.atan2(y, x))


def test_repeated_subtrees_and_functions() -> None:
    """A subtree met many times (a rotating frame's sin(w t)) and nested functions: one value, sympy's."""
    system = load_system_text(
        "name: frame\ncoordinates: [x, y]\nparameters: {m: 1, w: 2, a: 3}\nkinetic: m*(dot(x)**2 + dot(y)**2)/2\n"
        "definitions:\n  u: x*cos(w*t) + y*sin(w*t)\n  v: -x*sin(w*t) + y*cos(w*t)\n"
        "constraints:\n  - u**2 + sin(u)*v + cos(a*sin(w*t) + y) = 1\n"
    )
    (constraint,) = system.constraints
    value = second_derivative_at_rest(constraint, system.time, system.coordinates, system.velocities)
    assert value is not None
    assert sympy.expand(value - _along_motion(constraint, system, 2)) == 0


FRAME = """
name: rates
coordinates: [x]
parameters: {m: 1, w: 2, k: 3}
definitions:
  u: x*cos(w*t)
  s: k*u**2
  unused: sin(x)*exp(w*t)
kinetic: m*dot(u)**2/2 + dot(s)
"""


def test_definition_rates_where_used() -> None:
    """dot(u) and dot(s) (s built on u) are the total derivatives of their definitions, as sympy forms them."""
    system = load_system_text(FRAME)
    (x,), (xd,), t = system.coordinates, system.velocities, system.time
    m, w, k = sympy.Integer(1), sympy.Integer(2), sympy.Integer(3)
    u = x * sympy.cos(w * t)
    expected = m * _along_motion(u, system, 1) ** 2 / 2 + _along_motion(k * u**2, system, 1)
    assert sympy.expand(system.lagrangian0.subs({sympy.Symbol(n, real=True): v for n, v in (("m", m), ("w", w), ("k", k))}) - expected) == 0
    assert system.lagrangian0.has(xd)


@pytest.mark.parametrize(
    ("first", "kinetic", "message"),
    [
        ("dot(b)", "0", "definition 'a' refers to 'b', which is defined later"),
        ("dot(a)", "0", "'a' is a definition"),
        ("x", "ddot(b)", "'kinetic' contains an acceleration"),
    ],
)
def test_definition_rates_keep_their_rules(first: str, kinetic: str, message: str) -> None:
    """A rate of a later definition, of a definition inside itself, and ddot() in an energy are refused as before."""
    text = (
        f"name: order\ncoordinates: [x]\nparameters: {{m: 1, w: 2}}\ndefinitions:\n  a: {first}\n  b: x*cos(w*t)\n"
        f"kinetic: m*dot(b)**2/2 + {kinetic}\n"
    )
    with pytest.raises(SystemFileError, match=message):
        load_system_text(text)
