"""The canonical method: Legendre transform, Hamilton's equations with multipliers, reduced equations, energy.

With L = L0 exp(mu t) the momenta are p_i = dL/d(dot(q_i)) = exp(mu t) dL0/d(dot(q_i)) (the paper's
equation 8). For L0 quadratic in the velocities, L0 = qd.M.qd/2 + a.qd + L0(q, 0, t), they solve
linearly: dot(q) = M^-1 (p exp(-mu t) - a), and H = sum p_i dot(q_i) - L. Hamilton's equations carry
the constraint terms of the paper's equation (2):

    dot(q_i) = dH/dp_i,    dot(p_i) = -dH/dq_i + exp(mu t) Q_i + sum_k lambda_k df_k/dq_i.

Where the constraints are linear in the dependent coordinates (y = R theta) they are substituted into
L for the reduced Lagrangian; otherwise (x**2 + y**2 = l**2) no branch is guessed and a note says so.
The energy balance follows from the equations divided by exp(mu t) (E_i = Q_i + sum Lambda_k J_ki):

    d/dt(sum qd p0 - L0) = -mu sum qd_i dL0/dqd_i + sum Q_i qd_i - sum_k Lambda_k df_k/dt - dL0/dt|explicit,

using sum_i J_ki qd_i = -df_k/dt|explicit on the motion; Lambda_k = lambda_k exp(-mu t).

Where derive leaves the accelerations implicit (the mass-matrix form), so is the inversion of M, unless M is
diagonal: with L0 = qd.M.qd/2 + a.qd + L0(q, 0, t), the velocities are left as the solution of
M dot(q) = p exp(-mu t) - a, H = p.dot(q)/2 - exp(mu t) (a.dot(q)/2 + L0(q, 0, t)) and
dot(p_i) = exp(mu t) (dL0/dq_i + Q_i) + sum_k lambda_k df_k/dq_i at those velocities (Legendre.implicit).
Without constraints the reduced system is then the system itself, taken from the derivation.

Every part has a bounded effort: simplifications are skipped where their inputs are large (derive's
size estimates; the expression is then printed as formed, which is correct), the exact solves of the
Legendre transforms are estimated first like derive's, and each part (the Hamiltonian, the reduced
system, the reduced Hamiltonian, the energy balance) runs within SECTION_SECONDS of wall time. A part
that does not finish is marked unavailable with a note saying so and how to ask for it anyway
(`holocon derive --unbounded`, or canonical(derivation, seconds=None)); the other parts are unaffected.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import sympy

from holocon.budget import cpu_limit
from holocon.errors import DerivationError
from holocon.io.expr import as_expr, remembering, to_text
from holocon.model import Derivation, Equation, System, frozen_mapping
from holocon.symbolic.calculus import (
    derivative_matrix,
    expanded_size,
    operation_count,
    permanent_size,
    total_derivative,
    within,
)
from holocon.symbolic.derive import (
    EXPLICIT_MAX_TERMS,
    Kinematics,
    choose_manifold,
    energy_function,
    generic_rank,
    lagrange_expressions,
    reduce_to_independent,
    solve_linear,
    solve_linear_columns,
    term_counts,
    velocity_derivatives,
    velocity_hessian,
)
from holocon.symbolic.kinematics import velocity_degree
from holocon.symbolic.simplify import CANCEL_MAX_OPS, cancel_fraction, factor_terms, has_denominator, shortest, tidy

SPLIT_MAX_OPS = 400  # by_growth expands; above this size the tidied expression is kept whole
# _light skips cancel above this many operations x symbols: the double pendulum's multipliers in canonical
# variables (582 ops x 14 symbols) took 0.25 s each to come back unchanged, while every expression of the
# built-in systems that cancel does shorten stays below it (the largest, 540 x 10, in the shaken pendulum).
LIGHT_MAX_WORK = 6000
# ... and where the terms of its common fraction (calculus.expanded_size) times its symbols exceed this: over
# every built-in system no _light result got shorter above 350 of that measure (539 -> 321 ops at 350; none of
# the 8 calls between 390 and 7,112 shortened anything), while the flywheel pendulum's multiplier in canonical
# variables (263 ops, 7,112) took 0.95 s to come back unchanged.
LIGHT_MAX_EXPANDED_WORK = 1000
SECTION_SECONDS = 5.0  # wall time of each canonical part before it is given up as unavailable
# The explicit Legendre transform is given only while M^-1 (s - a) is at most this many times the size of M and a
# (operations, each nonzero entry at least 1): past it the implicit form, M dot(q) = p exp(-mu t) - a, says the
# same in far less text, and H and dot(p) formed from the inverse are larger still (the ratios of the shipped
# systems and of the 3-link pendulum: benchmarks/README.md, "Session 9, H6").
LEGENDRE_MAX_RATIO = 10
# CPU seconds of the exact inversion of M before the implicit form is given instead: far above what the shipped
# systems' inversions take, far below what a large coupled M's takes (the same section).
LEGENDRE_SOLVE_SECONDS = 1.0
IMPLICIT_MULTIPLIERS = (
    "the multipliers lambda_k are left implicit (mass-matrix form): Hamilton's equations hold with the symbols"
    " lambda_k, whose values solve M ddot(q) - J^T Lambda = forcing, J ddot(q) = -c (use --explicit to solve them)"
)

IMPLICIT_VELOCITY_MULTIPLIERS = (
    "the multipliers lambda_k in canonical variables are the derivation's lambda_k(q, dot(q), t) at the velocities"
    " solving M dot(q) = p exp(-mu t) - a (the inversion of M is left undone: see above)"
)


@dataclass(frozen=True)
class HamiltonEquation:
    """Hamilton's equations of one coordinate: dot(q) = dH/dp, dot(p) = -dH/dq + forces + constraint terms."""

    coordinate: sympy.Symbol
    momentum: sympy.Symbol
    coordinate_rate: sympy.Expr  # dot(q_i) = dH/dp_i
    momentum_rate: sympy.Expr  # dot(p_i), with the multiplier symbols lambda_k


