"""Shipped systems against sympy.physics.mechanics.LagrangesMethod, at mu = 0 and mu != 0.

Each case writes its Lagrangian L0 and constraints again by hand, with dynamicsymbols, and hands
L = L0*exp(mu*t) to LagrangesMethod. Its equations (`eom`) read d/dt dL/dqdot - dL/dq + J^T lam = 0,
so its multipliers are the negatives of holocon's (d/dt dL/dqdot - dL/dq = J^T lambda). The
accelerations and multipliers are solved from `eom` and the twice differentiated constraints at
random states on the constraint manifold and compared with holocon's derivation of the file.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy
import pytest
import sympy
from conftest import SYSTEMS_DIR, derived
from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols

from holocon.io.load import load_system

t = dynamicsymbols._t
mu = sympy.Symbol("mu")
RELATIVE_TOLERANCE = 1e-9
POINTS = 3


@dataclass(frozen=True)
class Case:
    """A system written for sympy.physics.mechanics, and a map from minimal values to its states."""

    coordinates: tuple[str, ...]
    parameters: tuple[str, ...]
    lagrangian: Callable[..., sympy.Expr]  # (q functions, parameter symbols) -> L0
    constraints: Callable[..., list[sympy.Expr]]  # (q functions, parameter symbols) -> [f_k]
    chart: Callable[..., dict[str, sympy.Expr]]  # (minimal symbols, parameter symbols, t) -> q
    minimal: int
    ranges: Mapping[str, tuple[float, float]] | None = None  # parameters with a narrower range than (0.5, 2)


def _d(f: sympy.Expr) -> sympy.Expr:
    return f.diff(t)


CASES: dict[str, Case] = {
    "disk": Case(
        ("y", "theta"), ("m", "R", "g", "alpha"),
        lambda q, p: p.m * _d(q.y) ** 2 / 2 + p.m * p.R**2 * _d(q.theta) ** 2 / 4 + p.m * p.g * q.y * sympy.sin(p.alpha),
        lambda q, p: [q.y - p.R * q.theta],
        lambda s, p, t_: {"y": p.R * s[0], "theta": s[0]},
        1,
    ),
    "pendulum": Case(
        ("x", "y"), ("m", "l", "g"),
        lambda q, p: p.m * (_d(q.x) ** 2 + _d(q.y) ** 2) / 2 - p.m * p.g * q.y,
        lambda q, p: [q.x**2 + q.y**2 - p.l**2],
        lambda s, p, t_: {"x": p.l * sympy.sin(s[0]), "y": -p.l * sympy.cos(s[0])},
        1,
    ),
    "atwood": Case(
        ("y1", "y2", "phi"), ("m1", "m2", "I", "r", "ell", "g"),
        lambda q, p: p.m1 * _d(q.y1) ** 2 / 2 + p.m2 * _d(q.y2) ** 2 / 2 + p.I * _d(q.phi) ** 2 / 2 - p.g * (p.m1 * q.y1 + p.m2 * q.y2),
        lambda q, p: [q.y1 + q.y2 + p.ell, q.y2 + p.ell / 2 - p.r * q.phi],
        lambda s, p, t_: {"y1": -p.ell / 2 - p.r * s[0], "y2": p.r * s[0] - p.ell / 2, "phi": s[0]},
        1,
    ),
    "rotating-wire": Case(
        ("r", "phi"), ("m", "omega"),
        lambda q, p: p.m * (_d(q.r) ** 2 + q.r**2 * _d(q.phi) ** 2) / 2,
        lambda q, p: [q.phi - p.omega * t],
        lambda s, p, t_: {"r": s[0], "phi": p.omega * t_},
        1,
    ),
    "double-pendulum": Case(
        ("x1", "y1", "x2", "y2"), ("m1", "m2", "l1", "l2", "g"),
        lambda q, p: p.m1 * (_d(q.x1) ** 2 + _d(q.y1) ** 2) / 2 + p.m2 * (_d(q.x2) ** 2 + _d(q.y2) ** 2) / 2 - p.g * (p.m1 * q.y1 + p.m2 * q.y2),
        lambda q, p: [q.x1**2 + q.y1**2 - p.l1**2, (q.x2 - q.x1) ** 2 + (q.y2 - q.y1) ** 2 - p.l2**2],
        lambda s, p, t_: {
            "x1": p.l1 * sympy.sin(s[0]), "y1": -p.l1 * sympy.cos(s[0]),
            "x2": p.l1 * sympy.sin(s[0]) + p.l2 * sympy.sin(s[1]), "y2": -p.l1 * sympy.cos(s[0]) - p.l2 * sympy.cos(s[1]),
        },
        2,
    ),
    "spherical": Case(
        ("x", "y", "z"), ("m", "l", "g"),
        lambda q, p: p.m * (_d(q.x) ** 2 + _d(q.y) ** 2 + _d(q.z) ** 2) / 2 - p.m * p.g * q.z,
        lambda q, p: [q.x**2 + q.y**2 + q.z**2 - p.l**2],
        lambda s, p, t_: {
            "x": p.l * sympy.sin(s[0]) * sympy.cos(s[1]), "y": p.l * sympy.sin(s[0]) * sympy.sin(s[1]), "z": -p.l * sympy.cos(s[0]),
        },
        2,
    ),
    "spinning-hoop": Case(
        ("r", "theta", "phi"), ("m", "R", "omega", "g"),
        lambda q, p: p.m * (_d(q.r) ** 2 + q.r**2 * _d(q.theta) ** 2 + q.r**2 * sympy.sin(q.theta) ** 2 * _d(q.phi) ** 2) / 2
        + p.m * p.g * q.r * sympy.cos(q.theta),
        lambda q, p: [q.r - p.R, q.phi - p.omega * t],
        lambda s, p, t_: {"r": p.R, "theta": s[0], "phi": p.omega * t_},
        1,
    ),
    "varying-length": Case(
        ("r", "phi"), ("m", "l0", "epsilon", "nu", "g"),
        lambda q, p: p.m * (_d(q.r) ** 2 + q.r**2 * _d(q.phi) ** 2) / 2 + p.m * p.g * q.r * sympy.cos(q.phi),
        lambda q, p: [q.r - p.l0 * (1 + p.epsilon * sympy.sin(p.nu * t))],
        lambda s, p, t_: {"r": p.l0 * (1 + p.epsilon * sympy.sin(p.nu * t_)), "phi": s[0]},
        1,
        {"epsilon": (0.05, 0.5)},
    ),
    "shaken-pendulum": Case(
        ("x", "y"), ("m", "l", "a", "nu", "g"),
        lambda q, p: p.m * (_d(q.x) ** 2 + _d(q.y) ** 2) / 2 - p.m * p.g * q.y,
        lambda q, p: [q.x**2 + (q.y - p.a * sympy.cos(p.nu * t)) ** 2 - p.l**2],
        lambda s, p, t_: {"x": p.l * sympy.sin(s[0]), "y": p.a * sympy.cos(p.nu * t_) - p.l * sympy.cos(s[0])},
        1,
    ),
    "cone": Case(
        ("rho", "phi", "z"), ("m", "alpha", "g"),
        lambda q, p: p.m * (_d(q.rho) ** 2 + q.rho**2 * _d(q.phi) ** 2 + _d(q.z) ** 2) / 2 - p.m * p.g * q.z,
        lambda q, p: [q.z * sympy.tan(p.alpha) - q.rho],
        lambda s, p, t_: {"rho": 1 + s[0] ** 2, "phi": s[1], "z": (1 + s[0] ** 2) / sympy.tan(p.alpha)},
        2,
        {"alpha": (0.3, 1.2)},
    ),
}


class _Names:
    """Attribute access to symbols by name (q.x, p.m)."""

    def __init__(self, symbols: Mapping[str, sympy.Expr]) -> None:
        self.__dict__.update(symbols)


@dataclass(frozen=True)
class Prepared:
    """LagrangesMethod's equations for one case, once per mu (symbolic)."""

    q: tuple[sympy.Function, ...]
    parameters: dict[str, sympy.Symbol]
    equations: sympy.Matrix  # eom (n) then the constraints differentiated twice (m)
    multipliers: tuple[sympy.Function, ...]


