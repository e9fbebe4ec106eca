"""Systems written from scratch, as a user would (tests/systems/checked/*.yaml), against routes written by hand here.

Each system's model is typed out again below with sympy, without holocon's loader or derivation: its
Lagrangian L0, its constraints f_k, its forces and, where one exists in closed form, a parametrization of
the constraint manifold by minimal coordinates s (q = P(s, t)). The independent route is then

- minimal coordinates: d'Alembert's principle on q = P(s, t), P_s^T R = 0 for the full coordinates'
  residual R = d/dt dL/dqdot - dL/dq - exp(mu t) Q with q'' = P_s s'' + (the rest of d^2 P/dt^2), gives
  s'' (the minimal Lagrange equations, without the multipliers); the multipliers follow from R = J^T lambda
  (holocon's sign, least squares, the residual checked to lie in the range of J^T). The motions' check
  below forms the minimal Lagrangian L0(P, dP/dt, t) exp(mu t) itself;
- a closed loop without a closed-form parametrization (the four-bar): the full Lagrange equations with
  the constraints differentiated twice, solved at states put on the loop by mpmath's Newton at 35 digits.

States are random points of the manifold (30 digits); holocon's accelerations and multipliers (its
explicit expressions, or its mass-matrix form solved with numpy) must agree to 1e-10 relative. Two
motions are checked against scipy on the minimal-coordinate ODE, and the heavy top against its two
conserved momenta. The costlier systems (more coordinates, bigger derivations) are marked slow.
"""

from __future__ import annotations

import functools
import math
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import mpmath
import numpy
import pytest
import sympy
from helpers import REPO, derived_values
from scipy.integrate import solve_ivp
from sympy import Function, Matrix, Rational, Symbol, asin, cos, diff, sin

import holocon
from holocon.model import Derivation, System
from holocon.symbolic.derive import derive

HERE = REPO / "tests" / "systems" / "checked"
TOLERANCE = 1e-10
DIGITS = 30
t = Symbol("t", real=True)
mu = Symbol("mu", real=True)

Coordinates = Sequence[sympy.Expr]
Model = Callable[[Coordinates], sympy.Expr]


def D(q: sympy.Expr) -> sympy.Expr:
    """The time derivative of a coordinate function q(t)."""
    return diff(q, t)


@dataclass(frozen=True)
class Spec:
    """A system typed out by hand: L0, constraints, forces, and the minimal coordinates' parametrization."""

    coordinates: tuple[str, ...]
    lagrangian: Model
    constraints: tuple[Model, ...] = ()
    parametrization: Mapping[str, sympy.Expr] | None = None
    minimal: tuple[str, ...] = ()
    forces: Mapping[str, Model] = field(default_factory=dict)
    sample: Callable[[random.Random], list[float]] | None = None
    state: Callable[[random.Random], tuple[list[float], list[float]]] | None = None


S = Symbol
m, R, w, g, l, a, b, p, A, nu, B = (S(n) for n in ["m", "R", "w", "g", "l", "a", "b", "p", "A", "nu", "B"])
m1, m2, m3, l1, l2, l3 = (S(n) for n in ["m1", "m2", "m3", "l1", "l2", "l3"])
M, mb, d, al, c, k = (S(n) for n in ["M", "mb", "d", "al", "c", "k"])


def _point_mass(q: Coordinates) -> sympy.Expr:
    """Kinetic energy of a point mass m in Cartesian x, y, z minus its weight's potential."""
    return m * (D(q[0]) ** 2 + D(q[1]) ** 2 + D(q[2]) ** 2) / 2 - m * g * q[2]


def _cylindrical(q: Coordinates) -> sympy.Expr:
    """A point mass m in cylindrical rho, phi, z under gravity along -z."""
    return m * (D(q[0]) ** 2 + q[0] ** 2 * D(q[1]) ** 2 + D(q[2]) ** 2) / 2 - m * g * q[2]


def _plane_mass(q: Coordinates) -> sympy.Expr:
    """A point mass m in the vertical plane x, y."""
    return m * (D(q[0]) ** 2 + D(q[1]) ** 2) / 2 - m * g * q[1]


def _horizontal_drive(q: Coordinates) -> sympy.Expr:
    """A bob at (s + l sin(theta), -l cos(theta)): the pivot's position s and the angle."""
    s, theta = q
    return m * ((D(s) + l * cos(theta) * D(theta)) ** 2 + (l * sin(theta) * D(theta)) ** 2) / 2 + m * g * l * cos(theta)