@dataclass(frozen=True)
class Legendre:
    """A Legendre transform: velocities in canonical variables, H(q, p, t) and Hamilton's equations."""

    coordinates: tuple[sympy.Symbol, ...]
    momentum_symbols: tuple[sympy.Symbol, ...]  # p_<coordinate>
    momenta: tuple[sympy.Expr, ...]  # p_i = dL/d(dot(q_i)) in (q, dot(q), t)
    velocities: tuple[sympy.Expr, ...]  # dot(q_i) in (q, p, t)
    hamiltonian: sympy.Expr  # H(q, p, t); in the implicit form H(q, p, dot(q), t) at the velocities solving the system below
    equations: tuple[HamiltonEquation, ...]
    # The implicit form (implicit=True), where the inversion of M is left undone: `velocities` is empty, the
    # velocities dot(q) are the solution of mass dot(q) = velocity_rhs (= p exp(-mu t) - dL0/d(dot q) at dot(q) = 0),
    # and H and dot(p) are written in q, p, t and those velocities (dot(q_i) = dH/dp_i is dot(q_i) itself).
    implicit: bool = False
    mass_matrix: sympy.Matrix | None = None  # M of the implicit form: d2 L0/d(dot q)2
    velocity_rhs: tuple[sympy.Expr, ...] = ()
    reason: str = ""  # why the form is implicit


@dataclass(frozen=True)
class Hamiltonian:
    """The Hamiltonian of the unreduced system (all coordinates, with multipliers), or why there is none."""

    transform: Legendre | None
    multipliers: tuple[sympy.Expr, ...]  # lambda_k in (q, p, t); empty without a transform
    note: str = ""


@dataclass(frozen=True)
class Reduced:
    """The system in its independent coordinates, where the constraints solve explicitly, or why not."""

    available: bool
    note: str
    independent: tuple[sympy.Symbol, ...]
    dependent: Mapping[sympy.Symbol, sympy.Expr]  # dependent coordinate -> expression in independent ones and t
    lagrangian: sympy.Expr | None = None
    equations: tuple[Equation, ...] = ()
    accelerations: tuple[sympy.Expr, ...] = ()
    hamiltonian: Legendre | None = None
    hamiltonian_note: str = ""


@dataclass(frozen=True)
class EnergyBalance:
    """E = T + V, the split of dE/dt along the motion, and the energy function h with dh/dt."""

    source: str  # how E was formed
    kinetic: sympy.Expr | None
    potential: sympy.Expr | None
    # the rest is None where the balance is unavailable (it did not finish within its bound: see note)
    energy: sympy.Expr | None  # E(q, dot(q), t)
    dissipation: sympy.Expr | None  # -mu sum dot(q_i) dL0/d(dot(q_i)): the power dissipated through mu
    forces: sympy.Expr | None  # sum Q_i dot(q_i)
    constraints: sympy.Expr | None  # -exp(-mu t) sum lambda_k df_k/dt, with the derived multipliers
    constraints_in_multipliers: sympy.Expr | None  # the same with the symbols lambda_k
    explicit_time: sympy.Expr | None  # -dL0/dt at fixed q, dot(q)
    remainder: sympy.Expr | None  # d/dt(E - h0) along the motion; 0 when T is quadratic and V velocity-free
    rate: sympy.Expr | None  # dE/dt along the motion: the sum of the parts above
    energy_function: sympy.Expr | None  # h = sum dot(q) dL/d(dot(q)) - L = exp(mu t) h0
    energy_function_explicit_time: sympy.Expr | None  # -dL/dt at fixed q, dot(q)
    energy_function_forces: sympy.Expr | None  # exp(mu t) sum Q_i dot(q_i)
    energy_function_constraints: sympy.Expr | None  # -sum lambda_k df_k/dt, with the derived multipliers
    energy_function_rate: sympy.Expr | None  # dh/dt along the motion
    available: bool = True
    note: str = ""


@dataclass(frozen=True)
class Canonical:
    """The canonical part of a derivation: Hamiltonian, reduced system and energy balance."""

    hamiltonian: Hamiltonian
    reduced: Reduced
    energy: EnergyBalance


