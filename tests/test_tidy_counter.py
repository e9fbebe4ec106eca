"""tidy's one operation memo: shortest with a shared counter picks what it picks alone; tidy never lengthens."""

from __future__ import annotations

import random

import sympy

from holocon.symbolic.calculus import _OperationCounter, operation_count
from holocon.symbolic.simplify import shortest, tidy

x, y, z, a, b = sympy.symbols("x y z a b", real=True)


def _random_sum(rng: random.Random) -> sympy.Expr:
    """A sum of random products of the symbols, their sines and cosines, with random rational coefficients."""
    atoms = [x, y, z, a, b, sympy.sin(x), sympy.cos(x), x + y, a - b]
    terms = []
    for _ in range(rng.randint(2, 7)):
        factors = [atom ** rng.choice([1, 1, 2, -1, 3]) for atom in rng.sample(atoms, rng.randint(1, 3))]
        terms.append(sympy.Rational(rng.randint(-9, 9) or 1, rng.randint(1, 5)) * sympy.Mul(*factors))
    return sympy.Add(*terms)


def test_shortest_with_a_shared_counter_picks_the_same() -> None:
    rng = random.Random(7)
    for _ in range(12):
        expr = _random_sum(rng)
        candidates = [expr, sympy.factor_terms(expr), sympy.expand(expr), sympy.together(expr)]
        counter = _OperationCounter()
        known = {expr: counter.count(expr)}
        assert known[expr] == operation_count(expr) == sympy.count_ops(expr)
        assert shortest(candidates, known, counter) == shortest(candidates)


def test_tidy_is_no_longer_than_its_input() -> None:
    rng = random.Random(11)
    for _ in range(8):
        expr = _random_sum(rng) / _random_sum(rng)
        tidied = tidy(expr)
        assert operation_count(tidied) <= operation_count(expr)
        point = {symbol: sympy.Rational(rng.randint(2, 40), rng.randint(41, 90)) for symbol in (x, y, z, a, b)}
        before, after = sympy.N(expr.subs(point), 30), sympy.N(tidied.subs(point), 30)
        assert abs(before - after) <= 1e-20 * (1 + abs(before))