def _rolling(q: Coordinates) -> sympy.Expr:
    """A disk (mass M, radius R) with a point mass mb at distance d from its centre, on an incline of angle al."""
    x, phi = q
    vx = D(x) * cos(al) + d * cos(phi) * D(phi)
    vy = -D(x) * sin(al) - d * sin(phi) * D(phi)
    kinetic = M * D(x) ** 2 / 2 + M * R**2 * D(phi) ** 2 / 4 + mb * (vx**2 + vy**2) / 2
    return kinetic + M * g * x * sin(al) - mb * g * (-x * sin(al) + d * cos(phi))


def _double_pendulum(q: Coordinates) -> sympy.Expr:
    """The textbook double pendulum's Lagrangian in the two angles from the downward vertical."""
    a1, a2 = q
    return ((m1 + m2) * l1**2 * D(a1) ** 2 / 2 + m2 * l2**2 * D(a2) ** 2 / 2
            + m2 * l1 * l2 * D(a1) * D(a2) * cos(a1 - a2) + (m1 + m2) * g * l1 * cos(a1) + m2 * g * l2 * cos(a2))


def _top(q: Coordinates) -> sympy.Expr:
    """The heavy symmetric top in Euler angles (precession, nutation, spin)."""
    phi, theta, psi = q
    I1, I3 = S("I1"), S("I3")
    return (I1 * (D(theta) ** 2 + D(phi) ** 2 * sin(theta) ** 2) / 2 + I3 * (D(psi) + D(phi) * cos(theta)) ** 2 / 2
            - M * g * l * cos(theta))


def _slider(q: Coordinates) -> sympy.Expr:
    """Crank with flywheel I, a rod of mass mc about the crank pin, a slider ms on a spring k about x0."""
    I, mc, ms, L, x0 = S("I"), S("mc"), S("ms"), S("L"), S("x0")
    return I * D(q[0]) ** 2 / 2 + mc * L**2 * D(q[1]) ** 2 / 6 + ms * D(q[2]) ** 2 / 2 - k * (q[2] - x0) ** 2 / 2


def _cart(q: Coordinates) -> sympy.Expr:
    """A cart M on a spring k, a Cartesian bob m hanging from it."""
    return M * D(q[0]) ** 2 / 2 + m * (D(q[1]) ** 2 + D(q[2]) ** 2) / 2 - m * g * q[2] - k * q[0] ** 2 / 2


def _chain(q: Coordinates) -> sympy.Expr:
    """Three Cartesian bobs under gravity."""
    return sum((mass * (D(q[2 * i]) ** 2 + D(q[2 * i + 1]) ** 2) / 2 - g * mass * q[2 * i + 1]
                for i, mass in enumerate((m1, m2, m3))), sympy.Integer(0))


def _ladder(q: Coordinates) -> sympy.Expr:
    """A rod (centre xc, yc, angle th) with two light sliders of mass k/50 at its ends."""
    L = S("L")
    return (m * (D(q[2]) ** 2 + D(q[3]) ** 2) / 2 + m * L**2 * D(q[4]) ** 2 / 24 + k * D(q[0]) ** 2 / 100
            + k * D(q[1]) ** 2 / 100 - m * g * q[3])


def _four_bar(q: Coordinates) -> sympy.Expr:
    """Crank, coupler and rocker as uniform rods: the coupler's energy about its centre written out."""
    t1, t2, t3 = q
    xb, yb = a * cos(t1), a * sin(t1)
    kinetic = (m1 * a**2 * D(t1) ** 2 / 6 + m2 * (D(xb) ** 2 + D(yb) ** 2 + a * b * cos(t1 - t2) * D(t1) * D(t2)
               + b**2 * D(t2) ** 2 / 3) / 2 + m3 * c**2 * D(t3) ** 2 / 6)
    return kinetic - g * (m1 * a * sin(t1) / 2 + m2 * (yb + b * sin(t2) / 2) + m3 * c * sin(t3) / 2)


FOUR_BAR = {"a": 0.31, "b": 0.87, "c": 0.62, "d": 0.79}


