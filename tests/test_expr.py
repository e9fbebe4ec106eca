"""The whitelist expression parser: what it builds, what it refuses (by name, at a position), its limits."""

from __future__ import annotations

import ast
import re

import pytest
import sympy
from helpers import REPO

from holocon.errors import ExpressionError
from holocon.io.expr import (
    MAX_DEPTH,
    MAX_DIGITS,
    MAX_EXPONENT,
    MAX_LENGTH,
    MAX_NODES,
    MAX_SUM_LENGTH,
    MAX_SUM_TERMS,
    Namespace,
    as_expr,
    is_valid_name,
    parse_expression,
    remembering,
    to_text,
)

x, y, t, m = (sympy.Symbol(name, real=True) for name in ("x", "y", "t", "m"))
xd = sympy.Symbol("dot(x)", real=True)
NS = Namespace(
    {"x": x, "y": y, "t": t, "m": m, "r": x**2 + y**2},
    {"x": xd, "y": sympy.Symbol("dot(y)", real=True), "r": 2 * x * xd},
    {"x": sympy.Symbol("ddot(x)", real=True)},
    {"x": "a coordinate", "y": "a coordinate", "m": "a parameter", "r": "a definition"},
)


def refused(text: str) -> ExpressionError:
    with pytest.raises(ExpressionError) as caught:
        parse_expression(text, NS)
    return caught.value


# --- what it builds --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("m*dot(x)**2/2", m * xd**2 / 2),
        ("x^2 + y ^ 3", x**2 + y**3),
        ("-x + +y", -x + y),
        ("sin(x)*cos(t) + atan2(y, x)", sympy.sin(x) * sympy.cos(t) + sympy.atan2(y, x)),
        ("sqrt(x) + Abs(y) + sign(t) + exp(E) + log(pi)", sympy.sqrt(x) + sympy.Abs(y) + sympy.sign(t) + sympy.exp(sympy.E) + sympy.log(sympy.pi)),
        ("1e-3", sympy.Rational(1, 1000)),
        ("2.5E+2", sympy.Integer(250)),
        ("0.1", sympy.Rational(1, 10)),  # exact, not the double nearest 0.1
        (".5 + 5.", sympy.Rational(11, 2)),
        ("r", x**2 + y**2),  # a definition is its expression
        ("dot(r)", 2 * x * xd),
        ("  x\n  + y  ", x + y),
    ],
)
def test_builds_the_expression(text: str, expected: sympy.Expr) -> None:
    assert parse_expression(text, NS) == expected


def test_a_long_sum_is_not_deep_nesting_and_does_not_recurse() -> None:
    names = {f"a{i}": sympy.Symbol(f"a{i}") for i in range(500)}
    text = " + ".join(names)
    assert parse_expression(text, Namespace(names)) == sympy.Add(*names.values())
    product = "*".join(names)
    assert parse_expression(product, Namespace(names)) == sympy.Mul(*names.values())


def test_numeric_product_stays_a_product() -> None:
    """2*(x + y) is kept as sympy keeps (x + y)/2 in its results, so printed results read back identically."""
    parsed = parse_expression("(x + y)/2", NS)
    assert parsed.args == (sympy.Rational(1, 2), x + y)
    assert sympy.expand(parsed) == x / 2 + y / 2