def _prepare(case: Case) -> Prepared:
    q = dynamicsymbols(" ".join(case.coordinates), seq=True)
    q = tuple(q)
    parameters = {name: sympy.Symbol(name) for name in case.parameters}
    qn, pn = _Names(dict(zip(case.coordinates, q))), _Names(parameters)
    constraints = case.constraints(qn, pn)
    method = LagrangesMethod(case.lagrangian(qn, pn) * sympy.exp(mu * t), list(q), hol_coneqs=constraints)
    eom = method.form_lagranges_equations()
    second = sympy.Matrix([sympy.diff(f, t, 2) for f in constraints])
    return Prepared(q, parameters, eom.col_join(second), tuple(method.lam_vec))


_PREPARED: dict[str, Prepared] = {}


def prepared(stem: str) -> Prepared:
    """LagrangesMethod output for a case, built once."""
    if stem not in _PREPARED:
        _PREPARED[stem] = _prepare(CASES[stem])
    return _PREPARED[stem]


def _state(case: Case, rng: random.Random) -> tuple[dict, dict, float]:
    """Random parameters, time and a state on the manifold: name -> (q, dot(q))."""
    ranges = case.ranges or {}
    values = {name: rng.uniform(*ranges.get(name, (0.5, 2.0))) for name in case.parameters}
    time = rng.uniform(0.0, 3.0)
    s = sympy.symbols(f"s0:{case.minimal}")
    tau = sympy.Symbol("tau")
    chart = case.chart(s, _Names({name: sympy.Float(v, 30) for name, v in values.items()}), tau)
    minimal = {symbol: rng.uniform(-1.5, 1.5) for symbol in s}
    rates = {symbol: rng.uniform(-2.0, 2.0) for symbol in s}
    state = {}
    for name in case.coordinates:
        expr = sympy.sympify(chart[name])
        velocity = sum((sympy.diff(expr, symbol) * rates[symbol] for symbol in s), sympy.diff(expr, tau))
        where = {**minimal, tau: time}
        state[name] = (float(expr.subs(where)), float(velocity.subs(where)))
    return values, state, time


