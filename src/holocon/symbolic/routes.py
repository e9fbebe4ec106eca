"""The routes of the exact solve for the accelerations and scaled multipliers Lambda_k: the reduced (null-space)
route for a coordinate-free block J_d, the Schur complement of a diagonal M, the whole augmented system;
and explicit_estimate, the bound on the terms they would build (see holocon.symbolic.derive).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import sympy
from sympy.polys.fields import FracElement, sfield
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.exceptions import DMNonInvertibleMatrixError
from sympy.polys.polyerrors import BasePolynomialError
from sympy.polys.rings import PolyElement

from holocon.errors import DerivationError
from holocon.symbolic import rational
from holocon.symbolic.calculus import at_value, expanded_size, permanent_size
from holocon.symbolic.linear import (
    ADJUGATE_MAX_SIZE,
    adjugate_solve,
    augmented_matrix,
    has_dummies,
    in_one_field,
    over_integers,
    solve_fraction_free,
    solve_linear_fractions,
)
from holocon.symbolic.simplify import quick_cancel, reduce_fraction, shortest, tidy, tidy_fraction


def _solve_augmented(mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix) -> list[sympy.Expr]:
    """Accelerations then scaled multipliers Lambda_k, as exact rational functions (the full system at once)."""
    return _augmented_fractions(mass, forcing, jacobian, bias)[0]


def _augmented_fractions(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
) -> tuple[list[sympy.Expr], list[FracElement] | None]:
    """_solve_augmented's results, and the fractions they are the expressions of where the solve has them."""
    m = jacobian.rows
    if m:
        matrix = augmented_matrix(mass, jacobian)
        rhs = sympy.Matrix.vstack(forcing, -bias)
    else:
        matrix, rhs = mass, forcing
    (values,), fractions = solve_linear_fractions(matrix, rhs)
    return values, fractions[0] if fractions is not None else None


@dataclass(frozen=True)
class ReducedSolve:
    """The null-space form of the linear system: qdd_d = A qdd_i + a0 and S^T M S qdd_i = S^T (b + Q - M s0),
    held in one field of rational functions (DomainMatrix), where the solve runs; `to_matrix` turns a
    DomainMatrix of that field back into a sympy matrix."""

    independent: tuple[int, ...]  # indices of the independent coordinates
    dependent: tuple[int, ...]  # indices of the dependent ones (the columns of J_d)
    mass: DomainMatrix  # M
    forcing: DomainMatrix  # b + Q
    block_t: DomainMatrix  # J_d^T
    dependent_map: DomainMatrix  # A = -J_d^-1 J_i
    dependent_offset: DomainMatrix  # a0 = -J_d^-1 c
    reduced_matrix: DomainMatrix  # S^T M S, (n - m) x (n - m)
    reduced_rhs: DomainMatrix  # S^T (b + Q - M s0)
    to_matrix: Callable[[DomainMatrix], sympy.Matrix]

    @property
    def matrix(self) -> sympy.Matrix:
        """S^T M S as a sympy matrix."""
        return self.to_matrix(self.reduced_matrix)

    @property
    def rhs(self) -> sympy.Matrix:
        """S^T (b + Q - M s0) as a sympy matrix."""
        return self.to_matrix(self.reduced_rhs)


def reduced_solve(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix, dependent: Sequence[int],
) -> ReducedSolve:
    """The reduced equations in the independent accelerations, for a block J_d with a coordinate-free determinant."""
    n, m = jacobian.cols, jacobian.rows
    dependent = tuple(dependent)
    independent = tuple(i for i in range(n) if i not in dependent)
    (mass_f, forcing_f, jacobian_f, bias_f), to_matrix = in_one_field(mass, forcing, jacobian, bias)
    field = mass_f.domain
    constraint_rows = list(range(m))
    # J_d^-1 [J_i | c] in one elimination (its determinant is free of the coordinates: a small exact inverse)
    block = jacobian_f.extract(constraint_rows, list(dependent))
    right = jacobian_f.extract(constraint_rows, list(independent)).hstack(bias_f)
    reduced_rows, pivots = block.hstack(right).rref()
    if len(pivots) < m or pivots[-1] >= m:
        raise DerivationError("the constraint block of the dependent coordinates is singular")
    k = len(independent)
    dependent_map = -reduced_rows.extract(constraint_rows, list(range(m, m + k)))
    dependent_offset = -reduced_rows.extract(constraint_rows, [m + k])
    zero, one = field.zero, field.one
    basis_rows = [[zero] * k for _ in range(n)]
    offset_rows = [[zero] for _ in range(n)]
    for column, i in enumerate(independent):
        basis_rows[i][column] = one
    map_rows, offset_values = dependent_map.to_list(), dependent_offset.to_list()
    for row, i in enumerate(dependent):
        basis_rows[i] = list(map_rows[row])
        offset_rows[i] = list(offset_values[row])
    basis = DomainMatrix(basis_rows, (n, k), field)
    offset = DomainMatrix(offset_rows, (n, 1), field)
    return ReducedSolve(
        independent, dependent, mass_f, forcing_f, block.transpose(), dependent_map, dependent_offset,
        basis.transpose() * mass_f * basis, basis.transpose() * (forcing_f - mass_f * offset), to_matrix,
    )


