"""Shorter forms: trigonometric grouping in tidy, results through the file's definitions, and the rotating ellipse
checked against its minimal coordinate (the ellipse angle phi)."""

from __future__ import annotations

import importlib.util
import math
import random

import numpy as np
import pytest
import sympy
from helpers import REPO
from scipy.integrate import solve_ivp

import holocon
from holocon.io.load import load_system
from holocon.symbolic.abbreviate import abbreviate, rewriting
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import derive, with_mu
from holocon.symbolic.simplify import _as_fraction, collected_by_trig, tidy

ELLIPSE = REPO / "systems" / "rotating-ellipse.yaml"
x, y, t, w, p, q = sympy.symbols("x y t w p q", real=True)


@pytest.fixture(scope="module")
def ellipse():
    """The rotating ellipse, loaded and derived once."""
    system = load_system(ELLIPSE)
    return system, derive(system)


def _close(a: float, b: float, tolerance: float = 1e-9) -> bool:
    return abs(a - b) <= tolerance * max(1.0, abs(a), abs(b))


def test_collected_by_trig_groups_a_rotation_and_is_equal():
    c, s = sympy.cos(w * t), sympy.sin(w * t)
    expr = sympy.expand((p**2 * x + 3 * p * q) * c + (p**2 * y - q**2 * x) * s * c + 2 * q * s**2) / (p + q)
    fraction = _as_fraction(expr)
    grouped = collected_by_trig(fraction)
    assert operation_count(grouped) < operation_count(expr)
    point = {x: 0.3, y: -1.1, t: 0.7, w: 1.9, p: 0.45, q: 2.3}
    assert _close(float(grouped.subs(point)), float(expr.subs(point)))
    assert operation_count(tidy(expr)) <= operation_count(grouped)


def test_tidy_is_never_longer_on_trigonometric_sums():
    generator = random.Random(7)
    c, s = sympy.cos(w * t), sympy.sin(w * t)
    for _ in range(10):
        terms = [generator.randint(-3, 3) * x**generator.randint(0, 2) * y**generator.randint(0, 1)
                 * c**generator.randint(0, 3) * s**generator.randint(0, 2) for _ in range(6)]
        expr = sympy.Add(*terms) / (1 + p * s**2 + p * c**2)
        result = tidy(expr)
        assert operation_count(result) <= operation_count(expr)
        point = {x: 0.37, y: 1.3, t: 0.2, w: 2.1, p: 0.6}
        assert _close(float(result.subs(point)), float(expr.subs(point)))


def _definition_values(system, state: dict[sympy.Symbol, float]) -> dict[sympy.Symbol, float]:
    """u, v and dot(u), dot(v) at a state, from the definitions and their total time derivatives."""
    values = {}
    for name, expression in system.definitions:
        rate = sympy.diff(expression, system.time) + sum(
            sympy.diff(expression, coordinate) * velocity for coordinate, velocity in zip(system.coordinates, system.velocities))
        values[sympy.Symbol(name, real=True)] = float(expression.subs(state))
        values[sympy.Symbol(f"dot({name})", real=True)] = float(rate.subs(state))
    return values