def _four_bar_state(rng: random.Random) -> tuple[list[float], list[float]]:
    """A state on the crossed assembly (the one of lowest potential energy, which holocon's solve takes)."""
    with mpmath.workdps(35):
        aa, bb, cc, dd = (FOUR_BAR[n] for n in "abcd")
        t1 = rng.uniform(0.5, 2.5)
        t2, t3 = mpmath.findroot(lambda x, y: [aa * mpmath.cos(t1) + bb * mpmath.cos(x) - dd - cc * mpmath.cos(y),
                                               aa * mpmath.sin(t1) + bb * mpmath.sin(x) - cc * mpmath.sin(y)], (-1.1, -2.2))
        w1 = rng.uniform(-1.5, 1.5)
        jacobian = mpmath.matrix([[-bb * mpmath.sin(t2), cc * mpmath.sin(t3)], [bb * mpmath.cos(t2), -cc * mpmath.cos(t3)]])
        w23 = mpmath.lu_solve(jacobian, mpmath.matrix([aa * mpmath.sin(t1) * w1, -aa * mpmath.cos(t1) * w1]))
        return [t1, float(t2), float(t3)], [w1, float(w23[0]), float(w23[1])]


th, ph, ps, u, v, ww = (S(n) for n in ["th", "ph", "ps", "u", "v", "ww"])
_crank_phi = asin((S("r") * sin(th) + S("e")) / S("L"))
_x1, _y1 = l1 * sin(th), -l1 * cos(th)
_x2, _y2 = _x1 + l2 * sin(ph), _y1 - l2 * cos(ph)
_x3, _y3 = _x2 + l3 * sin(ps), _y2 - l3 * cos(ps)

SPECS: dict[str, Spec] = {
    "hoop-bead": Spec(("x", "y", "z"), _point_mass,
                      (lambda q: q[0] ** 2 + q[1] ** 2 + q[2] ** 2 - R**2, lambda q: q[0] * sin(w * t) - q[1] * cos(w * t)),
                      {"x": R * sin(th) * cos(w * t), "y": R * sin(th) * sin(w * t), "z": -R * cos(th)}, ("th",)),
    "spherical-cart": Spec(("x", "y", "z"), _point_mass, (lambda q: q[0] ** 2 + q[1] ** 2 + q[2] ** 2 - l**2,),
                           {"x": l * sin(th) * cos(ph), "y": l * sin(th) * sin(ph), "z": -l * cos(th)}, ("th", "ph")),
    "torus": Spec(("rho", "phi", "z"), _cylindrical, (lambda q: (q[0] - a) ** 2 + q[2] ** 2 - b**2,),
                  {"rho": a + b * cos(ps), "phi": ph, "z": b * sin(ps)}, ("ps", "ph")),
    "helix-time": Spec(("r", "phi", "z"), _cylindrical, (lambda q: q[0] - a, lambda q: q[2] - p * (q[1] - w * t)),
                       {"r": a, "phi": ph, "z": p * (ph - w * t)}, ("ph",)),
    "kapitza": Spec(("x", "y"), _plane_mass, (lambda q: q[0] ** 2 + (q[1] - A * cos(nu * t)) ** 2 - l**2,),
                    {"x": l * sin(th), "y": A * cos(nu * t) - l * cos(th)}, ("th",)),
    "hdrive": Spec(("s", "theta"), _horizontal_drive, (lambda q: q[0] - B * sin(nu * t),),
                   {"s": B * sin(nu * t), "theta": th}, ("th",)),
    "rolling-incline": Spec(("x", "phi"), _rolling, (lambda q: q[0] - R * q[1],), {"x": R * ph, "phi": ph}, ("ph",)),
    "dpend-angles": Spec(("a1", "a2"), _double_pendulum, (), {"a1": th, "a2": ph}, ("th", "ph")),
    "slider-offset": Spec(("th", "ph", "xs"), _slider,
                          (lambda q: S("r") * cos(q[0]) + S("L") * cos(q[1]) - q[2],
                           lambda q: S("r") * sin(q[0]) + S("e") - S("L") * sin(q[1])),
                          {"th": th, "ph": _crank_phi, "xs": S("r") * cos(th) + S("L") * cos(_crank_phi)}, ("th",)),
    "quartic": Spec(("x", "y"), _plane_mass, (lambda q: q[1] - c * q[0] ** 4 + d * q[0] ** 2,),
                    {"x": u, "y": c * u**4 - d * u**2}, ("u",)),
    "quartic2": Spec(("x", "y"), _plane_mass, (lambda q: q[0] ** 4 + q[1] ** 4 - a**4,),
                     {"x": u, "y": -((a**4 - u**4) ** Rational(1, 4))}, ("u",), sample=lambda rng: [rng.uniform(-0.6, 0.6)]),
    "heavytop": Spec(("ph", "th", "ps"), _top, (), {"ph": u, "th": v, "ps": ww}, ("u", "v", "ww"),
                     sample=lambda rng: [rng.uniform(-3, 3), rng.uniform(0.2, 2.9), rng.uniform(-3, 3)]),
    "cartpend-damp": Spec(("X", "x", "y"), _cart, (lambda q: (q[1] - q[0]) ** 2 + q[2] ** 2 - l**2,),
                          {"X": u, "x": u + l * sin(th), "y": -l * cos(th)}, ("u", "th"), forces={"X": lambda q: -c * D(q[0])}),
    "caldirola-spring": Spec(("r", "th"), lambda q: m * (D(q[0]) ** 2 + q[0] ** 2 * D(q[1]) ** 2) / 2 + m * g * q[0] * cos(q[1]),
                             (lambda q: q[0] - l,), {"r": l, "th": u}, ("u",)),
    "chain6": Spec(("x1", "y1", "x2", "y2", "x3", "y3"), _chain,
                   (lambda q: q[0] ** 2 + q[1] ** 2 - l1**2, lambda q: (q[2] - q[0]) ** 2 + (q[3] - q[1]) ** 2 - l2**2,
                    lambda q: (q[4] - q[2]) ** 2 + (q[5] - q[3]) ** 2 - l3**2),
                   {"x1": _x1, "y1": _y1, "x2": _x2, "y2": _y2, "x3": _x3, "y3": _y3}, ("th", "ph", "ps")),
    "dumbbell-incline": Spec(("xa", "yb", "xc", "yc", "th"), _ladder,
                             (lambda q: q[0] - q[2] - S("L") * cos(q[4]) / 2, lambda q: q[1] - q[3] - S("L") * sin(q[4]) / 2),
                             {"xa": u + S("L") * cos(v) / 2, "yb": ww + S("L") * sin(v) / 2, "xc": u, "yc": ww, "th": v},
                             ("u", "ww", "v")),
    "fourbar": Spec(("t1", "t2", "t3"), _four_bar,
                    (lambda q: a * cos(q[0]) + b * cos(q[1]) - d - c * cos(q[2]), lambda q: a * sin(q[0]) + b * sin(q[1]) - c * sin(q[2])),
                    state=_four_bar_state),
}
_tilt = sympy.tan(S("a0") * (1 + S("eps") * sin(nu * t)))
SPECS["cone-breathing"] = Spec(("rho", "phi", "z"), _cylindrical, (lambda q: q[0] - q[2] * _tilt,),
                               {"rho": u * _tilt, "phi": ph, "z": u}, ("u", "ph"), sample=lambda rng: [rng.uniform(0.2, 1.5), rng.uniform(-3, 3)])