def _light(expr: sympy.Expr) -> sympy.Expr:
    """tidy without sympy.simplify: cancel and factor_terms only, for the many small intermediate results."""
    expr = as_expr(expr)
    if expr.is_Atom:
        return expr
    ops = operation_count(expr)
    # cancel's multivariate gcds grow with the size and with the number of symbols together
    symbols = len(expr.free_symbols)
    if ops > CANCEL_MAX_OPS or ops * symbols > LIGHT_MAX_WORK:
        return expr
    if expanded_size(expr, LIGHT_MAX_EXPANDED_WORK + 1) * symbols > LIGHT_MAX_EXPANDED_WORK:
        return expr
    cancelled, fraction = cancel_fraction(expr)
    return shortest([expr, cancelled, factor_terms(cancelled, fraction)], {expr: ops})


def _cheap(expr: sympy.Expr) -> sympy.Expr:
    """factor_terms only, near linear in the size: no cancel, whose multivariate gcds cost 40-90 ms per
    expression of a 6-chain, and no comparison of candidates by count_ops and str (a third of the rest)."""
    expr = as_expr(expr)
    return expr if expr.is_Atom else sympy.factor_terms(expr)


@dataclass(frozen=True)
class Effort:
    """How hard the canonical part simplifies: `full` for H and its coefficients, `light` for the rest."""

    full: Callable[[sympy.Expr], sympy.Expr]
    light: Callable[[sympy.Expr], sympy.Expr]
    solve_seconds: float | None = LEGENDRE_SOLVE_SECONDS  # CPU budget of each exact inversion of M (None: unbounded)


EXPLICIT_EFFORT = Effort(tidy, _light)
# Above derive's size limit (the mass-matrix form) the results are for reading and checking, not for
# printing short: tidy's factoring and _light's cancel were ~80% of the 6-chain's canonical part (1.2 s of
# 1.5 s in-process) and did not even shorten its JSON (14,294 characters with them, 14,248 with _cheap).
MASS_MATRIX_EFFORT = Effort(_cheap, _cheap)


def _effort(derivation: Derivation, solve_seconds: float | None = LEGENDRE_SOLVE_SECONDS) -> Effort:
    """The simplifiers for one derivation's canonical part, each remembering its results for that call.

    The three parts simplify the same expressions again (half of the disk's calls).
    """
    if derivation.form == "explicit":
        return Effort(remembering(EXPLICIT_EFFORT.full), remembering(EXPLICIT_EFFORT.light), solve_seconds)
    settled = _settled(_cheap)  # one memo for both: they are the same function
    return Effort(settled, settled, solve_seconds)


def _settled(simplifier: Callable[[sympy.Expr], sympy.Expr]) -> Callable[[sympy.Expr], sympy.Expr]:
    """`simplifier` remembering its results, each also as its own result: factor_terms of a factored expression
    is that expression, and the energy balance passes its factored parts through again (h, dh/dt)."""
    memo: dict[sympy.Expr, sympy.Expr] = {}

    def remembered(expr: sympy.Expr) -> sympy.Expr:
        expr = as_expr(expr)
        if expr not in memo:
            result = simplifier(expr)
            memo[expr] = result
            memo.setdefault(result, result)
        return memo[expr]

    return remembered


def momentum_symbol(coordinate: sympy.Symbol) -> sympy.Symbol:
    """The canonical momentum of a coordinate, named p_<coordinate>."""
    return sympy.Symbol(f"p_{coordinate.name}", real=True)


def by_growth(
    expr: sympy.Expr, time: sympy.Symbol, mu: sympy.Expr, simplifier: Callable[[sympy.Expr], sympy.Expr] = tidy,
    expand_products: bool = True,
) -> sympy.Expr:
    """Collect an expression by its factors exp(k mu t) (exp(-mu t) T + exp(mu t) V), each coefficient tidied.

    expand_products=False keeps a product exp(k mu t) X whole (X simplified as it is) instead of expanding it.
    """
    expr = as_expr(expr)
    if expr.is_Atom or mu == 0:
        return simplifier(expr)
    # exp(k mu t) becomes G**k first: expand would otherwise push exp(-mu t) into denominators.
    growth = sympy.Dummy("G", positive=True)

    rates = {e: _rate(e.args[0], mu * time) for e in expr.atoms(sympy.exp)}  # exp(k mu t) -> k
    marked = expr.xreplace({e: growth**rate for e, rate in rates.items() if not rate.has(time)})
    # G**k times one fraction (the velocities in canonical variables) needs no expand, which would split the fraction
    # into a sum of fractions over its denominator for the simplifier to join again
    whole = _is_one_fraction(marked) or (not expand_products and marked.is_Mul)
    groups = _growth_groups([marked], growth) if whole else None
    if groups is None:
        if operation_count(marked) > SPLIT_MAX_OPS:
            # a large product exp(k mu t) X (the mass-matrix form's energy function and its rate) splits without
            # expand: simplifying X alone, not exp(k mu t) X again after X was simplified
            groups = _growth_groups([marked], growth) if marked.is_Mul else None
            if groups is None:
                return simplifier(expr)
            ordered = sorted(groups.items(), key=lambda item: str(item[0]))
            return sympy.Add(*[sympy.exp(power * mu * time) * simplifier(c) for power, c in ordered])
        groups = _growth_groups(sympy.Add.make_args(sympy.expand(marked)), growth)
        if groups is None:
            return simplifier(expr)
    ordered = sorted(groups.items(), key=lambda item: str(item[0]))
    return sympy.Add(*[sympy.exp(power * mu * time) * simplifier(c) for power, c in ordered])