def _solve_reduced(reduced: ReducedSolve) -> list[sympy.Expr]:
    """Accelerations then Lambda_k by the reduced route: only the (n - m) x (n - m) system is solved, in the field."""
    found = dict(_reduced_in_order(reduced))
    return [found[index] for index in range(len(found))]


def _reduced_in_order(reduced: ReducedSolve) -> Iterator[tuple[int, sympy.Expr]]:
    """The reduced route's results as they are found: (index among accelerations then Lambda_k, value), lazily."""
    for index, value, _ in _reduced_fractions_in_order(reduced):
        yield index, value


def _reduced_fractions_in_order(reduced: ReducedSolve) -> Iterator[tuple[int, sympy.Expr, FracElement | None]]:
    """_reduced_in_order's results with the fractions they are the expressions of, where no Dummy stands in them."""
    field = reduced.mass.domain
    if over_integers(field) and reduced.reduced_matrix.shape[0] <= ADJUGATE_MAX_SIZE:
        found: Iterable[tuple[int, FracElement]] = _reduced_over_one_denominator(reduced)
        own = not has_dummies(field.field.symbols)
    else:
        accelerations, multipliers = _solve_reduced_in_field(reduced)
        found, own = enumerate([*accelerations, *multipliers]), False
    for index, value in found:
        yield index, reduced.to_matrix(DomainMatrix([[value]], (1, 1), field))[0, 0], value if own else None  # Dummies back


def _solve_reduced_in_field(reduced: ReducedSolve) -> tuple[list, list]:
    """The reduced route by the field's own elimination, which cancels after every operation."""
    try:
        independent_accelerations = reduced.reduced_matrix.lu_solve(reduced.reduced_rhs)
    except (DMNonInvertibleMatrixError, ZeroDivisionError):
        raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers") from None
    dependent_accelerations = reduced.dependent_map * independent_accelerations + reduced.dependent_offset
    n = len(reduced.independent) + len(reduced.dependent)
    rows: list[list] = [[] for _ in range(n)]
    for indices, solved in ((reduced.independent, independent_accelerations), (reduced.dependent, dependent_accelerations)):
        for i, row in zip(indices, solved.to_list()):
            rows[i] = list(row)
    accelerations = DomainMatrix(rows, (n, 1), reduced.mass.domain)
    # J^T Lambda = M qdd - (b + Q): the m rows of the dependent coordinates determine Lambda
    dependent = list(reduced.dependent)
    residual = reduced.mass.extract(dependent, list(range(n))) * accelerations - reduced.forcing.extract(dependent, [0])
    multipliers = reduced.block_t.lu_solve(residual)
    return [row[0] for row in accelerations.to_list()], [row[0] for row in multipliers.to_list()]