SPECS["kapitza-defs"] = Spec(("th",), lambda q: m * ((l * cos(q[0]) * D(q[0])) ** 2 + (-A * nu * sin(nu * t) + l * sin(q[0]) * D(q[0])) ** 2) / 2
                             - m * g * (A * cos(nu * t) - l * cos(q[0])), (), {"th": u}, ("u",))
SPECS["hyperbola"] = Spec(("x", "y"), lambda q: _plane_mass(q) - k * (q[0] ** 2 + q[1] ** 2) / 2,
                          (lambda q: q[1] - c * sympy.sqrt(1 + q[0] ** 2 / b**2),), {"x": u, "y": c * sympy.sqrt(1 + u**2 / b**2)}, ("u",))
_h, _k3, _p1, _p2, _v3, _w3 = (S(n) for n in ("h", "k3", "p1", "p2", "v3", "w3"))


def _cart_two(q: Coordinates) -> sympy.Expr:
    """A cart (X, Y on the track Y = 0), two Cartesian bobs hung from it and joined by a spring, a puck on a spring."""
    kinetic = (M * (D(q[0]) ** 2 + D(q[1]) ** 2) + m1 * (D(q[2]) ** 2 + D(q[3]) ** 2) + m2 * (D(q[4]) ** 2 + D(q[5]) ** 2)
               + m3 * (D(q[6]) ** 2 + D(q[7]) ** 2)) / 2
    return (kinetic - g * (m1 * q[3] + m2 * q[5] + m3 * q[7]) - k * (q[4] - q[2] - _h) ** 2 / 2
            - _k3 * ((q[6] - q[0]) ** 2 + q[7] ** 2) / 2)