def _is_one_fraction(expr: sympy.Expr) -> bool:
    """Whether expr is a product p/q with a symbolic denominator and no fractions inside p or q."""
    if not expr.is_Mul:
        return False
    numerator, denominator = sympy.fraction(expr)
    return denominator != 1 and not has_denominator(numerator) and not has_denominator(denominator)


def _growth_groups(terms: Sequence[sympy.Expr], growth: sympy.Symbol) -> dict[sympy.Expr, sympy.Expr] | None:
    """The terms' coefficients summed by their power of growth, or None where growth is inside a coefficient."""
    groups: dict[sympy.Expr, sympy.Expr] = {}
    for term in terms:
        coefficient, power = _coefficient_and_power(term, growth)
        if coefficient.has(growth):
            return None
        groups[power] = groups.get(power, sympy.Integer(0)) + coefficient
    return groups


def _rate(exponent: sympy.Expr, unit: sympy.Expr) -> sympy.Expr:
    """cancel(exponent / unit), without calling cancel where the quotient is already a number (k*mu*t / (mu*t))."""
    rate = exponent / unit
    return rate if rate.is_Number else sympy.cancel(rate)


def _coefficient_and_power(term: sympy.Expr, base: sympy.Symbol) -> tuple[sympy.Expr, sympy.Expr]:
    """term = coefficient * base**power: term.as_coeff_exponent(base) for a product, without the collect it starts
    with (a quarter of by_growth's time on the flywheel pendulum). A coefficient that still holds base (base
    inside a sum or a function) is the caller's sign that the term does not split."""
    power, rest = sympy.Integer(0), []
    for factor in sympy.Mul.make_args(term):
        factor_base, exponent = factor.as_base_exp()
        if factor_base == base:
            power += exponent
        else:
            rest.append(factor)
    return sympy.Mul(*rest), power


def _name_clash(system: System, symbols: Sequence[sympy.Symbol]) -> str:
    taken = {system.time.name, "mu", *system.coordinate_names, *(p.name for p in system.parameters)}
    taken.update(name for name, _ in system.definitions)
    clashes = [s.name for s in symbols if s.name in taken]
    if not clashes:
        return ""
    return f"the momentum name(s) {', '.join(clashes)} are already taken by the system; rename them to get a Hamiltonian"