def _reduced_over_one_denominator(reduced: ReducedSolve) -> Iterator[tuple[int, FracElement]]:
    """The reduced route with one cancellation per result, each result yielded as soon as it is cancelled.

    The field's elimination cancels after every operation (a gcd each: half of the double Atwood machine's derive).
    The small reduced system is solved by its adjugate over the polynomials (rows cleared of their denominators), the
    dependent accelerations and the residual of the dependent rows are sums over one denominator, each result is
    cancelled once. Yielded one by one so that a caller with a size bound can stop before the later cancellations.
    """
    field = reduced.mass.domain.field
    ring = field.ring
    (independent,) = adjugate_solve(reduced.reduced_matrix.to_list(), [[row[0] for row in reduced.reduced_rhs.to_list()]], ring)
    n = len(reduced.independent) + len(reduced.dependent)
    accelerations: list = [None] * n
    for i, value in zip(reduced.independent, independent):
        accelerations[i] = rational.lowest_terms(field, *value)
        yield i, accelerations[i]

    def pair(fraction: FracElement) -> tuple[PolyElement, PolyElement]:
        return fraction.numer, fraction.denom

    map_rows, offsets = reduced.dependent_map.to_list(), reduced.dependent_offset.to_list()
    for i, row, (offset,) in zip(reduced.dependent, map_rows, offsets):
        terms = [*((pair(a), value) for a, value in zip(row, independent)), (pair(offset),)]
        accelerations[i] = rational.lowest_terms(field, *rational.sum_of_products(terms, ring))
        yield i, accelerations[i]
    # J^T Lambda = M qdd - (b + Q): the m rows of the dependent coordinates determine Lambda
    mass, forcing = reduced.mass.to_list(), reduced.forcing.to_list()
    residual = [
        rational.sum_of_products([*((pair(entry), pair(a)) for entry, a in zip(mass[r], accelerations)), (pair(-forcing[r][0]),)], ring)
        for r in reduced.dependent
    ]
    try:
        inverse = reduced.block_t.inv().to_list()  # J_d^T, free of the coordinates' determinant: a small inverse
    except (DMNonInvertibleMatrixError, ZeroDivisionError):
        raise DerivationError("the constraint block of the dependent coordinates is singular") from None
    for k, row in enumerate(inverse):
        yield n + k, rational.lowest_terms(field, *rational.sum_of_products([(pair(c), value) for c, value in zip(row, residual)], ring))


def _solve_schur(mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix) -> list[sympy.Expr]:
    """Accelerations then Lambda_k through the Schur complement of a diagonal M (Cartesian point masses).

    qdd = M^-1 (b + Q + J^T Lambda) in J qdd = -c gives (J M^-1 J^T) Lambda = -c - J M^-1 (b + Q): the m x m
    matrix is cancelled before it is solved, instead of eliminating in the (n + m) x (n + m) system. For the
    Cartesian double pendulum the second bob's accelerations come out in 243 operations instead of 323.
    """
    inverse = sympy.diag(*[1 / mass[i, i] for i in range(mass.rows)])
    weighted = inverse * jacobian.T
    free = inverse * forcing
    # times the product of the distinct masses, J M^-1 J^T and its right side are polynomials: Cramer's rule by
    # the fraction-free adjugate (no gcds; the rigid triangle's 3 x 3 system in the field of rational functions
    # spent minutes in them), lowest terms left to tidy
    scale = sympy.Mul(*dict.fromkeys(mass[i, i] for i in range(mass.rows)))
    schur = (jacobian * weighted * scale).applyfunc(quick_cancel)
    rhs = ((-bias - jacobian * free) * scale).applyfunc(quick_cancel)
    multipliers = sympy.Matrix(solve_fraction_free(schur, rhs))
    return list(free + weighted * multipliers) + list(multipliers)


@dataclass(frozen=True)
class SchurSolution:
    """The Schur route's results on the manifold, as fractions of one field of rational functions (lowest terms)."""

    accelerations: tuple[FracElement, ...]  # qdd_i, as one fraction each
    multipliers: tuple[FracElement, ...]  # Lambda_k
    free: tuple[FracElement, ...]  # (b + Q)_i / M_ii: qdd_i = free_i + sum_k weights[i][k] Lambda_k
    weights: tuple[tuple[FracElement, ...], ...]  # J_ki / M_ii
    constraint_forces: tuple[FracElement, ...]  # sum_k Lambda_k J_ki

    def sums(self, multipliers: Sequence[sympy.Expr], mu: sympy.Symbol | None = None) -> list[sympy.Expr]:
        """free_i + sum_k J_ki Lambda_k / M_ii with the given Lambda_k expressions (mu = 0 first where mu is given)."""
        def text(fraction: FracElement) -> sympy.Expr:
            value = fraction.as_expr()
            return at_value(value, mu, 0) if mu is not None else value

        return [
            text(free) + sum((text(weight) * multiplier for weight, multiplier in zip(weights, multipliers) if weight), sympy.Integer(0))
            for free, weights in zip(self.free, self.weights)
        ]