def _minimal(system, phi: float, rate: float, time: float, values: dict[str, float], mu: float):
    """The state and ddot(x), ddot(y), lambda_1 from the Lagrangian in the ellipse angle phi alone."""
    f, fd, tt = sympy.symbols("phi phidot tt", real=True)
    a, b, om, m, g = (sympy.Float(values[name]) for name in ("a", "b", "w", "m", "g"))
    c, s = sympy.cos(om * tt), sympy.sin(om * tt)
    u, v = a * sympy.cos(f), b * sympy.sin(f)
    X, Y = u * c - v * s, u * s + v * c
    Xd = sympy.diff(X, f) * fd + sympy.diff(X, tt)
    Yd = sympy.diff(Y, f) * fd + sympy.diff(Y, tt)
    lagrangian = (m * (Xd**2 + Yd**2) / 2 - m * g * Y) * sympy.exp(mu * tt)
    fdd = sympy.Symbol("phidd")
    equation = sympy.diff(lagrangian, fd).diff(f) * fd + sympy.diff(lagrangian, fd).diff(fd) * fdd \
        + sympy.diff(lagrangian, fd).diff(tt) - sympy.diff(lagrangian, f)
    point = {f: phi, fd: rate, tt: time}
    acceleration = sympy.solve(equation.subs(point), fdd)[0]
    second = {}
    for name, coordinate in (("x", X), ("y", Y)):
        jet = (sympy.diff(coordinate, f, 2) * fd**2 + 2 * sympy.diff(coordinate, f, tt) * fd + sympy.diff(coordinate, tt, 2)
               + sympy.diff(coordinate, f) * fdd)
        second[name] = float(jet.subs(point).subs(fdd, acceleration))
    state = {"x": float(X.subs(point)), "y": float(Y.subs(point)), "dot(x)": float(Xd.subs(point)), "dot(y)": float(Yd.subs(point))}
    # lambda from the x equation: m (ddot(x) + mu dot(x)) exp(mu t) = lambda df/dx
    uu = state["x"] * math.cos(float(om) * time) + state["y"] * math.sin(float(om) * time)
    vv = -state["x"] * math.sin(float(om) * time) + state["y"] * math.cos(float(om) * time)
    fx = 2 * uu * math.cos(float(om) * time) / float(a) ** 2 - 2 * vv * math.sin(float(om) * time) / float(b) ** 2
    multiplier = float(m) * (second["x"] + mu * state["dot(x)"]) * math.exp(mu * time) / fx
    return state, second, multiplier


def test_rotating_ellipse_matches_the_ellipse_angle_at_random_states(ellipse):
    system, derivation = ellipse
    values = {parameter.name: parameter.value for parameter in system.parameters}
    generator = random.Random(2026)
    symbols = {symbol.name: symbol for symbol in (*system.coordinates, *system.velocities)}
    for _ in range(5):
        phi, rate, time, mu = generator.uniform(0, 6.3), generator.uniform(-2, 2), generator.uniform(0, 5), generator.uniform(0, 0.5)
        state, second, multiplier = _minimal(system, phi, rate, time, values, mu)
        point = {**{symbols[k]: v for k, v in state.items()}, system.time: time, system.mu: mu,
                 **{parameter.symbol: parameter.value for parameter in system.parameters}}
        point.update(_definition_values(system, point))
        for index, name in enumerate(("x", "y")):
            assert _close(float(derivation.accelerations[index].subs(point)), second[name])
            printed = derivation.abbreviated[f"accelerations.{name}"]
            assert _close(float(printed.subs(point)), second[name])
        assert _close(float(derivation.multipliers[0].subs(point)), multiplier)
        assert _close(float(derivation.abbreviated["multipliers.lambda_1"].subs(point)), multiplier)


def _phi_acceleration(values: dict[str, float], mu: float):
    """ddot(phi)(phi, dot(phi), t) from the Lagrangian in the ellipse angle alone, as a numeric function."""
    f, fd, fdd, tt = sympy.symbols("phi phidot phidd tt", real=True)
    a, b, om, m, g = (sympy.Float(values[name]) for name in ("a", "b", "w", "m", "g"))
    c, s = sympy.cos(om * tt), sympy.sin(om * tt)
    u, v = a * sympy.cos(f), b * sympy.sin(f)
    X, Y = u * c - v * s, u * s + v * c
    Xd, Yd = sympy.diff(X, f) * fd + sympy.diff(X, tt), sympy.diff(Y, f) * fd + sympy.diff(Y, tt)
    lagrangian = (m * (Xd**2 + Yd**2) / 2 - m * g * Y) * sympy.exp(mu * tt)
    momentum = sympy.diff(lagrangian, fd)
    equation = sympy.diff(momentum, f) * fd + sympy.diff(momentum, fd) * fdd + sympy.diff(momentum, tt) - sympy.diff(lagrangian, f)
    return sympy.lambdify((f, fd, tt), sympy.solve(equation, fdd)[0], "math")


