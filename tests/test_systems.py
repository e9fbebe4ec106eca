"""Every shipped system checked against an independent route: minimal coordinates on its manifold.

For each systems/*.yaml a chart below parametrizes the constraint manifold, q = Phi(s, t), by
minimal coordinates s. The test composes the natural Lagrangian with the chart, writes the
Euler-Lagrange equations of the reduced Lagrangian L0(Phi, dPhi/dt, t) * exp(mu t) with sympy's own
differentiation of functions of time (not holocon's calculus), solves them for the minimal
accelerations and maps those to the full coordinates. The multipliers then follow from the full
equations, d/dt dL0/dqdot + mu dL0/dqdot - dL0/dq - Q = J^T Lambda (holocon's sign, lambda =
Lambda exp(mu t)), solved by least squares along J^T; the residual left over is a further check
that the accelerations are right. A system file without a chart makes test_every_system_has_a_chart
fail, so a new system cannot ship unverified.
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy
import pytest
import sympy
from conftest import SYSTEM_FILES, SYSTEMS_DIR, derived, loaded
from helpers import slow_cases

from holocon.symbolic.derive import with_mu

Embedding = Callable[[Mapping[str, sympy.Symbol], sympy.Symbol, tuple[sympy.Expr, ...]], dict[str, sympy.Expr]]

DEFAULT_PARAMETER_RANGE = (0.5, 2.0)
DEFAULT_COORDINATE_RANGE = (-1.5, 1.5)
VELOCITY_RANGE = (-2.0, 2.0)
TIME_RANGE = (0.0, 3.0)
MU_RANGE = (0.1, 0.9)
POINTS = 3
RELATIVE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Chart:
    """Minimal coordinates of a system's constraint manifold and the map to its coordinates."""

    minimal: tuple[str, ...]
    embed: Embedding
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)  # parameters and minimal coordinates
    symbolic: bool = True  # also compare exactly (after simplification), not only numerically
    exact_closure: bool = True  # Phi checked on the constraints by simplify, else at random points (inverse trig. charts)


def _rolling(radius: str) -> Chart:
    """y = radius * theta: the disk, the hoop, the sphere and the yo-yo."""
    return Chart(("theta",), lambda p, t, s: {"y": p[radius] * s[0], "theta": s[0]})


