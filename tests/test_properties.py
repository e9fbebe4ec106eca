"""Property-based tests of the expression language: the parser is total, the printer reads back."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import sympy
from conftest import SYSTEM_FILES, SYSTEM_IDS, derived
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from sympy.core.parameters import distribute

from holocon.errors import ExpressionError, HoloconError
from holocon.io.expr import MAX_DIGITS, MAX_EXPONENT, Namespace, parse_expression, to_text

x, y, t, mu, m = (sympy.Symbol(name, real=True) for name in ("x", "y", "t", "mu", "m"))
xd, yd = sympy.Symbol("dot(x)", real=True), sympy.Symbol("dot(y)", real=True)
xdd = sympy.Symbol("ddot(x)", real=True)
NAMESPACE = Namespace(
    {"x": x, "y": y, "t": t, "mu": mu, "m": m},
    {"x": xd, "y": yd},
    {"x": xdd},
    {"x": "a coordinate", "y": "a coordinate", "m": "a parameter"},
)
# Derandomized, so that CI runs the same examples every time (random exploration is for development:
# run with HOLOCON_HYPOTHESIS_RANDOM=1 to search afresh).
SETTINGS = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow],
    derandomize=not os.environ.get("HOLOCON_HYPOTHESIS_RANDOM"), database=None,
)

# Text that looks like the language, so that the parser's deeper paths are reached, not only syntax errors.
LANGUAGE_ALPHABET = "0123456789.eE+-*/^() ,=xytmu_dotsincoqrbalgpiE#'\"[]:\\\n\t"
LANGUAGE_WORDS = st.sampled_from(
    ["x", "y", "t", "mu", "m", "dot(x)", "ddot(x)", "dot(", "sin(", "atan2(", "sqrt(", "log(", "exp(", "pi", "E",
     "**", "^", "*", "/", "+", "-", "(", ")", ",", "0", "1", "9", "1e999", "1e-3", "012", "0x1F", "9**9**9", "__import__",
     ".", "[", "]", "'", "lambda", ":=", "=", " ", "Abs(", "sign(", "tan(pi/2)", "0**-1", "1/0", "ddot(", "dot(t)"]
)  # fmt: skip


def parse_or_error(text: str) -> sympy.Expr | ExpressionError:
    """parse_expression's result, or its ExpressionError; anything else propagates and fails the test."""
    try:
        return parse_expression(text, NAMESPACE)
    except ExpressionError as error:
        return error


def assert_total(text: str) -> None:
    result = parse_or_error(text)
    if isinstance(result, ExpressionError):
        assert isinstance(result, HoloconError)
        assert result.message
        assert 0 <= result.offset <= len(text)
    else:
        assert isinstance(result, sympy.Expr)


@pytest.mark.slow
@SETTINGS
@given(st.text(max_size=200))
def test_any_string_parses_or_raises_expression_error(text: str) -> None:
    assert_total(text)


@SETTINGS
@given(st.text(alphabet=LANGUAGE_ALPHABET, max_size=80))
def test_language_like_characters_parse_or_raise_expression_error(text: str) -> None:
    assert_total(text)


@pytest.mark.slow
@SETTINGS
@given(st.lists(LANGUAGE_WORDS, max_size=30).map("".join))
def test_language_like_words_parse_or_raise_expression_error(text: str) -> None:
    assert_total(text)


# --- random expression trees, written as text of the language -----------------------------------------

LEAVES = st.one_of(
    st.sampled_from(["x", "y", "t", "mu", "m", "dot(x)", "dot(y)", "ddot(x)", "pi", "E"]),
    st.integers(min_value=0, max_value=10**6).map(str),
    st.sampled_from(["0.5", "0.25", "1e-3", "2.5E+2", "1.75", "3.0", ".125"]),
)
UNARY = ["sin", "cos", "tan", "sec", "csc", "cot", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "Abs", "sign"]


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children).map(lambda p: f"({p[0]} {p[1]} {p[2]})"),
        st.tuples(children, st.sampled_from(["2", "3", "-1", "-2", "(1/2)", "(1/3)", "(-3/2)", "7"])).map(lambda p: f"({p[0]})**{p[1]}"),
        st.tuples(children, children).map(lambda p: f"({p[0]})^({p[1]})"),
        children.map(lambda c: f"-({c})"),
        st.tuples(st.sampled_from(UNARY), children).map(lambda p: f"{p[0]}({p[1]})"),
        st.tuples(children, children).map(lambda p: f"atan2({p[0]}, {p[1]})"),
    )