def test_rotating_ellipse_trajectory_matches_the_ellipse_angle():
    system = load_system(ELLIPSE)
    values = {parameter.name: parameter.value for parameter in system.parameters}
    a, b, om = values["a"], values["b"], values["w"]
    solution = holocon.solve(ELLIPSE, t_end=3.0, samples=31, rtol=1e-11, atol=1e-12, use_cache=False)
    x0, y0, xd0, yd0 = (solution.initial[key] for key in ("x", "y", "dot(x)", "dot(y)"))
    phi0 = math.atan2(y0 / b, x0 / a)  # at t = 0 the wire's axes are the fixed ones
    # dot(x), dot(y) at t = 0 = dot(phi) (-a sin phi, b cos phi) + om (-b sin phi, a cos phi)
    tangent = (-a * math.sin(phi0), b * math.cos(phi0))
    drift = (-om * b * math.sin(phi0), om * a * math.cos(phi0))
    rate0 = ((xd0 - drift[0]) * tangent[0] + (yd0 - drift[1]) * tangent[1]) / (tangent[0] ** 2 + tangent[1] ** 2)
    accelerate = _phi_acceleration(values, system.mu_value)
    result = solve_ivp(lambda time, z: [z[1], accelerate(z[0], z[1], time)], (0, 3.0), [phi0, rate0],
                       t_eval=solution.times, rtol=1e-11, atol=1e-12, method="DOP853")
    xs = a * np.cos(result.y[0]) * np.cos(om * result.t) - b * np.sin(result.y[0]) * np.sin(om * result.t)
    ys = a * np.cos(result.y[0]) * np.sin(om * result.t) + b * np.sin(result.y[0]) * np.cos(om * result.t)
    assert np.max(np.abs(xs - np.array(solution.samples["x"]))) < 1e-6
    assert np.max(np.abs(ys - np.array(solution.samples["y"]))) < 1e-6


def test_printed_ellipse_is_shorter_than_the_plain_hand_derivation(ellipse):
    _, derivation = ellipse
    spec = importlib.util.spec_from_file_location("opcounts", REPO / "benchmarks" / "opcounts.py")
    opcounts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(opcounts)
    printed = [derivation.abbreviated.get(key, value) for key, value in
               (("accelerations.x", derivation.accelerations[0]), ("accelerations.y", derivation.accelerations[1]),
                ("multipliers.lambda_1", derivation.multipliers[0]))]
    hand = opcounts.hand_count()
    assert sum(map(operation_count, printed)) <= hand
    assert all("u" in {s.name for s in value.free_symbols} for value in printed)


def test_abbreviated_forms_equal_the_expanded_ones_at_random_states(ellipse):
    system, derivation = ellipse
    generator = random.Random(11)
    assert set(derivation.abbreviated) >= {"accelerations.x", "accelerations.y", "multipliers.lambda_1", "mu_zero.multipliers.lambda_1"}
    expanded = {f"accelerations.{q}": value for q, value in zip(system.coordinate_names, derivation.accelerations)}
    expanded.update({f"constraint_forces.{q}": value for q, value in zip(system.coordinate_names, derivation.constraint_forces)})
    expanded["multipliers.lambda_1"] = derivation.multipliers[0]
    expanded.update({f"mu_zero.accelerations.{q}": value for q, value in zip(system.coordinate_names, derivation.mu_zero.accelerations)})
    for _ in range(3):
        point = {symbol: generator.uniform(-1, 1) for symbol in (*system.coordinates, *system.velocities)}
        point.update({system.time: generator.uniform(0, 3), system.mu: 0.3})
        point.update({parameter.symbol: generator.uniform(0.5, 2) for parameter in system.parameters})
        point.update(_definition_values(system, point))
        for key, value in expanded.items():
            assert _close(float(derivation.abbreviated[key].subs(point)), float(value.subs(point))), key


def test_abbreviated_forms_follow_a_forced_mu(ellipse):
    _, derivation = ellipse
    forced = with_mu(derivation, 0.25)
    assert all(derivation.system.mu not in value.free_symbols for value in forced.abbreviated.values())


def test_definitions_that_are_no_linear_group_are_only_put_in_whole():
    system = load_system(REPO / "systems" / "circling-pivot.yaml")
    rules = rewriting(system)
    assert rules is not None and rules.substitutions  # u = x - a cos(omega t) is linear in x, w in y
    u, = (symbol for symbol in rules.symbols if symbol.name == "u")
    x_symbol = system.coordinates[0]
    expr = sympy.expand((x_symbol - sympy.Symbol("a", real=True) * sympy.cos(sympy.Symbol("omega", real=True) * system.time)) ** 3)
    shorter = abbreviate(expr, rules)
    assert shorter is not None and shorter.free_symbols & {u} and operation_count(shorter) < operation_count(expr)


def test_a_system_without_definitions_has_no_abbreviations():
    derivation = derive(load_system(REPO / "systems" / "pendulum.yaml"))
    assert dict(derivation.abbreviated) == {}
