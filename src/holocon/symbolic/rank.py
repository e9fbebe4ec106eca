"""Generic ranks: the rank of a symbolic matrix at a pseudo-random rational point (deterministic), i.e. its rank for
almost every state and parameter value, in complex floating point with sympy's arithmetic as the fallback.
"""

from __future__ import annotations

import cmath
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import sympy

RANK_TOLERANCE = 1e-9  # relative pivot size below which a generic rank test counts a pivot as zero
RANK_SEED = 20261213  # of the pseudo-random points of the generic rank tests (deterministic results)
POINT_ATTEMPTS = 3  # points tried before the rank test falls back to sympy's arithmetic


def generic_point(symbols: set[sympy.Symbol], seed: int = RANK_SEED) -> dict[sympy.Symbol, sympy.Rational]:
    """A deterministic pseudo-random rational point, for generic rank tests."""
    rng = random.Random(seed)
    return {symbol: sympy.Rational(rng.randint(11, 97), rng.randint(7, 31)) for symbol in sorted(symbols, key=lambda s: s.name)}


@dataclass(frozen=True)
class GenericValues:
    """A matrix and its entries' values at one generic point, for the rank of any of its blocks."""

    matrix: sympy.Matrix
    point: Mapping[sympy.Symbol, sympy.Rational]
    rows: list[list[complex]] | None  # None where no point tried gave finite values

    @classmethod
    def of(cls, matrix: sympy.Matrix) -> GenericValues:
        symbols = matrix.free_symbols
        for attempt in range(POINT_ATTEMPTS):
            # a point where an entry is singular (1/(x - c) at x = c) is not generic: take the next one
            point = generic_point(symbols, seed=RANK_SEED + attempt)
            rows = values_at(matrix, point)
            if rows is not None:
                return cls(matrix, point, rows)
        return cls(matrix, point, None)

    def rank(self, rows: Sequence[int] | None = None, columns: Sequence[int] | None = None) -> int:
        """The generic rank of the block with these rows and columns (all by default)."""
        rows = range(self.matrix.rows) if rows is None else rows
        columns = range(self.matrix.cols) if columns is None else columns
        if not rows or not columns:
            return 0
        if self.rows is None:
            block = self.matrix.extract(list(rows), list(columns))
            try:  # sympy's exact-enough elimination at 30 digits
                return block.xreplace(self.point).evalf(30).rank(iszerofunc=lambda value: abs(value) < 1e-20)
            except TypeError:  # still undefined there (nan): the symbolic rank, slow but sure
                return block.rank(simplify=True)
        return _float_rank([[self.rows[i][j] for j in columns] for i in rows])


def values_at(matrix: sympy.Matrix, point: Mapping[sympy.Symbol, sympy.Rational]) -> list[list[complex]] | None:
    """The matrix's entries at the point in complex floating point, or None where one is not finite there."""
    values: dict[sympy.Expr, complex] = {symbol: complex(value.p / value.q) for symbol, value in point.items()}
    try:
        rows = [[complex_value_at(matrix[i, j], point, values) for j in range(matrix.cols)] for i in range(matrix.rows)]
    except (TypeError, ValueError, OverflowError, ZeroDivisionError):
        return None
    return rows if all(cmath.isfinite(value) for row in rows for value in row) else None


def float_determinant(rows: list[list[complex]]) -> complex:
    """The determinant of a square matrix of values, by Gaussian elimination with partial pivoting (rows are changed)."""
    determinant = 1 + 0j
    for column in range(len(rows)):
        pivot = max(range(column, len(rows)), key=lambda r: abs(rows[r][column]))
        if rows[pivot][column] == 0:
            return 0j
        if pivot != column:
            rows[column], rows[pivot] = rows[pivot], rows[column]
            determinant = -determinant
        determinant *= rows[column][column]
        for r in range(column + 1, len(rows)):
            factor = rows[r][column] / rows[column][column]
            rows[r] = [a - factor * b for a, b in zip(rows[r], rows[column])]
    return determinant


def generic_rank(matrix: sympy.Matrix) -> int:
    """The rank at a pseudo-random point, i.e. the rank for almost every state and parameter value."""
    if matrix.rows == 0 or matrix.cols == 0:
        return 0
    return GenericValues.of(matrix).rank()


_COMPLEX_FUNCTIONS: Mapping[type, Callable[[complex], complex]] = {
    sympy.sin: cmath.sin, sympy.cos: cmath.cos, sympy.tan: cmath.tan,
    sympy.asin: cmath.asin, sympy.acos: cmath.acos, sympy.atan: cmath.atan,
    sympy.sinh: cmath.sinh, sympy.cosh: cmath.cosh, sympy.tanh: cmath.tanh,
    sympy.exp: cmath.exp, sympy.log: cmath.log,
}


def complex_value_at(expr: sympy.Expr, point: Mapping[sympy.Symbol, sympy.Rational], values: dict[sympy.Expr, complex]) -> complex:
    """An expression's value at the point, in complex floating point, each distinct subexpression once.

    A walk over the tree with Python's cmath: sympy's xreplace + evalf cost ~1 ms an entry, which made
    the rank tests of a 16-coordinate chain take a third of a second. Nodes without a cmath twin
    (sec, atan2, Abs, sign, ...) fall back to sympy's evalf.
    """
    if expr in values:  # the point's symbols are there from the start
        return values[expr]
    if expr.is_number and not expr.has(sympy.Function):
        value = complex(expr.evalf(20)) if not expr.is_Rational else complex(expr.p / expr.q)
    elif expr.is_Add:
        value = sum((complex_value_at(arg, point, values) for arg in expr.args), 0j)
    elif expr.is_Mul:
        value = 1 + 0j
        for arg in expr.args:
            value *= complex_value_at(arg, point, values)
    elif expr.is_Pow:
        base, exponent = expr.args
        value = (
            complex_value_at(base, point, values) ** int(exponent) if exponent.is_Integer
            else complex_value_at(base, point, values) ** complex_value_at(exponent, point, values)
        )
    elif type(expr) in _COMPLEX_FUNCTIONS:
        value = _COMPLEX_FUNCTIONS[type(expr)](complex_value_at(expr.args[0], point, values))
    else:
        value = complex(expr.xreplace(point).evalf(20))
    values[expr] = value
    return value


def _float_rank(rows: list[list[complex]]) -> int:
    """Rank by Gaussian elimination with partial pivoting; pivots below RANK_TOLERANCE of the largest entry count as 0.

    Floating point is enough at a generic point: a dependent row leaves pivots near 1e-16 of the scale,
    an independent one pivots of order one (the point's values lie between 1/3 and 14).
    """
    scale = max(abs(value) for row in rows for value in row)
    if scale == 0:
        return 0
    rank = 0
    for column in range(len(rows[0])):
        pivot = max(range(rank, len(rows)), key=lambda r: abs(rows[r][column]))
        if abs(rows[pivot][column]) <= RANK_TOLERANCE * scale:
            continue
        rows[rank], rows[pivot] = rows[pivot], rows[rank]
        for r in range(rank + 1, len(rows)):
            factor = rows[r][column] / rows[rank][column]
            if factor:
                rows[r] = [a - factor * b for a, b in zip(rows[r], rows[rank])]
        rank += 1
        if rank == len(rows):
            break
    return rank