def _legendre(
    system: System,
    lagrangian0: sympy.Expr,
    mu: sympy.Expr,
    coordinates: Sequence[sympy.Symbol],
    velocities: Sequence[sympy.Symbol],
    forces: Sequence[sympy.Expr],
    constraint_terms: Sequence[sympy.Expr],
    effort: Effort = EXPLICIT_EFFORT,
    implicit: str = "",
    mass: sympy.Matrix | None = None,
) -> Legendre | str:
    """Legendre transform of L = L0 exp(mu t) in the given coordinates, or the reason there is none.

    `implicit` (a reason) asks for the implicit form unless M is diagonal; it is also chosen where the inversion
    is estimated too large. `mass` is M = d2 L0/d(dot q)2 where the caller has it already.
    """
    t = system.time
    n = len(coordinates)
    grow = sympy.exp(mu * t)
    momentum_symbols = tuple(momentum_symbol(q) for q in coordinates)
    clash = _name_clash(system, momentum_symbols)
    if clash:
        return clash
    first = velocity_derivatives(lagrangian0, velocities)
    mass = velocity_hessian(first, velocities) if mass is None else mass
    if mass.has(*velocities):
        return "the momenta are not linear in the velocities (L0 is not quadratic in them): no explicit Legendre transform"
    if implicit and mass.is_diagonal():
        implicit = ""  # inverting a diagonal M is a division per entry: nothing to leave implicit
    if not implicit:
        estimate = solve_estimate(mass)
        if estimate > EXPLICIT_MAX_TERMS:
            implicit = f"the exact inversion of the {n} x {n} mass matrix is estimated at {estimate:,} terms > {EXPLICIT_MAX_TERMS:,}"
    rank = generic_rank(mass)
    if rank < n:
        return (
            f"the Lagrangian is singular (d2L0/d(dot(q))2 has rank {rank} < {n}): the momenta do not determine the"
            " velocities, so there is no Hamiltonian in these coordinates"
        )
    at_rest = {qd: 0 for qd in velocities}
    linear = sympy.Matrix([derivative.xreplace(at_rest) for derivative in first])
    # Solve for the scaled momenta s = p exp(-mu t) first: the matrix is then free of exp(mu t).
    scaled = [sympy.Dummy(f"s_{q.name}") for q in coordinates]
    inverse = implicit or _bounded_inverse(mass, linear, scaled, effort.solve_seconds)
    if isinstance(inverse, str):
        return _implicit_legendre(
            lagrangian0, t, mu, coordinates, velocities, momentum_symbols, first, mass, forces, constraint_terms, effort,
            inverse,
        )
    homogeneous, free = inverse
    solved = [v + v0 for v, v0 in zip(homogeneous, free)]
    to_canonical = {s: p * sympy.exp(-mu * t) for s, p in zip(scaled, momentum_symbols)}
    velocity_of = dict(zip(velocities, solved))
    # L0 = qd.M.qd/2 + a.qd + L0(q, 0, t) (M is free of the velocities), so h0 = (s - a).qd/2 - L0(q, 0, t) at
    # qd = M^-1 (s - a): one fraction over det M. Substituting qd into L0 instead squared those fractions, whose
    # cancellation took minutes for the double Atwood machine's reduced Hamiltonian.
    rest = lagrangian0.xreplace(at_rest)
    in_momenta = {qd: v.xreplace(to_canonical) for qd, v in velocity_of.items()}
    if mu != 0 and not lagrangian0.has(mu):
        # With s = p exp(-mu t) and M symmetric, H = exp(mu t) h0 splits by its powers of exp(mu t) as it is formed:
        # exp(-mu t) p.M^-1 p/2 + p.M^-1(-a) + exp(mu t) (a.M^-1 a/2 - L0(q, 0, t)), and qd likewise; by_growth's
        # expansion of the whole found the same groups (a third of the double Atwood machine's canonical part).
        to_momenta = dict(zip(scaled, momentum_symbols))
        groups = {
            -1: sum((p * v for p, v in zip(momentum_symbols, homogeneous)), sympy.Integer(0)).xreplace(to_momenta) / 2,
            0: sum((p * v0 for p, v0 in zip(momentum_symbols, free)), sympy.Integer(0)),
            1: -sum((a * v0 for a, v0 in zip(linear, free)), sympy.Integer(0)) / 2 - rest,
        }
        hamiltonian = sympy.Add(*[sympy.exp(k * mu * t) * effort.full(c) for k, c in groups.items()])
        canonical_velocities = tuple(
            sympy.exp(-mu * t) * effort.light(v.xreplace(to_momenta)) + effort.light(v0) for v, v0 in zip(homogeneous, free)
        )
    else:
        hamiltonian0 = sum(((s - a) * v for s, a, v in zip(scaled, linear, solved)), sympy.Integer(0)) / 2 - rest
        hamiltonian = by_growth(grow * hamiltonian0.xreplace(to_canonical), t, mu, effort.full)
        canonical_velocities = tuple(by_growth(in_momenta[qd], t, mu, effort.light) for qd in velocities)
    # dH/dp = dot(q)(q, p) and dH/dq = -dL/dq at dot(q)(q, p), the Legendre duality: differentiating the
    # H above instead was a third of the 6-chain's canonical part.
    equations = tuple(
        HamiltonEquation(
            q,
            p,
            velocity,
            by_growth(grow * (sympy.diff(lagrangian0, q) + force).xreplace(in_momenta), t, mu, effort.light) + constraint_term,
        )
        for q, velocity, p, force, constraint_term in zip(coordinates, canonical_velocities, momentum_symbols, forces, constraint_terms)
    )
    momenta = tuple(grow * sympy.factor_terms(derivative) for derivative in first)
    return Legendre(tuple(coordinates), momentum_symbols, momenta, canonical_velocities, hamiltonian, equations)


def _entries_size(entries: Sequence[sympy.Expr]) -> int:
    """Operations of the entries, each nonzero entry at least 1 (a matrix of symbols is not of size 0)."""
    return sum(max(1, operation_count(entry)) for entry in entries if entry != 0)


def _bounded_inverse(
    mass: sympy.Matrix, linear: sympy.Matrix, scaled: Sequence[sympy.Symbol], seconds: float | None,
) -> tuple[list[sympy.Expr], list[sympy.Expr]] | str:
    """M^-1 s and M^-1 (-a) from one elimination within `seconds` of CPU time, or why the implicit form is given.

    The implicit form is given where the solve runs past its budget, or where its result is more than
    LEGENDRE_MAX_RATIO x the size of M and a: the derivation's own form does not decide it (an explicit
    derivation's accelerations can be short while M^-1 is not, as for the 3-link pendulum).
    """
    n = mass.rows
    with cpu_limit(seconds) as spent:
        # qd = M^-1 s + M^-1 (-a): the part linear in s and the free part, from one elimination with two right sides
        homogeneous, free = solve_linear_columns(mass, sympy.Matrix.hstack(sympy.Matrix(scaled), -linear))
    if not spent.finished:
        return f"the exact inversion of the {n} x {n} mass matrix ran past its budget of {seconds:g} s of CPU time"
    solved, given = _entries_size([*homogeneous, *free]), _entries_size([*mass, *linear])
    if solved > LEGENDRE_MAX_RATIO * given:
        return (
            f"M^-1 (p exp(-mu t) - a) has {solved:,} operations, more than {LEGENDRE_MAX_RATIO} x the {given:,} of M and a"
        )
    return list(homogeneous), list(free)


