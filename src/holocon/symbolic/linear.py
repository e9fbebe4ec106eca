"""Exact linear solves over fields of rational functions (DomainMatrix): the elimination, the adjugate of small
systems over the polynomials (one cancellation per unknown), the fraction-free solve, and [M -J^T; J 0].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import sympy
from sympy.polys.fields import FracElement
from sympy.polys.matrices import DomainMatrix
from sympy.polys.rings import PolyElement, PolyRing

from holocon.errors import DerivationError
from holocon.symbolic import rational

ADJUGATE_MAX_SIZE = 4  # linear systems up to this many unknowns are solved by their adjugate (above, by elimination)


def _function_generators(matrix: sympy.Matrix) -> dict[sympy.Expr, sympy.Dummy]:
    """Each function of state or time in the matrix (cos(omega*t), exp(mu*t), sqrt(...)) -> a Dummy generator."""
    functions = sorted(
        {f for f in matrix.atoms(sympy.Function) if not f.has(sympy.I)}
        | {p for p in matrix.atoms(sympy.Pow) if not p.exp.is_Integer},
        key=sympy.default_sort_key,
    )
    return {f: sympy.Dummy(f"g{k}") for k, f in enumerate(functions)}


def solve_linear(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[sympy.Expr]:
    """Exact solution of matrix * x = rhs over the rational functions of its symbols (cancelled).

    Functions of the state and time (cos(omega*t), sin(z/c), exp(mu*t)) become generators first: left in,
    they put DomainMatrix in its expression domain, which cancels with sympy.cancel at every step (3 of the
    circling pivot's 10 s under the profiler); as symbols the elimination runs in a field of rational functions.
    """
    return solve_linear_columns(matrix, rhs)[0]


def solve_linear_columns(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[list[sympy.Expr]]:
    """solve_linear for each column of rhs, from one elimination: the solutions, column by column."""
    return solve_linear_fractions(matrix, rhs)[0]


def solve_linear_fractions(
    matrix: sympy.Matrix, rhs: sympy.Matrix,
) -> tuple[list[list[sympy.Expr]], list[list[FracElement]] | None]:
    """solve_linear_columns, and each solution as the fraction of a field over ZZ it is the expression of, where the
    solve ran in one with the functions as generators themselves (None where it did not: Dummies, other domains)."""
    (augmented,), to_matrix = in_one_field(matrix.row_join(rhs))
    domain = augmented.domain
    if over_integers(domain) and matrix.cols <= ADJUGATE_MAX_SIZE:
        # one cancellation per unknown instead of a gcd after every operation of the elimination (within derive's
        # bound on Cramer's numerators, which are what this builds)
        n, rows = matrix.cols, augmented.to_list()
        pairs = adjugate_solve([row[:n] for row in rows], [[row[n + c] for row in rows] for c in range(rhs.cols)], domain.field.ring)
        fractions = [[rational.lowest_terms(domain.field, *pair) for pair in column] for column in pairs]
        solution = DomainMatrix(fractions, (rhs.cols, n), domain)
        expressions = [list(column) for column in to_matrix(solution).tolist()]  # to_matrix puts functions back for Dummies
        return expressions, fractions if not has_dummies(domain.field.symbols) else None
    reduced, pivots = augmented.rref()
    if len(pivots) < matrix.cols or (pivots and pivots[-1] >= matrix.cols):
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    solution = to_matrix(reduced.extract(list(range(matrix.cols)), list(range(matrix.cols, matrix.cols + rhs.cols))))
    return [list(solution[:, j]) for j in range(rhs.cols)], None


def has_dummies(symbols: Sequence[sympy.Expr]) -> bool:
    """Whether generators stand in for functions (Dummies, put back by to_matrix: the expressions are not as_expr's)."""
    return any(isinstance(symbol, sympy.Dummy) for symbol in symbols)


def augmented_matrix(mass: sympy.Matrix, jacobian: sympy.Matrix) -> sympy.Matrix:
    """[M -J^T; J 0] (joined directly: BlockMatrix.as_explicit took 60 ms for a 16-coordinate chain)."""
    m = jacobian.rows
    return mass.row_join(-jacobian.T).col_join(jacobian.row_join(sympy.zeros(m, m)))


def in_one_field(*matrices: sympy.Matrix) -> tuple[list[DomainMatrix], Callable[[DomainMatrix], sympy.Matrix]]:
    """The matrices as DomainMatrices over one field of rational functions, and the way back to sympy matrices.

    Functions of the state and time are generators (as in solve_linear). Arithmetic there cancels as it goes, in
    sparse polynomials: the reduced route's residual M qdd - b - Q built as sympy expressions and converted for
    the multipliers' solve was 0.9 s of the double Atwood machine's derive.
    """
    entries = [entry for matrix in matrices for entry in matrix]
    generators: dict[sympy.Expr, sympy.Dummy] = {}
    in_field = rational.in_one_field(entries)
    if in_field is not None and in_field[0].ngens:  # the field of sfield's generators, functions of the state among them
        field, values = in_field[0].to_domain(), in_field[1]
    else:  # floats, I, radicals, number symbols: functions as Dummy generators, the domain as DomainMatrix finds it
        column = sympy.Matrix(entries)
        generators = _function_generators(column)
        if generators:
            column = column.xreplace(generators)
        flat = DomainMatrix.from_Matrix(column).to_field()
        values, field = [row[0] for row in flat.to_list()], flat.domain
    converted, start = [], 0
    for matrix in matrices:
        rows, cols = matrix.shape
        converted.append(DomainMatrix([values[start + i * cols:start + (i + 1) * cols] for i in range(rows)], (rows, cols), field))
        start += rows * cols
    back = {g: f for f, g in generators.items()}

    def to_matrix(matrix: DomainMatrix) -> sympy.Matrix:
        result = matrix.to_Matrix()
        return result.xreplace(back) if back else result

    return converted, to_matrix


def over_integers(domain: object) -> bool:
    """Whether a DomainMatrix domain is a field of rational functions over ZZ (where the adjugate solve and the
    sums over one denominator apply)."""
    return bool(getattr(domain, "is_FractionField", False) and domain.domain.is_ZZ)


def adjugate_solve(
    matrix: Sequence[Sequence[FracElement]], columns: Sequence[Sequence[FracElement]], ring: PolyRing,
) -> list[list[tuple[PolyElement, PolyElement]]]:
    """matrix^-1 times each column as adj(A') c' / det(A') over the polynomials, each row of [matrix | columns] cleared
    of its denominators first: numerator/denominator pairs, not cancelled (no gcd is taken)."""
    k = len(matrix)
    cleared = []
    for i, row in enumerate(matrix):
        entries = [*row, *(column[i] for column in columns)]
        scale = rational.lcm_of_denominators(entries, ring)
        cleared.append([value.numer * scale.exquo(value.denom) for value in entries])
    rows, determinant = _adjugate([row[:k] for row in cleared], ring)
    if not determinant:
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    return [
        [(sum((rows[i][j] * cleared[j][k + c] for j in range(k) if rows[i][j]), ring.zero), determinant) for i in range(k)]
        for c in range(len(columns))
    ]


def _adjugate(matrix: Sequence[Sequence[PolyElement]], ring: PolyRing) -> tuple[list[list[PolyElement]], PolyElement]:
    """adj(A) and det(A) of a small square matrix of polynomials by cofactors (each minor once, no division)."""
    k = len(matrix)
    minors: dict[tuple[tuple[int, ...], tuple[int, ...]], PolyElement] = {}

    def minor(rows: tuple[int, ...], cols: tuple[int, ...]) -> PolyElement:
        if not rows:
            return ring.one
        key = (rows, cols)
        if key not in minors:
            first, rest = rows[0], rows[1:]
            total = ring.zero
            for position, col in enumerate(cols):
                if matrix[first][col]:
                    term = matrix[first][col] * minor(rest, cols[:position] + cols[position + 1:])
                    total = total - term if position % 2 else total + term
            minors[key] = total
        return minors[key]

    everything = tuple(range(k))
    determinant = minor(everything, everything)
    adjugate = [
        [
            (-1 if (i + j) % 2 else 1) * minor(everything[:j] + everything[j + 1:], everything[:i] + everything[i + 1:])
            for j in range(k)
        ]
        for i in range(k)
    ]
    return adjugate, determinant


def solve_fraction_free(matrix: sympy.Matrix, rhs: sympy.Matrix) -> list[sympy.Expr]:
    """matrix^-1 rhs as adj(matrix) rhs / det(matrix), by fraction-free elimination over the polynomials of its symbols.

    For a small matrix of polynomials: no gcd is taken (the quotients are not in lowest terms); where an entry
    is not a polynomial, the field elimination of solve_linear instead.
    """
    joined = matrix.row_join(rhs)
    generators = _function_generators(joined)
    joined = joined.xreplace(generators) if generators else joined
    whole = DomainMatrix.from_Matrix(joined)
    if whole.domain.is_Field or not whole.domain.is_PolynomialRing:
        return solve_linear(matrix, rhs)
    n = matrix.cols
    adjugate, determinant = whole.extract(list(range(n)), list(range(n))).adj_det()
    if determinant == whole.domain.zero:
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers")
    numerators = (adjugate * whole.extract(list(range(n)), [n])).to_Matrix()  # products in the ring, not expand
    denominator = whole.domain.to_sympy(determinant)
    back = {g: f for f, g in generators.items()}
    return [(numerator / denominator).xreplace(back) for numerator in numerators]