def _pendulum(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    return {"x": p["l"] * sympy.sin(s[0]), "y": -p["l"] * sympy.cos(s[0])}


def _double_pendulum(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    x1, y1 = p["l1"] * sympy.sin(s[0]), -p["l1"] * sympy.cos(s[0])
    return {"x1": x1, "y1": y1, "x2": x1 + p["l2"] * sympy.sin(s[1]), "y2": y1 - p["l2"] * sympy.cos(s[1])}


def _spherical(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    theta, phi = s
    return {
        "x": p["l"] * sympy.sin(theta) * sympy.cos(phi),
        "y": p["l"] * sympy.sin(theta) * sympy.sin(phi),
        "z": -p["l"] * sympy.cos(theta),
    }


def _circling_pivot(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    pivot_x, pivot_y = p["a"] * sympy.cos(p["omega"] * t), p["a"] * sympy.sin(p["omega"] * t)
    return {"x": pivot_x + p["l"] * sympy.sin(s[0]), "y": pivot_y - p["l"] * sympy.cos(s[0])}


def _double_atwood(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    pulley = (s[0] + s[1] + p["l2"]) / 2  # (y2 - yB) + (y3 - yB) = -l2
    return {"y1": -p["l1"] - pulley, "yB": pulley, "y2": s[0], "y3": s[1]}


def _triangle(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    """The first corner at (X, Y), the second at distance a along the angle theta, the third by its body coordinates."""
    x, y, theta = s
    along = (p["a"] ** 2 + p["b"] ** 2 - p["c"] ** 2) / (2 * p["a"])  # law of cosines
    across = sympy.sqrt(p["b"] ** 2 - along**2)
    cos, sin = sympy.cos(theta), sympy.sin(theta)
    return {
        "x1": x, "y1": y,
        "x2": x + p["a"] * cos, "y2": y + p["a"] * sin,
        "x3": x + along * cos - across * sin, "y3": y + along * sin + across * cos,
    }


SIDE_RANGE = (1.0, 1.2)  # any three such sides make a triangle


def _four_bar(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    """The rocker pin where the circles about the crank pin (radius b) and the ground pivot (radius c) meet, above BD."""
    a, b, c, d = p["a"], p["b"], p["c"], p["d"]
    across, down = d - a * sympy.cos(s[0]), -a * sympy.sin(s[0])  # from the crank pin to the pivot at (d, 0)
    theta2 = sympy.atan2(down, across) + sympy.acos((b**2 + across**2 + down**2 - c**2) / (2 * b * sympy.sqrt(across**2 + down**2)))
    theta3 = sympy.atan2(a * sympy.sin(s[0]) + b * sympy.sin(theta2), a * sympy.cos(s[0]) + b * sympy.cos(theta2) - d)
    return {"theta1": s[0], "theta2": theta2, "theta3": theta3}


def _slider_crank(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    """The driven mechanism in closed form; the pendulum's angle is free."""
    height = p["e"] - p["r"] * sympy.sin(p["omega"] * t)
    phi = sympy.asin(height / p["l"])
    return {"phi": phi, "x": p["r"] * sympy.cos(p["omega"] * t) + p["l"] * sympy.cos(phi), "psi": s[0]}

def _rotating_ellipse(p: Mapping[str, sympy.Symbol], t: sympy.Symbol, s: tuple[sympy.Expr, ...]) -> dict[str, sympy.Expr]:
    """The wire's own coordinates u = a cos(phi), v = b sin(phi), turned by w t into the fixed frame."""
    u, v, turn = p["a"] * sympy.cos(s[0]), p["b"] * sympy.sin(s[0]), p["w"] * t
    return {"x": u * sympy.cos(turn) - v * sympy.sin(turn), "y": u * sympy.sin(turn) + v * sympy.cos(turn)}


CHARTS: dict[str, Chart] = {
    "disk": _rolling("R"),
    "hoop": _rolling("R"),
    "sphere": _rolling("R"),
    "yoyo": _rolling("r"),
    "atwood": Chart(
        ("phi",),
        lambda p, t, s: {"y1": -p["ell"] / 2 - p["r"] * s[0], "y2": p["r"] * s[0] - p["ell"] / 2, "phi": s[0]},
    ),
    "pendulum": Chart(("phi",), _pendulum),
    "drag-pendulum": Chart(("phi",), _pendulum),
    "double-pendulum": Chart(("a", "b"), _double_pendulum, symbolic=False),
    "spherical": Chart(("theta", "phi"), _spherical, ranges={"theta": (0.3, 2.8)}, symbolic=False),
    "rotating-wire": Chart(("r",), lambda p, t, s: {"r": s[0], "phi": p["omega"] * t}, ranges={"r": (0.2, 2.0)}),
    "spinning-hoop": Chart(("theta",), lambda p, t, s: {"r": p["R"], "theta": s[0], "phi": p["omega"] * t}),
    "varying-length": Chart(
        ("phi",),
        lambda p, t, s: {"r": p["l0"] * (1 + p["epsilon"] * sympy.sin(p["nu"] * t)), "phi": s[0]},
        ranges={"epsilon": (0.05, 0.5)},
    ),
    "shaken-pendulum": Chart(
        ("phi",),
        lambda p, t, s: {"x": p["l"] * sympy.sin(s[0]), "y": p["a"] * sympy.cos(p["nu"] * t) - p["l"] * sympy.cos(s[0])},
        symbolic=False,
    ),
    "cone": Chart(
        ("rho", "phi"),
        lambda p, t, s: {"rho": s[0], "phi": s[1], "z": s[0] / sympy.tan(p["alpha"])},
        ranges={"rho": (0.3, 2.0), "alpha": (0.3, 1.2)},
    ),
    "cylinders": Chart(
        ("phi",),
        lambda p, t, s: {"phi": s[0], "psi": -(p["R"] - p["a"]) * s[0] / p["a"]},
        ranges={"a": (0.1, 0.5), "R": (1.0, 2.0)},
    ),
    "caldirola-kanai": Chart(("x",), lambda p, t, s: {"x": s[0]}),
    "spring-incline": Chart(("u1", "u2"), lambda p, t, s: {"s1": s[0], "n1": sympy.Integer(0), "s2": s[1], "n2": sympy.Integer(0)}),
    "double-atwood": Chart(("y2", "y3"), _double_atwood),
    "rotating-parabola": Chart(
        ("r",), lambda p, t, s: {"r": s[0], "phi": p["omega"] * t, "z": p["k"] * s[0] ** 2}, ranges={"r": (0.2, 1.5)},
    ),
    "circling-pivot": Chart(("phi",), _circling_pivot, symbolic=False),
    "helix": Chart(("z",), lambda p, t, s: {"x": p["R"] * sympy.cos(s[0] / p["c"]), "y": p["R"] * sympy.sin(s[0] / p["c"]), "z": s[0]}),
    "triangle": Chart(
        ("X", "Y", "theta"), _triangle, ranges={"a": SIDE_RANGE, "b": SIDE_RANGE, "c": SIDE_RANGE}, symbolic=False,
    ),
    "four-bar": Chart(  # lengths near the file's, a crank-rocker (Grashof, crank shortest)
        ("theta1",), _four_bar, ranges={"a": (0.25, 0.35), "b": (1.0, 1.15), "c": (0.8, 0.9), "d": (0.85, 0.95)}, symbolic=False,
        exact_closure=False,
    ),
    "rotating-ellipse": Chart(("phi",), _rotating_ellipse, ranges={"a": (0.6, 0.8), "b": (0.3, 0.5)}, symbolic=False),
    "slider-crank": Chart(("psi",), _slider_crank, ranges={"r": (0.1, 0.15), "l": (0.4, 0.5), "e": (0.02, 0.05)}, symbolic=False),
}


@dataclass(frozen=True)
class Reference:
    """The independent result, in minimal positions S, velocities V and the system's t, mu, parameters."""

    positions: tuple[sympy.Symbol, ...]  # S_j
    velocities: tuple[sympy.Symbol, ...]  # V_j
    coordinates: tuple[sympy.Expr, ...]  # q_i = Phi_i(S, t)
    coordinate_velocities: tuple[sympy.Expr, ...]  # dot(q_i)(S, V, t)
    accelerations: tuple[sympy.Expr, ...]  # ddot(q_i) with the minimal accelerations solved
    residuals: tuple[sympy.Expr, ...]  # r_i = E_i - Q_i = sum_k Lambda_k J_ki on the motion
    jacobian: sympy.Matrix  # df_k/dq_i on the manifold
    minimal_accelerations: tuple[sympy.Symbol, ...]  # A_j
    reduced_mass: sympy.Matrix  # of the reduced equations: d E_j / d A_l
    reduced_bias: sympy.Matrix  # E_j at A = 0
    solved: bool  # accelerations and residuals already have A solved in (symbolic charts)


def _stem(path: Path) -> str:
    return Path(path).stem


def _chart(path: Path) -> Chart:
    stem = _stem(path)
    if stem not in CHARTS:
        pytest.fail(f"systems/{stem}.yaml has no chart in tests/test_systems.py CHARTS: add its minimal-coordinate parametrization")
    return CHARTS[stem]


@functools.cache
def reference(path: Path) -> Reference:
    """Derive the system again through its minimal coordinates."""
    system, chart = loaded(str(path)), _chart(path)
    t, mu = system.time, system.mu
    params = {parameter.name: parameter.symbol for parameter in system.parameters}
    names = [f"minimal_{name}" for name in chart.minimal]
    funcs = tuple(sympy.Function(name, real=True)(t) for name in names)
    S = tuple(sympy.Symbol(f"S_{name}", real=True) for name in chart.minimal)
    V = tuple(sympy.Symbol(f"V_{name}", real=True) for name in chart.minimal)
    A = tuple(sympy.Symbol(f"A_{name}", real=True) for name in chart.minimal)
    # Outermost first: xreplace matches the second derivative before the function inside it.
    to_symbols = {}
    for f, s_, v_, a_ in zip(funcs, S, V, A):
        to_symbols[f.diff(t, 2)] = a_
        to_symbols[f.diff(t)] = v_
        to_symbols[f] = s_

    embedded = chart.embed(params, t, funcs)
    assert set(embedded) == set(system.coordinate_names), f"the chart must give every coordinate of {system.name}"
    phi = [sympy.sympify(embedded[name]) for name in system.coordinate_names]
    phi_dot = [sympy.diff(expr, t) for expr in phi]
    on_motion = dict(zip(system.coordinates, phi)) | dict(zip(system.velocities, phi_dot))

    lagrangian_r = system.lagrangian0.xreplace(on_motion)
    forces = [force.xreplace(on_motion) for force in system.forces]
    equations = []
    for f, fd in zip(funcs, (f.diff(t) for f in funcs)):
        projected_force = sum((force * sympy.diff(q, f) for force, q in zip(forces, phi)), sympy.Integer(0))
        momentum = sympy.diff(lagrangian_r, fd)
        equations.append((sympy.diff(momentum, t) + mu * momentum - sympy.diff(lagrangian_r, f) - projected_force).xreplace(to_symbols))
    mass = sympy.Matrix(len(A), len(A), lambda i, j: sympy.diff(equations[i], A[j]))
    bias = sympy.Matrix([e.xreplace({a: 0 for a in A}) for e in equations])
    solved = mass.LUsolve(-bias) if chart.symbolic else None

    full_accelerations = []
    for expr in phi:
        acceleration = sympy.diff(expr, t, 2).xreplace(to_symbols)
        if solved is not None:
            acceleration = acceleration.xreplace(dict(zip(A, solved)))
        full_accelerations.append(acceleration)

    residuals = []
    for i, (q, qd) in enumerate(zip(system.coordinates, system.velocities)):
        momentum = sympy.diff(system.lagrangian0, qd).xreplace(on_motion)
        generalized = sympy.diff(system.lagrangian0, q).xreplace(on_motion)
        residual = (sympy.diff(momentum, t) + mu * momentum - generalized - forces[i]).xreplace(to_symbols)
        if solved is not None:
            residual = residual.xreplace(dict(zip(A, solved)))
        residuals.append(residual)

    jacobian = sympy.Matrix(
        len(system.constraints), len(phi),
        lambda k, i: sympy.diff(system.constraints[k], system.coordinates[i]).xreplace(on_motion).xreplace(to_symbols),
    )
    return Reference(
        positions=S,
        velocities=V,
        coordinates=tuple(expr.xreplace(to_symbols) for expr in phi),
        coordinate_velocities=tuple(expr.xreplace(to_symbols) for expr in phi_dot),
        accelerations=tuple(full_accelerations),
        residuals=tuple(residuals),
        jacobian=jacobian,
        minimal_accelerations=A,
        reduced_mass=mass,
        reduced_bias=bias,
        solved=solved is not None,
    )


def _minimal_accelerations(ref: Reference, point: Mapping[sympy.Symbol, sympy.Expr]) -> dict[sympy.Symbol, float]:
    """Solve the reduced equations numerically at a point (charts too big to solve symbolically)."""
    if ref.solved:
        return {}
    m = numpy.array(ref.reduced_mass.xreplace(point).evalf(30), dtype=float)
    b = numpy.array(ref.reduced_bias.xreplace(point).evalf(30), dtype=float).reshape(-1)
    return {a: sympy.Float(value, 30) for a, value in zip(ref.minimal_accelerations, numpy.linalg.solve(m, -b))}


def _random_point(path: Path, rng: random.Random, mu_value: float) -> dict[sympy.Symbol, sympy.Expr]:
    system, chart = loaded(str(path)), _chart(path)
    ref = reference(path)
    point: dict[sympy.Symbol, sympy.Expr] = {}
    for parameter in system.parameters:
        low, high = chart.ranges.get(parameter.name, DEFAULT_PARAMETER_RANGE)
        point[parameter.symbol] = sympy.Float(rng.uniform(low, high), 30)
    for name, s_, v_ in zip(chart.minimal, ref.positions, ref.velocities):
        low, high = chart.ranges.get(name, DEFAULT_COORDINATE_RANGE)
        point[s_] = sympy.Float(rng.uniform(low, high), 30)
        point[v_] = sympy.Float(rng.uniform(*VELOCITY_RANGE), 30)
    point[system.time] = sympy.Float(rng.uniform(*TIME_RANGE), 30)
    point[system.mu] = sympy.Float(mu_value, 30)
    return point


def _number(expr: sympy.Expr, point: Mapping[sympy.Symbol, sympy.Expr]) -> float:
    value = sympy.sympify(expr).xreplace(dict(point)).evalf(30)
    assert value.is_number and not value.free_symbols, f"{expr} is not a number at {point}"
    return float(value)


def _close(a: float, b: float, scale: float = 1.0) -> bool:
    return abs(a - b) <= RELATIVE_TOLERANCE * max(1.0, abs(a), abs(b), scale)


def _full_state(path: Path, point: Mapping[sympy.Symbol, sympy.Expr]) -> dict[sympy.Symbol, sympy.Expr]:
    """The system's q and dot(q) at a manifold point, plus t, mu and the parameters."""
    system, ref = loaded(str(path)), reference(path)
    state = dict(point)
    for q, qd, expr, expr_dot in zip(system.coordinates, system.velocities, ref.coordinates, ref.coordinate_velocities):
        state[q] = sympy.Float(_number(expr, point), 30)
        state[qd] = sympy.Float(_number(expr_dot, point), 30)
    return state


def _reference_values(path: Path, point: Mapping[sympy.Symbol, sympy.Expr]) -> tuple[list[float], list[float], float]:
    """Accelerations and multipliers lambda_k of the minimal route, and the leftover residual."""
    system, ref = loaded(str(path)), reference(path)
    point = dict(point) | _minimal_accelerations(ref, point)
    accelerations = [_number(a, point) for a in ref.accelerations]
    residual = numpy.array([_number(r, point) for r in ref.residuals])
    if ref.jacobian.rows == 0:
        return accelerations, [], float(numpy.abs(residual).max())
    jacobian = numpy.array(ref.jacobian.xreplace(point).evalf(30), dtype=float)
    scaled, *_ = numpy.linalg.lstsq(jacobian.T, residual, rcond=None)
    leftover = float(numpy.abs(jacobian.T @ scaled - residual).max() / max(1.0, numpy.abs(residual).max()))
    grow = float(sympy.exp(point[system.mu] * point[system.time]))
    return accelerations, [float(value) * grow for value in scaled], leftover


def _derived_values(derivation, state: Mapping[sympy.Symbol, sympy.Expr]) -> tuple[list[float], list[float]]:
    """holocon's accelerations and lambda_k at a state: the explicit expressions, or the mass-matrix form solved numerically."""
    if derivation.form == "explicit":
        return [_number(a, state) for a in derivation.accelerations], [_number(lam, state) for lam in derivation.multipliers]
    n, m = derivation.mass_matrix.rows, derivation.constraint_jacobian.rows
    mass = numpy.array(derivation.mass_matrix.xreplace(dict(state)).evalf(30), dtype=float)
    jacobian = numpy.array(derivation.constraint_jacobian.xreplace(dict(state)).evalf(30), dtype=float).reshape(m, n)
    forcing = numpy.array([_number(f, state) for f in derivation.forcing])
    bias = numpy.array([_number(c, state) for c in derivation.constraint_bias])
    matrix = numpy.block([[mass, -jacobian.T], [jacobian, numpy.zeros((m, m))]])
    solution = numpy.linalg.solve(matrix, numpy.concatenate([forcing, -bias]))
    system = derivation.system
    grow = float(sympy.exp(sympy.sympify(derivation.mu).xreplace(dict(state)) * state[system.time]))
    return list(solution[:n]), [float(value) * grow for value in solution[n:]]


def test_every_system_has_a_chart() -> None:
    missing = [path.name for path in SYSTEM_FILES if _stem(path) not in CHARTS]
    assert not missing, f"systems without a minimal-coordinate chart in tests/test_systems.py: {missing}"
    stale = sorted(set(CHARTS) - {_stem(path) for path in SYSTEM_FILES})
    assert not stale, f"charts for systems that do not exist: {stale}"
    assert len(SYSTEM_FILES) >= 22


@pytest.mark.slow
def test_chart_parametrizes_the_manifold(system_path: Path) -> None:
    """Phi satisfies every constraint identically and has as many minimal coordinates as freedoms."""
    system, chart, ref = loaded(str(system_path)), _chart(system_path), reference(system_path)
    assert len(chart.minimal) == len(system.coordinates) - len(system.constraints)
    on_manifold = dict(zip(system.coordinates, ref.coordinates))
    rng = random.Random(f"rank-{system_path.stem}")
    for constraint in system.constraints:
        if chart.exact_closure:
            assert sympy.simplify(constraint.xreplace(on_manifold)) == 0, f"chart leaves {constraint} = 0"
            continue
        for _ in range(POINTS):
            residual = _number(constraint.xreplace(on_manifold), _random_point(system_path, rng, 0.3))
            assert abs(residual) < 1e-20, f"chart leaves {constraint} = {residual}"
    point = _random_point(system_path, rng, 0.3)
    assert ref.reduced_mass.xreplace(point).evalf(30).rank(iszerofunc=lambda v: abs(v) < 1e-20) == len(chart.minimal)


@pytest.mark.parametrize("mu_case", ["mu=0", "mu!=0"])
def test_accelerations_and_multipliers_at_random_manifold_points(system_path: Path, mu_case: str) -> None:
    """holocon's accelerations and lambda_k equal the minimal-coordinate route's, mu symbolic then substituted."""
    system, derivation = loaded(str(system_path)), derived(str(system_path))
    rng = random.Random(f"{system_path.stem}-{mu_case}")
    for _ in range(POINTS):
        mu_value = 0.0 if mu_case == "mu=0" else rng.uniform(*MU_RANGE)
        point = _random_point(system_path, rng, mu_value)
        state = _full_state(system_path, point)
        accelerations, multipliers, leftover = _reference_values(system_path, point)
        assert leftover < 1e-9, f"the minimal-route accelerations leave a tangential residual {leftover}"
        got, got_multipliers = _derived_values(derivation, state)
        assert len(got) == len(accelerations) == len(system.coordinates)
        for name, want, value in zip(system.coordinate_names, accelerations, got):
            assert _close(value, want), f"ddot({name}): holocon {value} != minimal route {want} at {point}"
        assert len(got_multipliers) == len(multipliers) == len(system.constraints)
        for k, (want, value) in enumerate(zip(multipliers, got_multipliers)):
            assert _close(value, want), f"lambda_{k + 1}: holocon {value} != minimal route {want} at {point}"


def test_numeric_mu_and_mu_zero_limit(system_path: Path) -> None:
    """with_mu(d, value) and the stored mu -> 0 limit agree with the minimal route too."""
    system, derivation = loaded(str(system_path)), derived(str(system_path))
    rng = random.Random(f"with-mu-{system_path.stem}")
    mu_value = 0.375
    fixed = with_mu(derivation, mu_value)
    if derivation.form == "mass_matrix":  # no explicit expressions: the linear system with mu substituted
        point = _random_point(system_path, rng, mu_value)
        state = _full_state(system_path, point)
        accelerations, multipliers, _ = _reference_values(system_path, point)
        got, got_multipliers = _derived_values(fixed, state)
        assert all(system.mu not in sympy.sympify(f).free_symbols for f in fixed.forcing)
        assert all(_close(value, want) for value, want in zip(got + got_multipliers, accelerations + multipliers))
        assert derivation.mu_zero.agrees_with_natural_lagrangian is True
        return
    for values, mu_ in ((fixed, mu_value), (derivation.mu_zero, 0.0)):
        point = _random_point(system_path, rng, mu_)
        state = _full_state(system_path, point)
        accelerations, multipliers, _ = _reference_values(system_path, point)
        for want, expr in zip(accelerations, values.accelerations):
            assert system.mu not in sympy.sympify(expr).free_symbols
            assert _close(_number(expr, state), want)
        for want, expr in zip(multipliers, values.multipliers):
            assert _close(_number(expr, state), want)
    assert derivation.mu_zero.agrees_with_natural_lagrangian is True


SYMBOLIC = sorted(stem for stem, chart in CHARTS.items() if chart.symbolic)


def _simplified(expr: sympy.Expr) -> sympy.Expr:
    """sympy.simplify, with multiple angles expanded first where it does not reach 0 (cos(2a) tan(a) + tan(a) - sin(2a))."""
    simplified = sympy.simplify(expr)
    return simplified if simplified == 0 else sympy.simplify(sympy.expand_trig(simplified))


@pytest.mark.parametrize("stem", slow_cases(SYMBOLIC, {"cone", "double-atwood", "drag-pendulum", "helix", "pendulum"}))
def test_symbolic_agreement_where_small(stem: str) -> None:
    """For the small systems the accelerations and multipliers agree exactly, with mu symbolic.

    The charts marked symbolic=False (Cartesian double and spherical pendulum, the shaken pendulum)
    give trigonometric expressions too large to simplify quickly; the numeric tests cover them.
    """
    system_path = SYSTEMS_DIR / f"{stem}.yaml"
    system, derivation, ref = loaded(str(system_path)), derived(str(system_path)), reference(system_path)
    on_manifold = dict(zip(system.coordinates, ref.coordinates)) | dict(zip(system.velocities, ref.coordinate_velocities))
    for name, want, got in zip(system.coordinate_names, ref.accelerations, derivation.accelerations):
        difference = _simplified(got.xreplace(on_manifold) - want)
        assert difference == 0, f"ddot({name}) differs from the minimal route by {difference}"
    if not system.constraints:
        return
    grow = sympy.exp(system.mu * system.time)
    jacobian = ref.jacobian
    residual = sympy.Matrix(ref.residuals)
    # J J^T Lambda = J r is the least-squares form of J^T Lambda = r; the residual check is exact too.
    scaled = (jacobian * jacobian.T).LUsolve(jacobian * residual).applyfunc(sympy.simplify)
    assert (jacobian.T * scaled - residual).applyfunc(sympy.simplify) == sympy.zeros(len(residual), 1)
    for k, (want, got) in enumerate(zip(scaled, derivation.multipliers)):
        difference = _simplified(got.xreplace(on_manifold) - grow * want)
        assert difference == 0, f"lambda_{k + 1} differs from the minimal route by {difference}"
