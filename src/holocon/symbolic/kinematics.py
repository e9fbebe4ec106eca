"""The state symbols of a system, the total time derivative along its motion, and the Lagrangian's derivatives:
the Euler-Lagrange expressions, the velocity Hessian (the mass matrix), the energy function, and the Lagrangian
written in the independent coordinates where the constraints give the others.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy

from holocon.model import System
from holocon.symbolic.calculus import total_derivative


@dataclass(frozen=True)
class Kinematics:
    """The state symbols of a system and the total time derivative along its motion."""

    time: sympy.Symbol
    q: tuple[sympy.Symbol, ...]
    qd: tuple[sympy.Symbol, ...]
    qdd: tuple[sympy.Symbol, ...]

    def d_dt(self, expr: sympy.Expr) -> sympy.Expr:
        return total_derivative(expr, self.time, self.q, self.qd, self.qdd)

    def d_dt_at_rest(self, expr: sympy.Expr) -> sympy.Expr:
        """d/dt with the accelerations set to zero (the bias c of J qdd + c)."""
        return total_derivative(expr, self.time, self.q, self.qd, None)

    @classmethod
    def of(cls, system: System) -> Kinematics:
        return cls(system.time, system.coordinates, system.velocities, system.accelerations)


def lagrange_expressions(
    lagrangian0: sympy.Expr, kin: Kinematics, mu: sympy.Expr, momenta0: Sequence[sympy.Expr] | None = None,
) -> tuple[sympy.Expr, ...]:
    """d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i over kin's coordinates, as formed (not expanded)."""
    momenta0 = velocity_derivatives(lagrangian0, kin.qd) if momenta0 is None else momenta0
    return tuple(kin.d_dt(momentum0) + mu * momentum0 - sympy.diff(lagrangian0, q) for q, momentum0 in zip(kin.q, momenta0))


def euler_lagrange(
    system: System, kin: Kinematics, mu: sympy.Expr, momenta0: Sequence[sympy.Expr] | None = None,
) -> tuple[sympy.Expr, ...]:
    """E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i, i.e. the paper's (5)-(6) over exp(mu t), expanded."""
    return tuple(sympy.expand(e) for e in lagrange_expressions(system.lagrangian0, kin, mu, momenta0))


@dataclass(frozen=True)
class Reduction:
    """A system written in its independent coordinates, where the constraints give the others explicitly."""

    kinematics: Kinematics  # of the independent coordinates
    lagrangian0: sympy.Expr  # L0 with the dependent coordinates and velocities substituted (not simplified)
    forces: tuple[sympy.Expr, ...]  # generalized forces of the independent coordinates: Q_j = sum_i Q_i dq_i/dq_j


def reduce_to_independent(
    system: System, independent: Sequence[sympy.Symbol], dependent: Mapping[sympy.Symbol, sympy.Expr],
) -> Reduction:
    """Substitute q_dep(q_ind, t) and their total time derivatives into L0 and the forces (virtual work)."""
    index = {q: i for i, q in enumerate(system.coordinates)}
    kin = Kinematics(
        system.time,
        tuple(independent),
        tuple(system.velocities[index[q]] for q in independent),
        tuple(system.accelerations[index[q]] for q in independent),
    )
    substitution = dict(dependent)
    substitution.update({system.velocities[index[q]]: kin.d_dt(expr) for q, expr in dependent.items()})
    full = {q: dependent.get(q, q) for q in system.coordinates}
    forces = tuple(
        sum((Q.xreplace(substitution) * sympy.diff(full[q], qj) for Q, q in zip(system.forces, system.coordinates)), sympy.Integer(0))
        for qj in kin.q
    )
    return Reduction(kin, system.lagrangian0.xreplace(substitution), forces)


def velocity_derivatives(lagrangian0: sympy.Expr, velocities: Sequence[sympy.Symbol]) -> tuple[sympy.Expr, ...]:
    """dL0/d(dot(q_i)), the scaled momenta p_i exp(-mu t)."""
    return tuple(sympy.diff(lagrangian0, qd) for qd in velocities)


def energy_function(
    lagrangian0: sympy.Expr, velocities: Sequence[sympy.Symbol], first: Sequence[sympy.Expr] | None = None,
) -> sympy.Expr:
    """h0 = sum dot(q_i) dL0/d(dot(q_i)) - L0, the energy function of L0 (first: those derivatives, if known)."""
    first = velocity_derivatives(lagrangian0, velocities) if first is None else first
    return sum((v * p for v, p in zip(velocities, first)), sympy.Integer(0)) - lagrangian0


def velocity_hessian(first: Sequence[sympy.Expr], velocities: Sequence[sympy.Symbol]) -> sympy.Matrix:
    """d2 L0/d(dot(q_i)) d(dot(q_j)) from the first derivatives, each pair once (n**2 second derivatives of L0 were slow)."""
    n = len(velocities)
    present = [getattr(expr, "free_symbols", set()) for expr in first]
    upper = {
        (i, j): sympy.diff(first[i], velocities[j]) if velocities[j] in present[i] else sympy.Integer(0)
        for i in range(n) for j in range(i, n)
    }
    return sympy.Matrix(n, n, lambda i, j: upper[min(i, j), max(i, j)])


def velocity_degree(expr: sympy.Expr, velocities: Sequence[sympy.Symbol]) -> int | None:
    """The degree d with expr(q, c dot(q), t) = c**d expr, read off the tree (a sum whose terms all have degree d,
    a product, an integer power), or None where the tree does not show one (it may still be homogeneous).

    Exact where it answers, and linear in the size: the expand that checks sum dot(q) dT/d(dot q) = 2 T
    otherwise was a fifth of the energy balance of an n-link pendulum.
    """
    moving = set(velocities)
    known: dict[sympy.Expr, int | None] = {}

    def degree(node: sympy.Expr) -> int | None:
        if node in known:
            return known[node]
        if node in moving:
            found: int | None = 1
        elif not (node.free_symbols & moving):
            found = 0
        elif node.is_Add:
            degrees = {degree(arg) for arg in node.args}
            found = degrees.pop() if len(degrees) == 1 else None
        elif node.is_Mul:
            parts = [degree(arg) for arg in node.args]
            found = None if None in parts else sum(parts)  # type: ignore[arg-type]
        elif node.is_Pow and node.exp.is_Integer and node.exp >= 0:
            base = degree(node.base)
            found = None if base is None else base * int(node.exp)
        else:
            found = None
        known[node] = found
        return found

    return degree(expr)