SPECS["cart-two-pend"] = Spec(
    ("X", "Y", "x1", "y1", "x2", "y2", "x3", "y3"), _cart_two,
    (lambda q: q[1], lambda q: (q[2] - q[0]) ** 2 + (q[3] - q[1]) ** 2 - l1**2, lambda q: (q[4] - q[0] - _h) ** 2 + (q[5] - q[1]) ** 2 - l2**2),
    {"X": u, "Y": sympy.Integer(0), "x1": u + l1 * sin(_p1), "y1": -l1 * cos(_p1), "x2": u + _h + l2 * sin(_p2), "y2": -l2 * cos(_p2),
     "x3": _v3, "y3": _w3}, ("u", "p1", "p2", "v3", "w3"))
_links = (l1, l2, l3, S("l4"), S("l5"))
_masses = (m1, m2, m3, S("m4"), S("m5"))
_angles = tuple(S(f"c{i}") for i in range(1, 6))
_chain5: dict[str, sympy.Expr] = {}
for _i in range(5):
    _chain5[f"x{_i + 1}"] = sum((_links[j] * sin(_angles[j]) for j in range(_i + 1)), sympy.Integer(0))
    _chain5[f"y{_i + 1}"] = -sum((_links[j] * cos(_angles[j]) for j in range(_i + 1)), sympy.Integer(0))


def _link(i: int) -> Model:
    """The i-th rod of the five-link chain (i = 0: from the pivot)."""
    if i == 0:
        return lambda q: q[0] ** 2 + q[1] ** 2 - _links[0] ** 2
    return lambda q: (q[2 * i] - q[2 * i - 2]) ** 2 + (q[2 * i + 1] - q[2 * i - 1]) ** 2 - _links[i] ** 2


SPECS["chain5-cart"] = Spec(
    tuple(f"{axis}{i}" for i in range(1, 6) for axis in "xy"),
    lambda q: sum((_masses[i] * (D(q[2 * i]) ** 2 + D(q[2 * i + 1]) ** 2) / 2 - g * _masses[i] * q[2 * i + 1] for i in range(5)), sympy.Integer(0)),
    tuple(_link(i) for i in range(5)), _chain5, tuple(str(angle) for angle in _angles))
FAST = ("caldirola-spring", "quartic", "quartic2", "helix-time", "kapitza", "hdrive", "torus", "heavytop", "cartpend-damp",
        "rolling-incline", "kapitza-defs", "hyperbola")
SLOW = tuple(name for name in SPECS if name not in FAST)


# ---------------------------------------------------------------------------------------------------
# The independent route


def _functions(names: Sequence[str]) -> list[sympy.Expr]:
    """Coordinates as functions of t."""
    return [Function(name)(t) for name in names]


def _at(expr: sympy.Expr, coordinates: Sequence[sympy.Expr], values: Sequence[Sequence[sympy.Expr]],
        base: Mapping[sympy.Basic, sympy.Expr]) -> sympy.Expr:
    """expr with q'' , q', q (values[2], values[1], values[0]) and the constants of base put in, highest order first."""
    for order in (2, 1, 0):
        if values[order]:
            expr = expr.subs({diff(q, t, order) if order else q: value for q, value in zip(coordinates, values[order])})
    return expr.xreplace(dict(base))


def _euler_lagrange(spec: Spec, coordinates: Sequence[sympy.Expr]) -> list[sympy.Expr]:
    """d/dt dL/dqdot - dL/dq - exp(mu t) Q_i of the full coordinates, L = L0 exp(mu t)."""
    lagrangian = spec.lagrangian(coordinates) * sympy.exp(mu * t)
    rows = []
    for name, q in zip(spec.coordinates, coordinates):
        row = diff(diff(lagrangian, D(q)), t) - diff(lagrangian, q)
        if name in spec.forces:
            row -= sympy.exp(mu * t) * spec.forces[name](coordinates)
        rows.append(row)
    return rows


def _linear_solve(rows: Sequence[sympy.Expr], unknowns: Sequence[sympy.Symbol]) -> list[sympy.Expr]:
    """Solve rows = 0, linear in the unknowns, with numbers for coefficients."""
    rows = [sympy.expand(row) for row in rows]
    matrix = Matrix([[row.coeff(x) for x in unknowns] for row in rows])
    rhs = Matrix([-row.subs({x: 0 for x in unknowns}) for row in rows])
    return list(matrix.LUsolve(rhs))


@dataclass(frozen=True)
class State:
    """A point of the constraint manifold with the route's accelerations and multipliers."""

    q: list[float]
    qdot: list[float]
    t: float
    mu: float
    qddot: list[float]
    multipliers: list[float]