# --- refused by name, at the offending token -------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message", "offset"),
    [
        ("x.real", "attribute access (a.b) is not allowed", 0),
        ("x + y[0]", "subscripts (a[i]) are not allowed", 4),
        ("(lambda: x)()", "only calls of the listed functions by name", 0),
        ("x + (lambda: x)", "lambda is not allowed", 5),
        ("[i for i in x]", "comprehensions are not allowed", 0),
        ("sin(x=1)", "keyword arguments are not allowed (in sin())", 4),
        ("x + 'a'", "strings are not allowed", 4),
        ("sin(*x)", "starred arguments (*a) are not allowed", 4),
        ("x + (y := 1)", "the walrus operator := is not allowed", 5),
        ("x + __class__", "'__class__': double-underscore names are never allowed", 4),
        ("__import__('os').system('touch X')", "'__import__': double-underscore names are never allowed", 0),
        ("x + sinh2(y)", "unknown function 'sinh2'", 4),
        ("x + gg", "unknown name 'gg'", 4),
        ("x < y", "comparisons are not allowed", 0),
        ("x and y", "boolean operators (and, or) are not allowed", 0),
        ("x if y else t", "conditional expressions (a if b else c) are not allowed", 0),
        ("(x, y)", "tuples (a, b) are not allowed", 0),
        ("x // y", "operator '//' is not allowed", 0),
        ("x % y", "operator '%' is not allowed", 0),
        ("~x", "operator '~' is not allowed", 0),
        ("True", "'True' is not allowed in expressions", 0),
        ("x + 0x1F", "'0x1F' is not a decimal number", 4),
        ("1_000", "'1_000' is not a decimal number", 0),
        ("2j", "'2j' is not a decimal number", 0),
        ("x + 012", "numbers cannot have leading zeros", 4),
        ("x + 1x", "'1x' is not a number", 4),
        ("x = y", "'=' is not allowed in an expression", 2),
        ("x # y", "'#' is not allowed", 2),
        ("x + \\\ny", "backslashes are not allowed", 4),
        ("x*\ufb01", "non-ASCII character '\ufb01' (U+FB01)", 2),
        ("x\x00", "control character", 1),
        ("x +", "syntax error: invalid syntax", 3),
        ("sin(x", "syntax error: '(' was never closed", 3),
        ("sin", "function 'sin' used without arguments", 0),
        ("sin(x, y)", "sin() takes 1 argument, got 2", 0),
        ("atan2(x)", "atan2() takes 2 arguments, got 1", 0),
        ("dot(dot(x))", "dot() takes one coordinate or definition name", 0),
        ("dot(m)", "dot() takes a coordinate or a definition; 'm' is a parameter", 4),
        ("dot(t)", "'t' is neither", 4),
        ("ddot(y)", "'y' is a coordinate", 5),
        ("dot(q)", "unknown name 'q' in dot()", 4),
        ("x/(y - y)", "division by zero", 3),
        ("0**-1", "division by zero (0 to a negative power)", 0),
        ("log(0)", "undefined or infinite", 0),
        ("tan(pi/2)", "undefined or infinite", 0),
        ("", "empty expression", 0),
        ("   ", "empty expression", 0),
    ],
)
def test_refused_by_name_at_its_offset(text: str, message: str, offset: int) -> None:
    error = refused(text)
    assert message in error.message
    assert error.offset == offset


def test_unknown_names_suggest_the_closest_known_one() -> None:
    assert refused("x + mm").hint == "did you mean 'm'? Or declare 'mm' under parameters, coordinates or definitions."
    assert refused("coss(x)").hint == "did you mean 'cos'?"
    assert refused("dot(xx)").hint == "did you mean 'x'?"


# --- limits: each refused with the limit named, before sympy works hard ---------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x" * (MAX_LENGTH + 1), f"longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})"),
        ("+".join(["x"] * (MAX_NODES // 2 + 10)), f"more than {MAX_NODES} syntax nodes (limit {MAX_NODES})"),
        ("(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1), f"nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})"),
        ("-" * (MAX_DEPTH + 5) + "x", f"nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})"),
        ("sin(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1), f"nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})"),
        ("1e999", f"number '1e999' is out of range (limit {MAX_DIGITS} digits)"),
        ("1e-999", "is out of range"),
        ("1e999999999999", "is out of range"),
        ("9" * (MAX_DIGITS + 1), f"more than {MAX_DIGITS} digits (limit {MAX_DIGITS})"),
        ("10**100", f"more than {MAX_DIGITS} digits (limit {MAX_DIGITS})"),
        ("2**2**2**2**2**2", f"exponent 65536 is larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})"),
        ("9**9**9", f"exponent 387420489 is larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})"),
        ("((9**9)**9)**9", f"more than {MAX_DIGITS} digits (limit {MAX_DIGITS})"),
        ("(10**99*x)**100", f"more than {MAX_DIGITS} digits (limit {MAX_DIGITS})"),
        ("(x**90)**90", f"powers combine into exponent 8100, larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})"),
        ("x**60*x**60", f"powers combine into exponent 120, larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})"),
        ("x**101", f"exponent 101 is larger than {MAX_EXPONENT}"),
        ("x**-101", f"exponent -101 is larger than {MAX_EXPONENT}"),
    ],
)
def test_limits_are_named_with_their_value(text: str, message: str) -> None:
    assert message in refused(text).message