def _mechanics_solution(prep: Prepared, case: Case, values: dict, state: dict, time: float, mu_value: float):
    """Accelerations and LagrangesMethod's multipliers at a state (numerically)."""
    n, m = len(prep.q), len(prep.multipliers)
    accelerations = sympy.symbols(f"A0:{n}")
    lams = sympy.symbols(f"L0:{m}")
    replace = {}
    for q, a, name in zip(prep.q, accelerations, case.coordinates):
        replace[q.diff(t, 2)] = a
        replace[q.diff(t)] = sympy.Float(state[name][1], 30)
    for q, name in zip(prep.q, case.coordinates):
        replace[q] = sympy.Float(state[name][0], 30)
    replace |= dict(zip(prep.multipliers, lams))
    numbers = {prep.parameters[name]: sympy.Float(v, 30) for name, v in values.items()} | {mu: sympy.Float(mu_value, 30)}
    # Derivatives first (outermost), then the functions themselves, then t.
    equations = prep.equations.xreplace({k: v for k, v in replace.items() if isinstance(k, sympy.Derivative)})
    equations = equations.xreplace({k: v for k, v in replace.items() if not isinstance(k, sympy.Derivative)})
    equations = equations.xreplace(numbers).subs(t, sympy.Float(time, 30))
    unknowns = (*accelerations, *lams)
    matrix = numpy.array(equations.jacobian(unknowns).evalf(30), dtype=float)
    rhs = -numpy.array(equations.xreplace({u: 0 for u in unknowns}).evalf(30), dtype=float).reshape(-1)
    solution = numpy.linalg.solve(matrix, rhs)
    return solution[:n], solution[n:]