def _constants(system: System, time: float, rate: float) -> dict[sympy.Basic, sympy.Expr]:
    """t, mu and the file's parameter values as 30-digit numbers, keyed by the route's symbols."""
    base: dict[sympy.Basic, sympy.Expr] = {t: sympy.Float(time, DIGITS), mu: sympy.Float(rate, DIGITS)}
    base.update({S(parameter.name): sympy.Float(parameter.value, DIGITS) for parameter in system.parameters})
    return base


def _minimal_state(spec: Spec, system: System, rng: random.Random) -> State:
    """A random state in the minimal coordinates s, with s'' from d'Alembert's principle and lambda from J^T."""
    # On q = P(s, t) the full Lagrange residual R (forces included) does no work along the manifold: P_s^T R = 0
    # are the minimal coordinates' own Lagrange equations, and the residual left is the constraint force J^T lambda.
    assert spec.parametrization is not None
    q = _functions(spec.coordinates)
    full = _euler_lagrange(spec, q)
    position = spec.sample(rng) if spec.sample else [rng.uniform(-1.2, 1.2) for _ in spec.minimal]
    velocity = [sympy.Float(rng.uniform(-1.5, 1.5), DIGITS) for _ in spec.minimal]
    time, rate = rng.uniform(0, 2), rng.uniform(-0.3, 0.3)
    base = _constants(system, time, rate)
    point = {**{S(n): sympy.Float(x, DIGITS) for n, x in zip(spec.minimal, position)}, **base}
    minimal = [S(n) for n in spec.minimal]
    shape = [sympy.sympify(spec.parametrization[name]) for name in spec.coordinates]

    def number(expr: sympy.Expr) -> sympy.Expr:
        return expr.xreplace(point).evalf(DIGITS)

    tangent = Matrix([[number(diff(e, sj)) for sj in minimal] for e in shape])
    sd = Matrix(velocity)
    q_value = [number(e) for e in shape]
    qd_value = list(tangent * sd + Matrix([number(diff(e, t)) for e in shape]))
    bias = Matrix([
        number(diff(e, t, 2)) + 2 * sum((number(diff(e, sj, t)) * vj for sj, vj in zip(minimal, velocity)), sympy.Integer(0))
        + sum((number(diff(e, sj, sk)) * vj * vk for sj, vj in zip(minimal, velocity) for sk, vk in zip(minimal, velocity)), sympy.Integer(0))
        for e in shape
    ])
    unknowns = [S(f"qdd{i}") for i in range(len(q))]
    rows = [sympy.expand(_at(row, q, [q_value, qd_value, unknowns], base).evalf(DIGITS)) for row in full]
    inertia = Matrix([[row.coeff(x) for x in unknowns] for row in rows])
    rest = Matrix([row.subs({x: 0 for x in unknowns}) for row in rows])
    sdd = (tangent.T * inertia * tangent).LUsolve(-tangent.T * (inertia * bias + rest))
    qdd = tangent * sdd + bias
    multipliers: list[float] = []
    if spec.constraints:
        residual = inertia * qdd + rest
        jacobian = Matrix([[_at(diff(f(q), qi), q, [q_value, [], []], base).evalf(DIGITS) for qi in q] for f in spec.constraints])
        lam = (jacobian * jacobian.T).LUsolve(jacobian * residual)
        assert (jacobian.T * lam - residual).norm() < 1e-20 * (1 + residual.norm()), "the forces are not normal to the manifold"
        assert max(abs(_at(f(q), q, [q_value, [], []], base)) for f in spec.constraints) < 1e-20
        multipliers = [float(x) for x in lam]
    return State([float(x) for x in q_value], [float(x) for x in qd_value], time, rate, [float(x) for x in qdd], multipliers)


def _loop_state(spec: Spec, system: System, rng: random.Random) -> State:
    """A state on a closed loop, with q'' and lambda from the full Lagrange equations and f'' = 0."""
    assert spec.state is not None
    q = _functions(spec.coordinates)
    position, velocity = spec.state(rng)
    time, rate = rng.uniform(0, 2), rng.uniform(-0.3, 0.3)
    base = _constants(system, time, rate)
    acceleration = [S(f"qdd{i}") for i in range(len(q))]
    lam = [S(f"lam{k}") for k in range(len(spec.constraints))]
    rows = [row - sum((lk * diff(f(q), qi) for lk, f in zip(lam, spec.constraints)), sympy.Integer(0))
            for row, qi in zip(_euler_lagrange(spec, q), q)]
    rows += [diff(f(q), t, 2) for f in spec.constraints]
    values = [[sympy.Float(x, DIGITS) for x in position], [sympy.Float(x, DIGITS) for x in velocity], acceleration]
    solution = _linear_solve([_at(row, q, values, base).evalf(DIGITS) for row in rows], acceleration + lam)
    return State(list(position), list(velocity), time, rate, [float(x) for x in solution[: len(q)]],
                 [float(x) for x in solution[len(q):]])