def test_within_the_limits_is_fine() -> None:
    assert parse_expression("2**100", NS) == sympy.Integer(2) ** 100
    assert parse_expression("1e99", NS) == sympy.Integer(10) ** 99
    assert parse_expression("(x**10)**10", NS) == x**100
    assert parse_expression("9" * MAX_DIGITS, NS) == sympy.Integer("9" * MAX_DIGITS)
    assert parse_expression("(" * 50 + "x" + ")" * 50, NS) == x


# --- names ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["x", "theta_2", "dotx", "Q", "a" * 64])
def test_valid_names(name: str) -> None:
    assert is_valid_name(name)


@pytest.mark.parametrize("name", ["\ufb01", "x\u00e9", "\u0394", "2x", "_x", "__x", "lambda", "for", "a-b", "", "a" * 65])
def test_invalid_names(name: str) -> None:
    """Non-ASCII names are refused although Python accepts them (and NFKC-folds U+FB01 to 'fi')."""
    assert not is_valid_name(name)


def test_python_would_fold_the_ligature() -> None:
    """Why the ASCII rule matters: Python itself reads U+FB01 as the name 'fi'."""
    assert ast.parse("\ufb01", mode="eval").body.id == "fi"  # type: ignore[attr-defined]
    assert "non-ASCII" in refused("\ufb01").message


# --- the printer -------------------------------------------------------------------------------------


def test_printer_writes_the_input_language() -> None:
    assert to_text(m * xd**2 / 2) == "dot(x)**2*m/2"
    assert to_text(sympy.I * x) == "sqrt(-1)*x"
    assert to_text(3) == "3"
    with pytest.raises(sympy.SympifyError):
        as_expr("x + 1")  # never parses text


# --- nothing in src/ or cli/ evaluates text ---------------------------------------------------------

FORBIDDEN_CALL = re.compile(r"\b(eval|exec|sympify|parse_expr|literal_eval)\s*\(|\byaml\.(load|unsafe_load|full_load|safe_load)\s*\(")


def test_no_eval_exec_sympify_parse_expr_or_yaml_load_in_the_code() -> None:
    offenders = []
    for folder in ("src", "cli"):
        for path in sorted((REPO / folder).rglob("*.py")):
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                code = line.split("#", 1)[0]
                if FORBIDDEN_CALL.search(code):
                    offenders.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert offenders == []


def test_the_grep_catches_what_it_should() -> None:
    """The pattern above is not vacuous."""
    for line in ("eval(text)", "sympy.sympify(s)", "yaml.load(f)", "exec (code)", "parse_expr(t)", "yaml.safe_load(f)"):
        assert FORBIDDEN_CALL.search(line), line
    for line in ("evaluate(x)", "as_expr(value)", "yaml.compose(text)", "evalf(30)"):
        assert not FORBIDDEN_CALL.search(line), line


@pytest.mark.parametrize("text, order", [("250**(1/7100)", 7100), ("-((2.5E+2)^(-((1 / 7100))))", 7100), ("(250**(1/50))**(1/50)", 2500)])
def test_roots_of_numbers_of_high_order_are_refused_before_sympy_computes_them(text: str, order: int) -> None:
    # sympy looks for an exact root of the number; at order 7100 it fails inside its integer routines
    error = refused(text)
    assert f"denominator {order}" in error.message and "(limit 100)" in error.message


def test_roots_of_symbols_and_small_roots_of_numbers_are_fine() -> None:
    assert parse_expression("2**(1/3)", NS) == sympy.Integer(2) ** sympy.Rational(1, 3)
    assert parse_expression("x**(1/7100)", NS) == x ** sympy.Rational(1, 7100)


