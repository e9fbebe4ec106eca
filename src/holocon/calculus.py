"""Calculus on the state (q, dot(q), ddot(q), t) shared by the stages: total time derivatives, Jacobians."""

from __future__ import annotations

from collections.abc import Sequence

import sympy


def total_derivative(
    expr: sympy.Expr,
    time: sympy.Symbol,
    coordinates: Sequence[sympy.Symbol],
    velocities: Sequence[sympy.Symbol],
    accelerations: Sequence[sympy.Symbol] | None,
) -> sympy.Expr:
    """d/dt of an expression in q, dot(q) and t along the motion (uses ddot(q); accelerations=None: at ddot(q) = 0)."""
    present = getattr(expr, "free_symbols", set())  # one walk over the tree, not two has() per coordinate
    result = sympy.diff(expr, time) if time in present else sympy.Integer(0)
    for i, (q, qd) in enumerate(zip(coordinates, velocities)):
        if q in present:
            result += sympy.diff(expr, q) * qd
        if accelerations is not None and qd in present:
            result += sympy.diff(expr, qd) * accelerations[i]
    return result


def derivative_matrix(exprs: Sequence[sympy.Expr], symbols: Sequence[sympy.Symbol]) -> sympy.Matrix:
    """d exprs_i / d symbols_j; an entry whose symbol the expression lacks is 0 without differentiating.

    sympy.diff takes ~0.5 ms even for a symbol that does not occur: most entries of a chain's Jacobian
    and mass matrix are such zeros.
    """
    entries = []
    for expr in exprs:
        present = getattr(expr, "free_symbols", set())
        entries += [sympy.diff(expr, symbol) if symbol in present else sympy.Integer(0) for symbol in symbols]
    return sympy.Matrix(len(exprs), len(symbols), entries)
