"""Calculus on the state (q, dot(q), ddot(q), t) shared by the stages: total time derivatives."""

from __future__ import annotations

from collections.abc import Sequence

import sympy


def total_derivative(
    expr: sympy.Expr,
    time: sympy.Symbol,
    coordinates: Sequence[sympy.Symbol],
    velocities: Sequence[sympy.Symbol],
    accelerations: Sequence[sympy.Symbol],
) -> sympy.Expr:
    """d/dt of an expression in q, dot(q) and t along the motion (uses ddot(q))."""
    result = sympy.diff(expr, time)
    for q, qd, qdd in zip(coordinates, velocities, accelerations):
        if expr.has(q):
            result += sympy.diff(expr, q) * qd
        if expr.has(qd):
            result += sympy.diff(expr, qd) * qdd
    return result