def test_remembering_calls_the_function_once_per_expression() -> None:
    calls: list[sympy.Expr] = []
    x = sympy.Symbol("x")

    def printed(expr: sympy.Expr) -> str:
        calls.append(expr)
        return to_text(expr)

    text = remembering(printed)
    assert [text(x + 1), text(1 + x), text(x), text(2)] == ["x + 1", "x + 1", "x", "2"]
    assert calls == [x + 1, x, sympy.Integer(2)]


# --- long flat sums: let through term by term, everything else keeps its limits ---------------------


def _chain_kinetic(links: int) -> tuple[str, Namespace]:
    """The 100-chain's kinetic energy as benchmarks/chain.py writes it, and a namespace with its names."""
    names = [f"{axis}{i}" for i in range(1, links + 1) for axis in ("x", "y")]
    coordinates = {name: sympy.Symbol(name, real=True) for name in names}
    masses = {f"m{i}": sympy.Symbol(f"m{i}", positive=True) for i in range(1, links + 1)}
    velocities = {name: sympy.Symbol(f"dot({name})", real=True) for name in names}
    text = " + ".join(f"m{i}*(dot(x{i})**2 + dot(y{i})**2)/2" for i in range(1, links + 1))
    return text, Namespace({**coordinates, **masses}, velocities)


def test_a_long_chain_kinetic_energy_parses() -> None:
    """A flat sum of more syntax nodes than one expression may have (~24 a link): accepted, and exactly the sum it says."""
    links = MAX_NODES // 24 + 20
    text, namespace = _chain_kinetic(links)
    assert sum(1 for _ in ast.walk(ast.parse(text, mode="eval"))) > MAX_NODES
    kinetic = parse_expression(text, namespace)
    assert len(kinetic.args) == links
    m7, xd7 = sympy.Symbol("m7", positive=True), sympy.Symbol("dot(x7)", real=True)
    assert kinetic.coeff(m7).coeff(xd7**2) == sympy.Rational(1, 2)


def test_a_flat_sum_longer_than_the_character_limit_parses_when_its_terms_are_short() -> None:
    text, namespace = _chain_kinetic(150)
    assert len(text) > MAX_LENGTH
    assert len(parse_expression(text, namespace).args) == 150


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # one term beyond the node limit, inside an otherwise small sum
        ("x + " + "*".join(["x"] * (MAX_NODES // 2 + 10)), f"more than {MAX_NODES} syntax nodes (limit {MAX_NODES})"),
        # more terms than a flat sum may have
        ("+".join(["x*y*x*y*x*y*x"] * (MAX_SUM_TERMS + 1)), f"a sum of more than {MAX_SUM_TERMS} terms"),
        # a product of two long sums is not flat: its expansion is the danger, so the plain limit holds
        ("(" + "+".join(f"x*{i}" for i in range(1, 400)) + ")*(" + "+".join(f"y*{i}" for i in range(1, 400)) + ")",
         f"more than {MAX_NODES} syntax nodes (limit {MAX_NODES})"),
        # longer than the character limit without being a sum of short terms
        ("sin(" + "x" * MAX_LENGTH + ")", f"longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})"),
        ("x + " + "y" * (MAX_LENGTH + 1), f"longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})"),
        # the whole is bounded by the file size
        ("+".join(["x"] * (MAX_SUM_LENGTH // 2 + 1)), f"longer than {MAX_SUM_LENGTH} characters"),
        # depth inside a term of a long sum still counts
        (" + ".join(["x"] * 300) + " + " + "(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1), f"nested more than {MAX_DEPTH} levels"),
        (" + ".join(["x"] * 300) + " + 9**9**9", f"larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})"),
    ],
    ids=["big-term", "too-many-terms", "product-of-sums", "long-term", "long-term-in-sum", "file-size", "deep-term", "power-tower-term"],
)
def test_long_sum_limits(text: str, message: str) -> None:
    assert message in refused(text).message