def solve_schur_on_manifold(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    constraints: Sequence[sympy.Expr], state: Sequence[sympy.Symbol],
) -> SchurSolution | None:
    """Accelerations and Lambda_k through the Schur complement of a diagonal M, on the manifold, in one field.

    As _solve_schur, but J M^-1 J^T and its right side are reduced modulo the polynomial constraints before
    the m x m solve (4 (x1**2 + y1**2)/m1 is 4 l1**2/m1 on the manifold), and the results after it, in one
    field of rational functions whose generators are the state first (so the constraints' leading terms are
    state monomials). For the Cartesian double pendulum that takes a fifth of the terms out of its results and
    three quarters of the derive's time. None where an entry is not a rational function of its symbols over the
    rationals (functions of the state or time, floats): then _solve_schur.
    """
    n, m = jacobian.cols, jacobian.rows
    entries = [mass[i, i] for i in range(n)] + list(forcing) + list(jacobian) + list(bias) + list(constraints)
    symbols = set().union(*(entry.free_symbols for entry in entries))
    generators = [q for q in state if q in symbols] + sorted(symbols - set(state), key=lambda symbol: symbol.name)
    try:
        field, values = sfield(entries, *generators)
    except (BasePolynomialError, ValueError, TypeError, NotImplementedError):
        return None
    if not (field.domain.is_ZZ or field.domain.is_QQ):
        return None
    masses, values = values[:n], values[n:]
    forces, values = values[:n], values[n:]
    rows, values = [values[k * n:(k + 1) * n] for k in range(m)], values[m * n:]
    biases, values = values[:m], values[m:]
    divisors = [value.numer for value in values if value.numer]
    inverse = [1 / mass_i for mass_i in masses]
    free = tuple(inverse[i] * forces[i] for i in range(n))
    weights = tuple(tuple(inverse[i] * rows[k][i] for k in range(m)) for i in range(n))
    one, minus = field.one, -field.one

    def combination(terms: Sequence[Sequence[FracElement]]) -> FracElement:
        return rational.linear_combination(terms, field)  # one cancellation per entry, not one per operation

    schur = [[reduce_fraction(combination([(rows[k][i], weights[i][l]) for i in range(n)]), divisors) for l in range(m)] for k in range(m)]
    rhs = [
        reduce_fraction(combination([(minus, biases[k]), *((minus, rows[k][i], free[i]) for i in range(n))]), divisors)
        for k in range(m)
    ]
    if field.domain.is_ZZ and m <= ADJUGATE_MAX_SIZE:
        (pairs,) = adjugate_solve(schur, [rhs], field.ring)
        solved = [rational.lowest_terms(field, *pair) for pair in pairs]
    else:
        domain = field.to_domain()
        try:
            matrix = DomainMatrix(schur, (m, m), domain).lu_solve(DomainMatrix([[value] for value in rhs], (m, 1), domain))
        except (DMNonInvertibleMatrixError, ZeroDivisionError):
            raise DerivationError("the equations of motion are singular: no unique accelerations and multipliers") from None
        solved = [row[0] for row in matrix.to_list()]
    multipliers = tuple(reduce_fraction(value, divisors) for value in solved)
    accelerations = tuple(
        reduce_fraction(combination([(one, free[i]), *((weights[i][k], multipliers[k]) for k in range(m))]), divisors)
        for i in range(n)
    )
    forces = tuple(combination([(multipliers[k], rows[k][i]) for k in range(m)]) for i in range(n))
    return SchurSolution(accelerations, multipliers, free, weights, forces)


def _limit_mu(fraction: FracElement, mu: sympy.Symbol) -> FracElement | None:
    """fraction at mu = 0 in its own field, or None where mu is not one of its generators or the limit is singular."""
    field = fraction.field
    if mu not in field.symbols:
        return fraction
    try:
        return fraction.subs(field.gens[field.symbols.index(mu)], 0)
    except ZeroDivisionError:
        return None


def schur_results(schur: SchurSolution, mu: sympy.Symbol) -> tuple[list[sympy.Expr], list[sympy.Expr]]:
    """Accelerations then Lambda_k, and the same at mu = 0: tidied without converting them into a field again.

    Each acceleration is the shorter of its one fraction and free_i + sum_k J_ki Lambda_k / M_ii (for the
    Cartesian double pendulum the second bob's accelerations are 150 operations that way, 230 as one fraction).
    """
    multipliers = [tidy_fraction(value) for value in schur.multipliers]
    at_zero = [_limit_mu(value, mu) for value in schur.multipliers]
    limit_multipliers = [
        tidy_fraction(limit) if limit is not None else tidy(at_value(value, mu, 0)) for limit, value in zip(at_zero, multipliers)
    ]
    accelerations, limit_accelerations = [], []
    for value, total, limit_total in zip(schur.accelerations, schur.sums(multipliers), schur.sums(limit_multipliers, mu)):
        acceleration = shortest([tidy_fraction(value), total])
        accelerations.append(acceleration)
        # the limit takes the same form, so that it is the acceleration at mu = 0 off the manifold too
        limit = _limit_mu(value, mu) if acceleration is not total else None
        limit_accelerations.append(
            limit_total if acceleration is total else tidy_fraction(limit) if limit is not None else tidy(at_value(acceleration, mu, 0))
        )
    return accelerations + multipliers, limit_accelerations + limit_multipliers