EXPRESSION_TEXT = st.recursive(LEAVES, _combine, max_leaves=12)


@pytest.mark.slow
@SETTINGS
@given(EXPRESSION_TEXT)
def test_printed_expressions_parse_back_to_the_same_expression(text: str) -> None:
    parsed = parse_or_error(text)
    assume(not isinstance(parsed, ExpressionError))  # e.g. log(0) or a power past the limits
    printed = to_text(parsed)
    again = parse_expression(printed, NAMESPACE)
    # sympy's products of numeric surds are not canonical: 10*sqrt(10)*10**(3/4) built term by term stays
    # so, while reading it back combines it into 100*10**(1/4); the same number, another tree.
    assert again == parsed or again == reevaluated(parsed) or same_number(again, parsed), (text, printed)


# --- random expression trees, built directly in sympy ----------------------------------------------

SYMPY_LEAVES = st.one_of(
    # no sympy.I: holocon's symbols are real, so its derivations never hold it (its printing is tested
    # below); fed to tan or cot it turns into coth and friends, which print through tanh but read back
    # as another tree
    st.sampled_from([x, y, t, mu, m, xd, yd, xdd, sympy.pi, sympy.E]),
    # (sympy's own evaluation of trig functions at 30-digit integers can raise inside mpmath, which is
    # sympy's behaviour, not holocon's; the parser's digit limits are tested in test_expr.py)
    st.integers(min_value=-(10**9), max_value=10**9).map(sympy.Integer),
    st.fractions(max_denominator=10**6).map(lambda f: sympy.Rational(f.numerator, f.denominator)),
)
SYMPY_FUNCTIONS = [sympy.sin, sympy.cos, sympy.tan, sympy.sec, sympy.csc, sympy.cot, sympy.asin, sympy.acos,
                   sympy.atan, sympy.sinh, sympy.cosh, sympy.tanh, sympy.exp, sympy.log, sympy.sqrt, sympy.Abs, sympy.sign]  # fmt: skip
EXPONENTS = st.sampled_from([sympy.Integer(2), sympy.Integer(3), sympy.Integer(-1), sympy.Rational(1, 2), sympy.Rational(-2, 3), x, t])


def _sympy_combine(children: st.SearchStrategy[sympy.Expr]) -> st.SearchStrategy[sympy.Expr]:
    return st.one_of(
        st.lists(children, min_size=2, max_size=4).map(lambda items: sympy.Add(*items)),
        st.lists(children, min_size=2, max_size=4).map(lambda items: sympy.Mul(*items)),
        st.tuples(children, EXPONENTS).map(lambda p: sympy.Pow(*p)),
        st.tuples(st.sampled_from(SYMPY_FUNCTIONS), children).map(lambda p: p[0](p[1])),
        st.tuples(children, children).map(lambda p: sympy.atan2(*p)),
    )


def within_limits(expr: sympy.Expr) -> bool:
    """Whether the parser would accept the expression at all (finite, numbers and exponents in range)."""
    if expr.has(sympy.zoo, sympy.nan, sympy.oo, -sympy.oo):
        return False
    # the language is real: a function of a complex number (asin(pi), sin((-1)**(1/3))) is refused by the parser
    calls = [*expr.atoms(sympy.Function), *expr.atoms(sympy.Pow)]  # sqrt(...) is a Pow
    if any(any(a.is_number and a.is_extended_real is False for a in call.args) for call in calls):
        return False
    numbers_ok = all(max(len(str(abs(r.p))), len(str(r.q))) <= MAX_DIGITS for r in expr.atoms(sympy.Rational))
    powers_ok = all(abs(p.exp) <= MAX_EXPONENT for p in expr.atoms(sympy.Pow) if p.exp.is_Number)
    return numbers_ok and powers_ok