def _implicit_legendre(
    lagrangian0: sympy.Expr,
    t: sympy.Symbol,
    mu: sympy.Expr,
    coordinates: Sequence[sympy.Symbol],
    velocities: Sequence[sympy.Symbol],
    momentum_symbols: tuple[sympy.Symbol, ...],
    first: Sequence[sympy.Expr],
    mass: sympy.Matrix,
    forces: Sequence[sympy.Expr],
    constraint_terms: Sequence[sympy.Expr],
    effort: Effort,
    reason: str,
) -> Legendre:
    """The Legendre transform with M dot(q) = p exp(-mu t) - a left unsolved: H and dot(p) in q, p, t and dot(q).

    With L0 = qd.M.qd/2 + a.qd + L0(q, 0, t) and M qd = s - a (s = p exp(-mu t)), qd.M.qd = qd.(s - a), so
    H = exp(mu t) (s.qd - L0) = p.qd/2 - exp(mu t) (a.qd/2 + L0(q, 0, t)): no inverse and no product of fractions.
    dot(p_i) = -dH/dq_i at fixed p is exp(mu t) dL0/dq_i at the same velocities (the Legendre duality).
    """
    grow = sympy.exp(mu * t)
    at_rest = {qd: 0 for qd in velocities}
    linear = [effort.light(derivative.xreplace(at_rest)) for derivative in first]
    rest = lagrangian0.xreplace(at_rest)
    kinetic_half = sum((p * qd for p, qd in zip(momentum_symbols, velocities)), sympy.Integer(0)) / 2
    rest_part = effort.full(sum((a * qd for a, qd in zip(linear, velocities)), sympy.Integer(0)) / 2 + rest)
    hamiltonian = kinetic_half - grow * rest_part
    equations = tuple(
        HamiltonEquation(q, p, qd, grow * effort.light(sympy.diff(lagrangian0, q) + force) + constraint_term)
        for q, qd, p, force, constraint_term in zip(coordinates, velocities, momentum_symbols, forces, constraint_terms)
    )
    momenta = tuple(grow * sympy.factor_terms(derivative) for derivative in first)
    velocity_rhs = tuple(p * sympy.exp(-mu * t) - a for p, a in zip(momentum_symbols, linear))
    return Legendre(
        tuple(coordinates), momentum_symbols, momenta, (), hamiltonian, equations, True, mass, velocity_rhs, reason,
    )


def solve_estimate(mass: sympy.Matrix) -> int:
    """Estimated terms of inverting a mass matrix exactly (derive.explicit_estimate's measure, for M qd = s - a)."""
    return permanent_size(term_counts(mass))


def _hamiltonian(derivation: Derivation, effort: Effort | None = None) -> Hamiltonian:
    system = derivation.system
    effort = effort or _effort(derivation)
    jacobian = derivation.constraint_jacobian
    terms = [
        sum((lam * jacobian[k, i] for k, lam in enumerate(derivation.multiplier_symbols)), sympy.Integer(0))
        for i in range(len(system.coordinates))
    ]
    transform = _legendre(
        system, system.lagrangian0, derivation.mu, system.coordinates, system.velocities, system.forces, terms,
        effort, _implicit_request(derivation), derivation.mass_matrix,
    )
    if isinstance(transform, str):
        return Hamiltonian(None, (), transform)
    if derivation.form != "explicit" and system.constraints:
        # Hamilton's equations keep the symbols lambda_k; only their values need the solve that was skipped.
        return Hamiltonian(transform, (), IMPLICIT_MULTIPLIERS)
    if transform.implicit and system.constraints:
        # the velocities are not given in (q, p, t), so neither are the multipliers derive gave in (q, dot(q), t)
        return Hamiltonian(transform, (), IMPLICIT_VELOCITY_MULTIPLIERS)
    velocity_of = dict(zip(system.velocities, transform.velocities))
    multipliers = tuple(effort.light(lam.xreplace(velocity_of)) for lam in derivation.multipliers)
    return Hamiltonian(transform, multipliers)


def _implicit_request(derivation: Derivation) -> str:
    """Why the canonical part leaves M uninverted, where derive left the accelerations implicit; else ""."""
    if derivation.form == "explicit":
        return ""
    return "M is not inverted, as the accelerations are not (mass-matrix form)"


def _not_reduced(system: System, independent: tuple[sympy.Symbol, ...]) -> Reduced:
    dependent = [q.name for q in system.coordinates if q not in independent]
    return Reduced(
        False,
        f"the constraints do not solve explicitly for the dependent coordinate(s) {', '.join(dependent)} (they are not"
        " linear in them), and holocon does not guess a branch: no reduced Lagrangian; Hamilton's equations with"
        " multipliers hold on the constraint manifold",
        independent,
        frozen_mapping(),
    )


