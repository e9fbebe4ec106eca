"""Calculus on the state (q, dot(q), ddot(q), t) shared by the stages: total time derivatives, Jacobians,
and the bounds on the effort of exact steps (size estimates before a simplification, a time bound around a section).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import sympy
from sympy.core.operations import LatticeOp

from holocon.io.expr import as_expr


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


def second_derivative_at_rest(
    expr: sympy.Expr, time: sympy.Symbol, coordinates: Sequence[sympy.Symbol], velocities: Sequence[sympy.Symbol],
) -> sympy.Expr | None:
    """d^2/dt^2 of an expression in q and t along the motion at ddot(q) = 0, with the grouping of its own tree.

    The same value as total_derivative applied twice, but the chain's rod constraint (x2 - x1)**2 + ... gives
    2*(dot(x2) - dot(x1))**2 + ..., where the sum over coordinates gives the expanded polynomial. Computed by
    carrying (value, first, second derivative) up the tree (sympy.diff of the whole expression asks the
    assumptions system about every power's base: 0.1-0.2 s per rod). None for a node it has no rule for.
    """
    velocity = dict(zip(coordinates, velocities))
    moving = set(coordinates) | {time}
    zero = sympy.Integer(0)
    # a subtree that recurs (sin(w*t) in a rotating frame's u and v) and a function's own derivatives are formed once
    known: dict[sympy.Expr, tuple[sympy.Expr, sympy.Expr, sympy.Expr] | None] = {}
    outer_derivatives: dict[type, tuple[sympy.Dummy, sympy.Expr, sympy.Expr]] = {}

    def jet(node: sympy.Expr) -> tuple[sympy.Expr, sympy.Expr, sympy.Expr] | None:
        if node not in known:
            known[node] = carried(node)
        return known[node]

    def carried(node: sympy.Expr) -> tuple[sympy.Expr, sympy.Expr, sympy.Expr] | None:
        if node in velocity:
            return node, velocity[node], zero
        if node == time:
            return node, sympy.Integer(1), zero
        if not (node.free_symbols & moving):
            return node, zero, zero
        parts = [jet(arg) for arg in node.args]
        if any(part is None for part in parts):
            return None
        if node.is_Add:
            return node, sympy.Add(*(p[1] for p in parts)), sympy.Add(*(p[2] for p in parts))
        if node.is_Mul:
            value, first, second = parts[0]
            for b0, b1, b2 in parts[1:]:
                value, first, second = value * b0, first * b0 + value * b1, second * b0 + 2 * first * b1 + value * b2
            return node, first, second
        if node.is_Pow and not (node.exp.free_symbols & moving):
            (u, u1, u2), n = parts[0], node.exp
            return node, n * u ** (n - 1) * u1, n * u ** (n - 1) * u2 + n * (n - 1) * u ** (n - 2) * u1**2
        if isinstance(node, sympy.Function) and len(node.args) == 1:
            u, u1, u2 = parts[0]
            if node.func not in outer_derivatives:
                x = sympy.Dummy("x")
                slope = sympy.diff(node.func(x), x)
                outer_derivatives[node.func] = (x, slope, sympy.diff(slope, x))
            x, slope, curvature = outer_derivatives[node.func]
            return node, slope.xreplace({x: u}) * u1, curvature.xreplace({x: u}) * u1**2 + slope.xreplace({x: u}) * u2
        return None

    result = jet(expr)
    return None if result is None else result[2]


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


def _is_even_power_of(function: type, expr: sympy.Expr) -> bool:
    return expr.is_Pow and isinstance(expr.base, function) and expr.exp.is_Integer and expr.exp >= 2


def pythagorean(expr: sympy.Expr) -> sympy.Expr:
    """expr with sin(u)**2 -> 1 - cos(u)**2 and cosh(u)**2 -> 1 + sinh(u)**2, expanded: sin**2 + cos**2 becomes 1.

    A helix's reduced Lagrangian carries R**2 (sin(z/c)**2 + cos(z/c)**2) dot(z)**2 / c**2: without this the
    test below saw a nonlinear equation where the motion is uniformly accelerated.
    """
    def sine(power: sympy.Pow) -> sympy.Expr:
        u = power.base.args[0]
        return (1 - sympy.cos(u) ** 2) ** (power.exp // 2) * sympy.sin(u) ** (power.exp % 2)

    def hyperbolic(power: sympy.Pow) -> sympy.Expr:
        u = power.base.args[0]
        return (1 + sympy.sinh(u) ** 2) ** (power.exp // 2) * sympy.cosh(u) ** (power.exp % 2)

    rewritten = expr.replace(lambda e: _is_even_power_of(sympy.sin, e), sine)
    rewritten = rewritten.replace(lambda e: _is_even_power_of(sympy.cosh, e), hyperbolic)
    return expr if rewritten == expr else sympy.expand(rewritten)


def at_value(expr: sympy.Expr, symbol: sympy.Symbol, value: int | sympy.Rational) -> sympy.Expr:
    """expr with a number put in for a symbol: expr.subs(symbol, value), the same expression, by one walk.

    For a symbol that is no bound variable (mu in results built of sums, products, powers and functions) subs
    rebuilds what xreplace rebuilds, but asks every node's _eval_subs first and caches each step: the mu = 0
    limits' subs were most of their tidy's time on the rotating ellipse.
    """
    return expr.xreplace({symbol: sympy.Integer(value) if isinstance(value, int) else value})


def expanded_size(expr: sympy.Expr, cap: int = 10**9) -> int:
    """An estimate of the terms of expr over a common denominator, numerator plus denominator (capped at `cap`).

    Products multiply the sizes of their factors, sums add them after bringing each term to the common
    denominator (the union of their denominator factors), an integer power b**k counts the multinomial
    size of b**|k|. It is what cancel's conversion to polynomials must build, found in one walk of the
    tree without expanding anything, so that an expensive simplification can be skipped before it starts.
    """
    memo: dict[sympy.Basic, tuple[int, dict[sympy.Basic, int]]] = {}
    base_sizes: dict[sympy.Basic, int] = {}

    def power_size(terms: int, power: int) -> int:
        if terms <= 1:
            return 1
        return math.comb(terms + power - 1, power) if power < 64 else cap

    def denominator_size(factors: dict[sympy.Basic, int]) -> int:
        value = 1
        for base, power in factors.items():
            value = min(cap, value * power_size(base_sizes[base], power))
        return value

    def size(node: sympy.Basic) -> tuple[int, dict[sympy.Basic, int]]:
        if node.is_Atom or not node.args:
            return 1, {}
        if node in memo:
            return memo[node]
        if node.is_Add:
            parts = [size(arg) for arg in node.args]
            common: dict[sympy.Basic, int] = {}
            for _, factors in parts:
                for base, power in factors.items():
                    common[base] = max(common.get(base, 0), power)
            numerator = 0
            for terms, factors in parts:
                missing = {base: power - factors.get(base, 0) for base, power in common.items() if power > factors.get(base, 0)}
                numerator = min(cap, numerator + terms * denominator_size(missing))
            value = (numerator, common)
        elif node.is_Mul:
            numerator, factors = 1, {}
            for arg in node.args:
                terms, arg_factors = size(arg)
                numerator = min(cap, numerator * terms)
                for base, power in arg_factors.items():
                    factors[base] = factors.get(base, 0) + power
            value = (numerator, factors)
        elif node.is_Pow and node.exp.is_Integer:
            terms, factors = size(node.base)
            power = int(node.exp)
            if power > 0:
                value = (power_size(terms, power), {base: p * power for base, p in factors.items()})
            else:
                base_sizes[node.base] = terms
                inverted = {base: p * -power for base, p in factors.items()}
                value = (denominator_size(inverted), {node.base: -power} if terms > 1 or node.base.free_symbols else {})
        else:  # a function or a symbolic power is one generator of the polynomial ring
            value = (1, {})
        memo[node] = value
        return value

    numerator, factors = size(as_expr(expr))
    return min(cap, numerator + denominator_size(factors))


def permanent_size(sizes: Sequence[Sequence[int]], cap: int = 10**12, max_states: int = 20_000) -> int:
    """The permanent of a matrix of term counts: an upper bound on the terms of its symbolic determinant.

    By dynamic programming over the sets of columns used, the sparsest rows first (sparse rows keep the
    sets few); `cap` once the value, or the number of sets (a measure of the elimination's fill), passes its
    bound: an 8-link chain's 24 x 24 system has millions of sets, and is far beyond any exact solve anyway.
    """
    rows = sorted(sizes, key=lambda row: sum(1 for entry in row if entry))
    states: dict[int, int] = {0: 1}
    for row in rows:
        following: dict[int, int] = {}
        for used, weight in states.items():
            for column, entry in enumerate(row):
                if entry and not used >> column & 1:
                    key = used | 1 << column
                    following[key] = min(cap, following.get(key, 0) + weight * entry)
        states = following
        if not states:
            return 0
        if len(states) > max_states:
            return cap
    return min(cap, sum(states.values()))


class _OverBudget(BaseException):
    """Raised by the effort alarm; a BaseException so that no `except Exception` inside sympy swallows it."""


@dataclass
class Effort:
    """Whether the work inside `within` finished in its time (`finished` is False when it was cut off)."""

    seconds: float | None
    finished: bool = True


@contextmanager
def within(seconds: float | None) -> Iterator[Effort]:
    """Bound the work inside the block to `seconds` of wall time; past it the block is abandoned, not failed.

    An outer alarm (the --timeout of the whole file) is kept: when it would fire first, it does; otherwise
    it is re-armed with what is left of it afterwards. Without an interval timer (threads other than the
    main one, Windows) the block runs unbounded.
    """
    effort = Effort(seconds)
    usable = bool(seconds) and hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    outer_left = signal.getitimer(signal.ITIMER_REAL)[0] if usable else 0.0
    if not usable or (outer_left and outer_left <= seconds):
        yield effort
        return
    started = time.monotonic()

    def on_alarm(signum: int, frame: object) -> None:
        raise _OverBudget()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield effort
    except _OverBudget:
        effort.finished = False
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if outer_left:
            signal.setitimer(signal.ITIMER_REAL, max(1e-3, outer_left - (time.monotonic() - started)))


def operation_count(expr: sympy.Basic) -> int:
    """sympy.count_ops(expr), the same number, computed without building expressions on the way.

    count_ops negates every negative term of a sum and splits every product into numerator and denominator
    as new sympy objects (Mul and Pow construction, assumption queries): a fifth of the double Atwood
    machine's derive and canonical part went into it. Here the negated and split products stay lists of
    their factors; each distinct subtree is counted once.
    """
    return _OperationCounter().count(as_expr(expr))


class _OperationCounter:
    """count_ops's walk (sympy.core.function.count_ops, visual=False), node by node, memoised per subtree."""

    def __init__(self) -> None:
        self.memo: dict[sympy.Basic, int] = {}

    def count(self, node: sympy.Basic) -> int:
        known = self.memo.get(node)
        if known is None:
            known = self.memo[node] = self._node(node)
        return known

    def _node(self, a: sympy.Basic) -> int:
        if a.is_Rational:
            return 0 if a is sympy.S.One else int(a.p < 0) + int(a.q != 1)
        if a.is_Mul:
            return self._virtual(list(a.args))
        if a.is_Add:
            total, negatives = 0, 0
            for i, term in enumerate(a.args):
                if _is_negative_term(term):
                    negatives += 1
                    # count_ops counts -term: a single factor by itself, a product from its split
                    negated = _negated(list(sympy.Mul.make_args(term)))
                    total += self.count(negated[0]) if len(negated) == 1 else self._product(negated)
                else:
                    total += self.count(term)
                total += i > 0  # ADD or SUB (SUB - ADD for a negative first term is no change)
            return total + (negatives == len(a.args))
        return self._other(a)

    def _other(self, a: sympy.Basic) -> int:
        """The rules after count_ops's product and sum branches (a power of -1, E, functions, the rest)."""
        if a.is_Pow and a.exp is sympy.S.NegativeOne:
            return 1 + self.count(a.base)
        if a is sympy.S.Exp1:
            return 1
        if a.is_Pow and a.base is sympy.S.Exp1:
            return 1 + self.count(a.exp)
        if a.is_Mul or isinstance(a, LatticeOp):
            own = len(a.args) - 1
        elif a.args and (a.is_Pow or a.is_Function or isinstance(a, (sympy.Derivative, sympy.Integral, sympy.Sum))):
            own = 1
        else:
            own = 0
        if a.is_Symbol:
            return own
        return own + sum(self.count(arg) for arg in a.args)

    def _product(self, factors: list[sympy.Basic]) -> int:
        """count_ops of Mul(*factors) from its numerator/denominator split on (radsimp.fraction), factors canonical."""
        numerator, denominator = [], []
        for term in factors:
            if term.is_commutative and (term.is_Pow or isinstance(term, sympy.exp)):
                base, exponent = term.as_base_exp()
                negative = exponent.is_negative
                if negative:
                    denominator.append(base if exponent is sympy.S.NegativeOne else sympy.Pow(base, -exponent))
                elif exponent.is_positive:
                    numerator.append(term)
                elif exponent.is_Mul:
                    top, bottom = term.as_numer_denom()
                    if top != 1:
                        numerator.append(top)
                    denominator.append(bottom)
                else:
                    numerator.append(term)
            elif term.is_Rational and not term.is_integer:
                if term.p != 1:
                    numerator.append(sympy.Integer(term.p))
                denominator.append(sympy.Integer(term.q))
            else:
                numerator.append(term)
        top = _as_product(numerator)
        bottom = _as_product(denominator)
        if isinstance(top, sympy.Integer):  # DIV (and NEG), then the denominator
            return 1 + int(top.p < 0) + self._virtual(bottom)
        if isinstance(bottom, list) or bottom is not sympy.S.One:
            return (0 if isinstance(bottom, sympy.Integer) else self._virtual(bottom)) + 1 + self._virtual(top)
        # no denominator: count_ops goes on with the product itself
        if len(factors) == 1:
            return self._other(factors[0]) if not factors[0].is_Rational else self.count(factors[0])
        return len(factors) - 1 + sum(self.count(factor) for factor in factors)

    def _virtual(self, value: sympy.Basic | list[sympy.Basic]) -> int:
        """count of a single expression or of the product of a list of canonical factors (not built)."""
        if not isinstance(value, list):
            return self.count(value)
        if _negative_coefficient(value):  # NEG, and count the negated product
            return 1 + self._product(_negated(value))
        return self._product(value)


def _as_product(factors: list[sympy.Basic]) -> sympy.Basic | list[sympy.Basic]:
    """Mul(*factors) where it is a number or a single factor; else the factors themselves, the number first."""
    numbers = [factor for factor in factors if factor.is_Number]
    if len(numbers) > 1 or (numbers and not numbers[0].is_Rational):
        return sympy.Mul(*factors)  # numbers that multiply: let sympy do it
    rest = [factor for factor in factors if not factor.is_Number]
    if not rest:
        return numbers[0] if numbers else sympy.S.One
    if not numbers and len(rest) == 1:
        return rest[0]
    if numbers and numbers[0] is sympy.S.One:
        numbers = []
    if numbers and len(rest) == 1 and rest[0].is_Add:
        return sympy.Mul(numbers[0], rest[0])  # 2*(a + b) is the sum 2*a + 2*b
    return numbers + rest if len(numbers) + len(rest) > 1 else (numbers + rest)[0]


def _is_negative_term(term: sympy.Basic) -> bool:
    """sympy's _coeff_isneg: a negative number, or a product whose number coefficient is negative."""
    return _negative_coefficient(sympy.Mul.make_args(term))


def _negative_coefficient(factors: Sequence[sympy.Basic]) -> bool:
    """Whether the first of a product's factors is a negative number."""
    return bool(factors[0].is_Number and factors[0].is_extended_negative)


def _negated(factors: list[sympy.Basic]) -> list[sympy.Basic]:
    """The factors of -Mul(*factors) for a negative coefficient first (-1 dropped), as count_ops forms it."""
    coefficient, rest = factors[0], factors[1:]
    if coefficient is sympy.S.NegativeOne:
        return rest if rest else [sympy.S.One]
    return [-coefficient, *rest]