def _holocon_values(stem: str, values: dict, state: dict, time: float, mu_value: float):
    derivation = derived(str(SYSTEMS_DIR / f"{stem}.yaml"))
    system = derivation.system
    point = {p.symbol: sympy.Float(values[p.name], 30) for p in system.parameters}
    point |= {system.time: sympy.Float(time, 30), system.mu: sympy.Float(mu_value, 30)}
    for q, qd in zip(system.coordinates, system.velocities):
        point[q], point[qd] = (sympy.Float(v, 30) for v in state[q.name])

    def number(expr: sympy.Expr) -> float:
        value = expr.xreplace(point).evalf(30)
        assert not value.free_symbols, f"{expr} left symbols {value.free_symbols}"
        return float(value)

    return [number(a) for a in derivation.accelerations], [number(lam) for lam in derivation.multipliers]


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= RELATIVE_TOLERANCE * max(1.0, abs(a), abs(b))


@pytest.mark.slow
@pytest.mark.parametrize("stem", sorted(CASES))
@pytest.mark.parametrize("mu_case", ["mu=0", "mu!=0"])
def test_against_lagranges_method(stem: str, mu_case: str) -> None:
    case, prep = CASES[stem], prepared(stem)
    system = derived(str(SYSTEMS_DIR / f"{stem}.yaml")).system
    assert system.coordinate_names == case.coordinates
    assert {p.name for p in system.parameters} == set(case.parameters)
    rng = random.Random(f"mechanics-{stem}-{mu_case}")
    for _ in range(POINTS):
        mu_value = 0.0 if mu_case == "mu=0" else rng.uniform(0.1, 0.9)
        values, state, time = _state(case, rng)
        want_accelerations, sympy_multipliers = _mechanics_solution(prep, case, values, state, time, mu_value)
        got_accelerations, got_multipliers = _holocon_values(stem, values, state, time, mu_value)
        for name, want, got in zip(case.coordinates, want_accelerations, got_accelerations):
            assert _close(got, want), f"{stem} ddot({name}): holocon {got}, LagrangesMethod {want}"
        for k, (lam_sympy, got) in enumerate(zip(sympy_multipliers, got_multipliers)):
            # The opposite sign convention: holocon's lambda_k = -lam_k of LagrangesMethod.
            assert _close(got, -lam_sympy), f"{stem} lambda_{k + 1}: holocon {got}, -LagrangesMethod {-lam_sympy}"


@pytest.mark.slow
def test_helix_bead_has_a_closed_form_through_sin_squared_plus_cos_squared() -> None:
    """The reduced Lagrangian keeps R**2 (sin(z/c)**2 + cos(z/c)**2)/c**2; the closed-form test sees it is R**2/c**2.

    Textbook: along the helix the bead has the effective mass m (1 + R**2/c**2), so
    ddot(z) = -mu dot(z) - a with a = g / (1 + R**2/c**2); from rest at z0,
    z(t) = z0 - a t / mu + a (1 - exp(-mu t)) / mu**2.
    """
    import numpy as np

    from holocon.numeric.initial import InitialState
    from holocon.symbolic.closed_form import find_closed_form, pythagorean

    system = load_system(str(SYSTEMS_DIR / "helix.yaml"))
    values = dict(system.parameter_values)
    mu, z0 = 0.1, 1.0
    x0, y0 = values["R"] * math.cos(z0 / values["c"]), values["R"] * math.sin(z0 / values["c"])
    state = InitialState(np.array([x0, y0, z0]), np.zeros(3))
    closed = find_closed_form(system, mu, values, state)
    assert closed.expressions is not None, closed.reason
    a = values["g"] / (1 + values["R"] ** 2 / values["c"] ** 2)
    t = system.time
    for time in (0.0, 0.7, 2.5):
        expected = z0 - a * time / mu + a * (1 - math.exp(-mu * time)) / mu**2
        assert math.isclose(float(closed.expressions["z"].subs(t, time)), expected, rel_tol=1e-9, abs_tol=1e-9)
        x_expected = values["R"] * math.cos(expected / values["c"])
        assert math.isclose(float(closed.expressions["x"].subs(t, time)), x_expected, rel_tol=1e-7, abs_tol=1e-7)
    u = sympy.Symbol("u")
    assert pythagorean(sympy.sin(u) ** 2 + sympy.cos(u) ** 2) == 1
    assert pythagorean(3 * sympy.cosh(u) ** 2 - 3 * sympy.sinh(u) ** 2 + u) == u + 3