def _reduced(
    derivation: Derivation, effort: Effort | None = None, seconds: float | None = None, whole: Legendre | None = None,
) -> Reduced:
    system = derivation.system
    kin = Kinematics.of(system)
    t, mu = system.time, derivation.mu
    grow = sympy.exp(mu * t)
    effort = effort or _effort(derivation)
    implicit_request = _implicit_request(derivation)
    if not system.constraints and implicit_request:
        # The reduced system is the system: its equations are derive's, and its Hamiltonian (also implicit, as
        # the accelerations are) the whole system's; forming them again was most of the canonical part.
        transform = whole if whole is not None else _legendre(
            system, system.lagrangian0, mu, system.coordinates, system.velocities, system.forces,
            [sympy.Integer(0)] * len(system.coordinates), effort, implicit_request, derivation.mass_matrix,
        )
        return Reduced(
            True,
            "no constraints: the reduced system is the system itself; its accelerations are left implicit, as the"
            " derivation's (mass-matrix form)",
            system.coordinates,
            frozen_mapping(),
            derivation.lagrangian,
            derivation.equations,
            (),
            None if isinstance(transform, str) else transform,
            transform if isinstance(transform, str) else "",
        )
    if not system.constraints:
        independent, dependent = system.coordinates, {}
    elif not derivation.dependent_velocities:
        # derive's manifold eliminated nothing: the constraints are not linear in any dependent coordinates
        # (choose_manifold eliminates velocities whenever it eliminates coordinates), so no need to ask again.
        return _not_reduced(system, derivation.independent)
    else:
        manifold = choose_manifold(system, kin, derivation.constraint_jacobian)
        independent, dependent = manifold.independent, manifold.dependent_coordinates
        if independent != derivation.independent or len(dependent) != len(system.constraints):
            return _not_reduced(system, derivation.independent)
    with within(seconds) as bound:  # the reduced Lagrangian, equations and accelerations
        reduction = reduce_to_independent(system, independent, dependent)
        q_ind, qd_ind, qdd_ind = reduction.kinematics.q, reduction.kinematics.qd, reduction.kinematics.qdd
        lagrangian0 = effort.light(reduction.lagrangian0)
        forces = [effort.light(force) for force in reduction.forces]
        if not system.constraints and mu == system.mu:
            # the reduced equations are derive's own, E_i = exp(-mu t) lhs_i (expanded): simplified, not formed again
            e = [effort.light(equation.lhs / grow) for equation in derivation.equations]
        else:
            e = [effort.light(ei) for ei in lagrange_expressions(lagrangian0, reduction.kinematics, mu)]
        equations = tuple(Equation(q, grow * ei, grow * force) for q, ei, force in zip(q_ind, e, forces))
        n = len(q_ind)
        implicit, estimate = False, 0
        if derivation.form == "explicit" and derivation.accelerations:
            # derive's accelerations of the independent coordinates, already on this manifold and tidied: the same
            # functions of (q, dot(q), t) as the reduced equations' (identical text over every built-in system)
            position = {q: i for i, q in enumerate(system.coordinates)}
            accelerations = tuple(derivation.accelerations[position[q]] for q in q_ind)
        else:
            at_rest = {qdd: 0 for qdd in qdd_ind}
            mass = derivative_matrix(e, qdd_ind)
            # The same size limit as derive's: a large coupled reduced system is left for the numeric solve.
            estimate = solve_estimate(mass) * max((expanded_size(ei) for ei in e), default=1)
            implicit = derivation.form != "explicit" and estimate > EXPLICIT_MAX_TERMS
            try:
                bias = sympy.Matrix([f - ei.xreplace(at_rest) for ei, f in zip(e, forces)])
                accelerations = () if implicit else tuple(tidy(a) for a in solve_linear(mass, bias))
            except DerivationError:
                accelerations = ()
    if not bound.finished:
        return Reduced(False, unfinished("the reduced system", seconds), derivation.independent, frozen_mapping(dependent))
    if not system.constraints and whole is not None:
        transform: Legendre | str = whole  # without constraint terms, the whole system's transform is the reduced one
    else:
        with within(seconds) as bound:
            transform = _legendre(system, lagrangian0, mu, q_ind, qd_ind, forces, [sympy.Integer(0)] * n, effort, implicit_request)
        if not bound.finished:
            transform = unfinished("the reduced Hamiltonian", seconds)
    note = "no constraints: the reduced system is the system itself" if not system.constraints else (
        "the constraints solved for " + ", ".join(f"{q.name} = {to_text(value)}" for q, value in dependent.items())
    )
    if implicit:
        note += f"; the reduced accelerations are left implicit (their exact solve is estimated at {estimate:,} terms > {EXPLICIT_MAX_TERMS:,})"
    return Reduced(
        True,
        note,
        q_ind,
        frozen_mapping(dependent),
        grow * lagrangian0,
        equations,
        accelerations,
        None if isinstance(transform, str) else transform,
        transform if isinstance(transform, str) else "",
    )