def schur_plain(schur: SchurSolution, mu: sympy.Symbol) -> tuple[list[sympy.Expr], list[sympy.Expr]]:
    """schur_results without its simplifications: each result as its one fraction (lowest terms), the limits by mu = 0."""
    values = [value.as_expr() for value in (*schur.accelerations, *schur.multipliers)]
    limits = []
    for fraction, value in zip((*schur.accelerations, *schur.multipliers), values):
        limit = _limit_mu(fraction, mu)
        limits.append(limit.as_expr() if limit is not None else at_value(value, mu, 0))
    return values, limits


def term_counts(matrix: sympy.Matrix) -> list[list[int]]:
    """expanded_size of every entry (0 for a zero entry): the weights of explicit_estimate's permanent."""
    return [[0 if matrix[i, j] == 0 else expanded_size(matrix[i, j]) for j in range(matrix.cols)] for i in range(matrix.rows)]


def explicit_estimate(
    mass: sympy.Matrix, forcing: Sequence[sympy.Expr], jacobian: sympy.Matrix, bias: Sequence[sympy.Expr],
    dependent: Sequence[int] | None, reduced: ReducedSolve | None = None,
) -> int:
    """Estimated terms of the exact solve: permanent of the term counts of the matrix solved, times its largest right side.

    `dependent`: the columns of a coordinate-free block J_d (the reduced route), or None (the full system);
    `reduced`: that route's reduced_solve where the caller has it already (it is the solve's first half).
    Cramer's rule writes every unknown as det(matrix with one column replaced) / det(matrix), whose
    expanded terms the permanent bounds: this is the size the exact solve and its cancellation must build.
    """
    forcing = sympy.Matrix(list(forcing))
    bias = sympy.Matrix(list(bias)) if len(bias) else sympy.zeros(0, 1)
    if dependent is not None and jacobian.rows:
        reduced = reduced_solve(mass, forcing, jacobian, bias, dependent) if reduced is None else reduced
        matrix, rhs = reduced.matrix, reduced.rhs
    elif jacobian.rows:
        matrix, rhs = augmented_matrix(mass, jacobian), sympy.Matrix.vstack(forcing, -bias)
    else:
        matrix, rhs = mass, forcing
    largest = max((expanded_size(entry) for entry in rhs if entry != 0), default=1)
    return permanent_size(term_counts(matrix)) * largest


def solve_exactly(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    dependent: Sequence[int] | None, route: str = "auto",
) -> list[sympy.Expr]:
    """Accelerations then Lambda_k: by the reduced route where `dependent` is given, by the Schur complement of a
    diagonal M with several constraints, else the whole system.

    route="full" always solves the whole augmented system (the reference the other routes are tested against).
    """
    if route == "full" or not jacobian.rows:
        return _solve_augmented(mass, forcing, jacobian, bias)
    found = dict(solved_in_order(mass, forcing, jacobian, bias, dependent))
    return [found[index] for index in range(len(found))]


def solved_in_order(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    dependent: Sequence[int] | None, reduced: ReducedSolve | None = None,
) -> Iterator[tuple[int, sympy.Expr]]:
    """solve_exactly's results as (index, value) pairs, lazily where the route finds them one by one (the reduced
    route); `reduced`: that route's reduced_solve where the caller has it already."""
    for index, value, _ in solved_fractions_in_order(mass, forcing, jacobian, bias, dependent, reduced):
        yield index, value


def solved_fractions_in_order(
    mass: sympy.Matrix, forcing: sympy.Matrix, jacobian: sympy.Matrix, bias: sympy.Matrix,
    dependent: Sequence[int] | None, reduced: ReducedSolve | None = None,
) -> Iterator[tuple[int, sympy.Expr, FracElement | None]]:
    """solved_in_order's results with the fraction of a field over ZZ each value is the expression of (as_expr), where
    the route has it (None where not): a caller that converts the values into fractions again can start from these."""
    if jacobian.rows and dependent is not None:
        yield from _reduced_fractions_in_order(reduced or reduced_solve(mass, forcing, jacobian, bias, dependent))
    elif jacobian.rows >= 2 and mass.is_diagonal():
        for index, value in enumerate(_solve_schur(mass, forcing, jacobian, bias)):
            yield index, value, None
    else:
        values, fractions = _augmented_fractions(mass, forcing, jacobian, bias)
        for index, value in enumerate(values):
            yield index, value, fractions[index] if fractions is not None else None