# ---------------------------------------------------------------------------------------------------
# holocon's side


@functools.cache
def _system(name: str) -> System:
    """tests/systems/checked/NAME.yaml, loaded once."""
    return holocon.load_system(str(HERE / f"{name}.yaml"))


@functools.cache
def _derivation(name: str) -> Derivation:
    """The derivation with mu symbolic, once per session."""
    return derive(_system(name))


def _worst(name: str, spec: Spec, points: int) -> float:
    """The largest relative difference of holocon's accelerations and multipliers from the route's, over random states."""
    system = _system(name)
    assert tuple(system.coordinate_names) == spec.coordinates
    rng = random.Random(name)
    worst = 0.0
    for _ in range(points):
        state = _minimal_state(spec, system, rng) if spec.parametrization is not None else _loop_state(spec, system, rng)
        accelerations, multipliers = derived_values(_derivation(name), state.t, state.mu, state.q, state.qdot, DIGITS)
        assert len(multipliers) == len(state.multipliers)
        for got, want in zip([*accelerations, *multipliers], [*state.qddot, *state.multipliers]):
            worst = max(worst, abs(got - want) / max(1.0, abs(want)))
    return worst


@pytest.mark.parametrize("name", FAST)
def test_accelerations_and_multipliers_match_the_hand_route(name: str) -> None:
    """Small systems: two random states each."""
    assert _worst(name, SPECS[name], 2) <= TOLERANCE


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_accelerations_and_multipliers_match_the_hand_route_slow(name: str) -> None:
    """Bigger systems (3-10 coordinates, a closed loop): 1-10 s each, mostly 30-digit sympy evaluation of both sides."""
    assert _worst(name, SPECS[name], 3) <= TOLERANCE


def test_a_wrong_model_is_caught() -> None:
    """The comparison can fail: the quartic bead with the weight doubled in the route differs at the first state."""
    spec = SPECS["quartic"]
    wrong = Spec(spec.coordinates, lambda q: spec.lagrangian(q) - m * g * q[1], spec.constraints, spec.parametrization, spec.minimal)
    assert _worst("quartic", wrong, 1) > 1e-3


# ---------------------------------------------------------------------------------------------------
# Motions


def _minimal_ode(spec: Spec, system: System, rate: float) -> Callable[[float, numpy.ndarray], numpy.ndarray]:
    """The minimal coordinates' first-order ODE, from their own Lagrange equations, as a numpy function."""
    assert spec.parametrization is not None
    s = _functions(spec.minimal)
    q = _functions(spec.coordinates)
    on = {qi: spec.parametrization[name].subs({S(n): si for n, si in zip(spec.minimal, s)}) for name, qi in zip(spec.coordinates, q)}
    lagrangian = (spec.lagrangian(q) * sympy.exp(mu * t)).subs({D(qi): D(e) for qi, e in on.items()}).subs(on)
    rows = []
    for sj in s:
        force = sympy.Integer(0)
        for name, qi in zip(spec.coordinates, q):
            if name in spec.forces:
                force += spec.forces[name](q).subs({D(qk): D(e) for qk, e in on.items()}).subs(on) * diff(on[qi], sj)
        rows.append(diff(diff(lagrangian, D(sj)), t) - diff(lagrangian, sj) - sympy.exp(mu * t) * force)
    position = [S(f"s{j}") for j in range(len(s))]
    velocity = [S(f"v{j}") for j in range(len(s))]
    acceleration = [S(f"a{j}") for j in range(len(s))]
    base = {S(parameter.name): sympy.Float(parameter.value, 20) for parameter in system.parameters}
    base[mu] = sympy.Float(rate, 20)
    plain = [_at(row * sympy.exp(-mu * t), s, [position, velocity, acceleration], base) for row in rows]
    plain = [sympy.expand(row) for row in plain]
    matrix = Matrix([[row.coeff(x) for x in acceleration] for row in plain])
    rhs = Matrix([-row.subs({x: 0 for x in acceleration}) for row in plain])
    mass_f = sympy.lambdify((t, *position, *velocity), matrix, "numpy")
    rhs_f = sympy.lambdify((t, *position, *velocity), rhs, "numpy")
    n = len(s)

    def ode(time: float, y: numpy.ndarray) -> numpy.ndarray:
        """y = (s, s')."""
        accel = numpy.linalg.solve(numpy.array(mass_f(time, *y), dtype=float), numpy.array(rhs_f(time, *y), dtype=float).ravel())
        return numpy.concatenate([y[n:], accel])

    return ode