def _energy(derivation: Derivation, effort: Effort | None = None) -> EnergyBalance:
    system = derivation.system
    t, mu = system.time, derivation.mu
    q, qd = system.coordinates, system.velocities
    grow = sympy.exp(mu * t)
    lagrangian0 = system.lagrangian0
    light = (effort or _effort(derivation)).light
    momenta0 = velocity_derivatives(lagrangian0, qd)
    # T homogeneous of degree 2 and V free of the velocities: sum dot(q) dL0/d(dot q) = 2 T and h0 = T + V exactly
    quadratic = (
        system.kinetic is not None and lagrangian0 == system.kinetic - (system.potential or 0)
        and not as_expr(system.potential or 0).has(*qd) and velocity_degree(system.kinetic, qd) == 2
    )
    velocity_sum = sum((v * p for v, p in zip(qd, momenta0)), sympy.Integer(0))
    h0 = energy_function(lagrangian0, qd, momenta0)
    if quadratic and derivation.form != "explicit":
        # in the mass-matrix form (simplified only by factor_terms), the short forms instead of the formed ones
        velocity_sum, h0 = 2 * system.kinetic, system.kinetic + (system.potential or 0)
    if system.kinetic is not None:
        kinetic, potential = system.kinetic, system.potential if system.potential is not None else sympy.Integer(0)
        energy, source = kinetic + potential, "T + V"
    else:
        kinetic = potential = None
        energy, source = light(h0), "the energy function of L0 (the file gives L0, not T and V)"
    on_manifold = dict(derivation.dependent_velocities)

    def put(expr: sympy.Expr) -> sympy.Expr:
        return light(as_expr(expr).xreplace(on_manifold))

    explicit = [sympy.diff(f, t) for f in system.constraints]
    # In the mass-matrix form the multipliers are left implicit: the constraint power keeps the symbols lambda_k.
    solved = derivation.form == "explicit"
    multipliers = derivation.multipliers if solved else derivation.multiplier_symbols
    constraint_sum = sum((lam * ft for lam, ft in zip(multipliers, explicit)), sympy.Integer(0))
    symbol_sum = sum((lam * ft for lam, ft in zip(derivation.multiplier_symbols, explicit)), sympy.Integer(0))
    dissipation = put(-mu * velocity_sum)
    forces = put(sum((force * v for force, v in zip(system.forces, qd)), sympy.Integer(0)))
    # exp(-mu t) into each multiplier (lambda_k = exp(mu t) Lambda_k), not expand of the whole sum: expanding
    # products of the solved multipliers' numerators with df_k/dt multiplied the terms (benchmarks/README.md, H6)
    constraints = put(sympy.Add(*[
        sympy.expand(-sympy.exp(-mu * t) * lam, deep=False) * ft for lam, ft in zip(multipliers, explicit)
    ]))
    explicit_rate = sympy.diff(lagrangian0, t)
    explicit_time = put(-explicit_rate)
    remainder = sympy.Integer(0)
    difference = energy - h0
    if not quadratic and sympy.expand(difference) != 0:
        rate = total_derivative(difference, t, q, qd, system.accelerations)
        remainder = put(rate.xreplace(dict(zip(system.accelerations, derivation.accelerations))) if solved else rate)
    total = light(dissipation + forces + constraints + explicit_time + remainder)
    # the mass-matrix form's parts are large: exp(mu t) X is kept a product, not expanded to be collected again
    expand_products = solved

    def grouped(expr: sympy.Expr) -> sympy.Expr:
        return by_growth(expr, t, mu, light, expand_products)

    # -dL/dt = -exp(mu t) (mu L0 + dL0/dt), grouped as it stands: by_growth simplifies its coefficient, and a
    # simplification of the whole product before it was a second one of the same terms
    h_explicit = grouped((-grow * (mu * lagrangian0 + explicit_rate)).xreplace(on_manifold))
    h_forces = grouped(grow * forces)
    h_constraints = grouped(put(-constraint_sum))
    return EnergyBalance(
        source=source,
        kinetic=kinetic,
        potential=potential,
        energy=energy,
        dissipation=dissipation,
        forces=forces,
        constraints=constraints,
        constraints_in_multipliers=grouped(-sympy.exp(-mu * t) * symbol_sum),
        explicit_time=explicit_time,
        remainder=remainder,
        rate=total,
        energy_function=grouped(grow * h0),
        energy_function_explicit_time=h_explicit,
        energy_function_forces=h_forces,
        energy_function_constraints=h_constraints,
        energy_function_rate=grouped(h_explicit + h_forces + h_constraints),
    )


def unfinished(part: str, seconds: float | None) -> str:
    """The note of a part given up at its effort bound: why, and how to ask for it anyway."""
    return (
        f"{part} is not available: it did not finish within its effort bound of {seconds:g} s (bounded effort; the"
        " rest of the derivation is unaffected). To compute it however long it takes, run `holocon derive FILE"
        " --unbounded` (still within --timeout), or canonical(derivation, seconds=None) in Python"
    )


def canonical(derivation: Derivation, seconds: float | None = SECTION_SECONDS) -> Canonical:
    """The Hamiltonian with Hamilton's equations, the reduced system and the energy balance of a derivation.

    Each part gets `seconds` of wall time (None: unbounded); one that does not finish is marked unavailable.
    """
    effort = _effort(derivation, None if seconds is None else LEGENDRE_SOLVE_SECONDS)
    with within(seconds) as bound:
        hamiltonian = _hamiltonian(derivation, effort)
    if not bound.finished:
        hamiltonian = Hamiltonian(None, (), unfinished("the Hamiltonian", seconds))
    # its equations and its Hamiltonian are bounded separately
    reduced = _reduced(derivation, effort, seconds, hamiltonian.transform)
    with within(seconds) as bound:
        energy = _energy(derivation, effort)
    if not bound.finished:
        system = derivation.system
        energy = EnergyBalance(
            "T + V" if system.kinetic is not None else "the energy function of L0", system.kinetic, system.potential,
            *([None] * 13), available=False, note=unfinished("the energy balance", seconds),
        )
    return Canonical(hamiltonian, reduced, energy)