def same_number(again: sympy.Expr, expr: sympy.Expr) -> bool:
    """For constant expressions only: the same value to 30 digits (sympy's products of surds are not canonical)."""
    if not (expr.is_number and again.is_number):
        return False
    difference, size = (again - expr).evalf(30), expr.evalf(30)
    return bool(abs(difference) <= 1e-25 * (1 + abs(size)))


def reevaluated(expr: sympy.Expr) -> sympy.Expr:
    """The tree rebuilt bottom-up by sympy (as the parser builds it, without distribution).

    sympy itself sometimes leaves a nested product such as x*(m**2*Abs(m)) (from x*Abs(m)**3):
    printed and read back it is flattened, which is what rebuilding it gives too.
    """
    if not expr.args:
        return expr
    with distribute(False):
        return expr.func(*(reevaluated(arg) for arg in expr.args))


@pytest.mark.slow
@SETTINGS
@given(st.recursive(SYMPY_LEAVES, _sympy_combine, max_leaves=10))
def test_printed_sympy_trees_parse_back_to_the_same_expression(expr: sympy.Expr) -> None:
    assume(within_limits(expr))
    printed = to_text(expr)
    again = parse_expression(printed, NAMESPACE)
    assert again == expr or again == reevaluated(expr) or same_number(again, expr), printed


def test_nested_product_left_by_sympy_reads_back_flattened() -> None:
    nested = sympy.Mul(x, sympy.Mul(m**2, sympy.Abs(m), evaluate=False), evaluate=False)
    assert to_text(nested) == "x*(m**2*Abs(m))"
    assert parse_expression(to_text(nested), NAMESPACE) == reevaluated(nested) == x * m**2 * sympy.Abs(m)


def test_imaginary_unit_prints_in_the_language() -> None:
    assert to_text(sympy.I * x) == "sqrt(-1)*x"
    assert parse_expression("sqrt(-1)*x", NAMESPACE) == sympy.I * x


@pytest.mark.parametrize("function", [sympy.coth, sympy.sech, sympy.csch, sympy.acot])
def test_functions_outside_the_language_print_through_ones_inside(function) -> None:
    printed = to_text(function(x) * m)
    assert function.__name__ not in printed
    value = {x: sympy.Rational(7, 5), m: 3}
    assert abs(parse_expression(printed, NAMESPACE).xreplace(value) - (function(x) * m).xreplace(value)).evalf() < 1e-12


# --- what holocon prints for the shipped systems ---------------------------------------------------


def derivation_expressions(path: Path) -> tuple[Namespace, list[sympy.Expr]]:
    derivation = derived(str(path))
    system = derivation.system
    names: dict[str, sympy.Expr] = {system.time.name: system.time, "mu": system.mu}
    names.update({q.name: q for q in system.coordinates})
    names.update({p.name: p.symbol for p in system.parameters})
    names.update({symbol.name: symbol for symbol in derivation.multiplier_symbols})
    namespace = Namespace(
        names,
        {q.name: qd for q, qd in zip(system.coordinates, system.velocities)},
        {q.name: qdd for q, qdd in zip(system.coordinates, system.accelerations)},
    )
    expressions = [
        derivation.lagrangian,
        *derivation.accelerations,
        *derivation.multipliers,
        *derivation.constraint_forces,
        *derivation.momenta,
        *(equation.lhs for equation in derivation.equations),
        *(equation.rhs for equation in derivation.equations),
        *derivation.dependent_velocities.values(),
        *derivation.mu_zero.accelerations,
        *derivation.mu_zero.multipliers,
        *system.constraints,
        system.lagrangian0,
    ]
    return namespace, [sympy.sympify(e) for e in expressions]  # sympify of holocon's own sympy objects


@pytest.mark.slow
@pytest.mark.parametrize("path", SYSTEM_FILES, ids=SYSTEM_IDS)
def test_every_printed_derivation_expression_parses_back(path: Path) -> None:
    namespace, expressions = derivation_expressions(path)
    assert expressions
    for expr in expressions:
        printed = to_text(expr)
        assert parse_expression(printed, namespace) == expr, printed