def _kapitza_minimal(x: Mapping[str, float]) -> tuple[list[float], list[float]]:
    """theta and theta' of the shaken pendulum: x = l sin(theta), y = A cos(nu t) - l cos(theta)."""
    theta = math.atan2(x["x"], x["A"] * math.cos(x["nu"] * x["t"]) - x["y"])
    return [theta], [x["dot(x)"] / (x["l"] * math.cos(theta))]


def _cart_minimal(x: Mapping[str, float]) -> tuple[list[float], list[float]]:
    """X, theta and their rates of the cart pendulum: x = X + l sin(theta), y = -l cos(theta)."""
    theta = math.atan2(x["x"] - x["X"], -x["y"])
    return [x["X"], theta], [x["dot(X)"], (x["dot(x)"] - x["dot(X)"]) / (x["l"] * math.cos(theta))]


@pytest.mark.parametrize(("name", "minimal_of"), [("kapitza", _kapitza_minimal), ("cartpend-damp", _cart_minimal)])
def test_solve_matches_scipy_on_the_minimal_equation(
    name: str, minimal_of: Callable[[Mapping[str, float]], tuple[list[float], list[float]]]
) -> None:
    """holocon's motion over 2 s, mapped to the minimal coordinates, against scipy's DOP853 on their own ODE."""
    spec, system = SPECS[name], _system(name)
    solution = holocon.solve(system, t_end=2.0, samples=5, use_cache=False)

    def minimal(i: int) -> tuple[list[float], list[float]]:
        """The minimal coordinates and rates of holocon's i-th sample."""
        values = {parameter.name: float(parameter.value) for parameter in system.parameters}
        return minimal_of({"t": solution.times[i], **values, **{key: float(series[i]) for key, series in solution.samples.items()}})

    position, velocity = minimal(0)
    reference = solve_ivp(_minimal_ode(spec, system, float(system.mu_value)), (0.0, 2.0), [*position, *velocity],
                          method="DOP853", t_eval=list(solution.times), rtol=1e-12, atol=1e-12)
    assert reference.success
    for i in range(len(solution.times)):
        got = [*minimal(i)[0], *minimal(i)[1]]
        for value, want in zip(got, reference.y[:, i]):
            assert abs(value - want) <= 1e-7 * max(1.0, abs(want))


def test_heavy_top_keeps_its_two_momenta() -> None:
    """With mu = 0 the top's p_phi and p_psi are conserved (phi and psi are cyclic): holocon's motion keeps both."""
    system = _system("heavytop")
    solution = holocon.solve(system, t_end=3.0, samples=31, use_cache=False)
    values = {parameter.name: float(parameter.value) for parameter in system.parameters}
    I1, I3 = values["I1"], values["I3"]
    series = solution.samples
    p_psi = [I3 * (series["dot(ps)"][i] + series["dot(ph)"][i] * math.cos(series["th"][i])) for i in range(31)]
    p_phi = [I1 * series["dot(ph)"][i] * math.sin(series["th"][i]) ** 2 + p_psi[i] * math.cos(series["th"][i]) for i in range(31)]
    assert max(abs(x - p_psi[0]) for x in p_psi) <= 1e-8 * abs(p_psi[0])
    assert max(abs(x - p_phi[0]) for x in p_phi) <= 1e-8 * abs(p_phi[0])
    assert max(series["th"]) - min(series["th"]) > 1e-3  # it nutates: the check is not of a steady precession


def test_helix_turning_has_the_textbook_acceleration() -> None:
    """Bead on a helix z = p (phi - w t): phi'' = -g p / (a^2 + p^2) whatever the turning rate, from the closed form."""
    system = _system("helix-time")
    values = {parameter.name: float(parameter.value) for parameter in system.parameters}
    solution = holocon.solve(system, t_end=1.0, samples=3, mu=0.0, use_cache=False)
    want = -values["g"] * values["p"] / (values["a"] ** 2 + values["p"] ** 2)
    phi = solution.samples["phi"]
    assert abs((phi[2] - 2 * phi[1] + phi[0]) / 0.5**2 - want) <= 1e-9 * abs(want)
