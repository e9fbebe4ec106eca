"""The expression language: a whitelist parser (text -> sympy) and the printer back to text.

User text is parsed with Python's `ast` and every node is checked against a whitelist before a
sympy object is built from it; nothing is ever passed to eval, exec, sympify or parse_expr.
Every size that could make sympy work hard (length, nodes, nesting, digits, exponents) is
bounded before sympy evaluates anything, so a hostile expression fails fast with a message.
"""

from __future__ import annotations

import ast
import difflib
import keyword
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import sympy
from sympy.core.parameters import distribute
from sympy.core.sympify import _sympify
from sympy.printing.str import StrPrinter

from holocon.errors import ExpressionError

T = TypeVar("T")

FUNCTIONS: Mapping[str, Callable[..., sympy.Expr]] = {
    "sin": sympy.sin,
    "cos": sympy.cos,
    "tan": sympy.tan,
    "sec": sympy.sec,
    "csc": sympy.csc,
    "cot": sympy.cot,
    "asin": sympy.asin,
    "acos": sympy.acos,
    "atan": sympy.atan,
    "atan2": sympy.atan2,
    "sinh": sympy.sinh,
    "cosh": sympy.cosh,
    "tanh": sympy.tanh,
    "exp": sympy.exp,
    "log": sympy.log,
    "sqrt": sympy.sqrt,
    "Abs": sympy.Abs,
    "sign": sympy.sign,
}
FUNCTION_ARITY: Mapping[str, int] = {name: (2 if name == "atan2" else 1) for name in FUNCTIONS}
CONSTANTS: Mapping[str, sympy.Expr] = {"pi": sympy.pi, "E": sympy.E}
DERIVATIVE_FUNCTIONS = ("dot", "ddot")
RESERVED_NAMES = frozenset({"mu", *DERIVATIVE_FUNCTIONS, *FUNCTIONS, *CONSTANTS})

MAX_LENGTH = 5000  # characters of one expression, or of each term of a long flat sum
# syntax-tree nodes of one expression, or of each term of a long flat sum: enough that every result holocon
# prints for a shipped system reads back (the rotating ellipse's expanded accelerations are one fraction of
# about 3,900 nodes)
MAX_NODES = 5000
MAX_DEPTH = 60  # nesting levels (a long sum or product a + b + c + ... counts as one level)
# A long flat sum (the kinetic energy of a 100-link chain: ~2,400 nodes, 3,700 characters) is no danger:
# sympy adds its terms in one Add. Such a sum may have up to MAX_SUM_TERMS terms (nested sums and signs
# count as the same sum) of MAX_NODES nodes and MAX_LENGTH characters each; the whole is bounded by the file
# size (MAX_SUM_LENGTH, holocon.io.load's limit) and the per-file time limit. Products, powers, depth, digits
# and exponents keep their limits everywhere.
MAX_SUM_TERMS = 512
MAX_SUM_LENGTH = 256 * 1024
MAX_DIGITS = 100  # digits of any number, written or computed (1e999 and 9**9**9 are refused)
MAX_INTEGER_DIGITS = MAX_DIGITS  # kept for importers
MAX_RESULT_DIGITS = MAX_DIGITS  # kept for importers
MAX_EXPONENT = 100  # |n| of every numeric exponent, written or produced by (x**a)**b
MAX_NAME_LENGTH = 64  # characters of a name

# The only numerals of the language: 12, 0.5, .5, 5., 1e-3, 2.5E+2 (no 0x1F, 0o17, 1_000, 1j).
_DECIMAL = re.compile(r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NUMERAL_TOKEN = re.compile(r"(?<![A-Za-z_0-9.])(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?[A-Za-z_0-9.]*")
_DIGIT_RUN = re.compile(rf"\d{{{MAX_DIGITS + 1},}}")
_BARE_EQUALS = re.compile(r"(?<![:<>!=])=(?!=)")
_UNDEFINED = (sympy.zoo, sympy.nan, sympy.oo, -sympy.oo)


@dataclass(frozen=True)
class Namespace:
    """What names mean in one system: plain names, dot(name) and ddot(name)."""

    names: Mapping[str, sympy.Expr]
    velocities: Mapping[str, sympy.Expr] = field(default_factory=dict)
    accelerations: Mapping[str, sympy.Expr] = field(default_factory=dict)
    kinds: Mapping[str, str] = field(default_factory=dict)  # name -> "a coordinate", "a parameter", ...

    def known_names(self) -> list[str]:
        """Every name an expression may use, for suggestions."""
        return sorted(set(self.names) | set(CONSTANTS))


def is_valid_name(name: str) -> bool:
    """An ASCII identifier (at most MAX_NAME_LENGTH long), not a Python keyword, no leading underscore."""
    # isascii() first: Python folds some Unicode letters (NFKC, e.g. U+FB01 'fi') into ASCII names.
    return (
        name.isascii()
        and name.isidentifier()
        and len(name) <= MAX_NAME_LENGTH
        and not keyword.iskeyword(name)
        and not name.startswith("_")
    )


def closest(name: str, candidates: Sequence[str]) -> str | None:
    """The candidate most like `name`, if any is close; one differing only in case comes first ('G' -> 'g')."""
    same = [candidate for candidate in candidates if candidate.lower() == name.lower()]
    if same:
        return same[0]
    matches = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.5)
    return matches[0] if matches else None


def exact_number(value: float) -> sympy.Rational:
    """A float as the exact decimal it prints as (0.1 -> 1/10), so that forced numbers keep results exact."""
    value = float(value)
    return sympy.Integer(int(value)) if value.is_integer() else sympy.Rational(repr(value))


def did_you_mean(name: str, candidates: Sequence[str]) -> str | None:
    """The hint "did you mean 'x'?" for the closest candidate, or None."""
    best = closest(name, candidates)
    return f"did you mean '{best}'?" if best else None


# Other ways of writing dot(x) and ddot(x) (prefix, suffix), accelerations first: 'xddot' also ends in 'dot'.
_ACCELERATION_SPELLINGS = (("", "''"), ("", "_ddot"), ("", "ddot"), ("", "_dd"), ("", "dd"), ("ddot_", ""), ("ddot", ""), ("dd_", ""), ("dd", ""))
_VELOCITY_SPELLINGS = (
    ("", "'"), ("", "_dot"), ("", "dot"), ("", "_d"), ("", "d"), ("dot_", ""), ("dot", ""), ("v_", ""), ("v", ""), ("d_", ""), ("d", ""),
)  # fmt: skip
# Spellings explicit enough that a misspelt name inside them ('thetdot') still means a derivative.
_WORD_AFFIXES = frozenset({"_ddot", "ddot", "ddot_", "_dot", "dot", "dot_", "''", "'"})
DERIVATIVE_HINT = "velocities are written dot(x), accelerations ddot(x)"


def meant_derivative(name: str, targets: Sequence[str]) -> tuple[str, str] | None:
    """('dot' or 'ddot', target) when `name` spells a derivative of a target another way (xdot, x_dot, vx, dx, x', xddot, x'').

    Each spelling's prefix or suffix is stripped and what is left compared with the targets: exactly first,
    then, for the explicit spellings (dot, ddot, primes), by the nearest name ('thetdot' -> dot(theta)).
    """
    spellings = [("ddot", spelling) for spelling in _ACCELERATION_SPELLINGS] + [("dot", spelling) for spelling in _VELOCITY_SPELLINGS]
    bases = []
    for function, (prefix, suffix) in spellings:
        if name.startswith(prefix) and name.endswith(suffix) and len(name) > len(prefix) + len(suffix):
            base = name[len(prefix) : len(name) - len(suffix)]
            if base in targets:
                return function, base
            if (prefix or suffix) in _WORD_AFFIXES and len(base) >= 3:
                bases.append((function, base))
    for function, base in bases:
        matches = difflib.get_close_matches(base, list(targets), n=1, cutoff=0.75)
        if matches:
            return function, matches[0]
    return None


def derivative_hint(name: str, velocities: Sequence[str], accelerations: Sequence[str] | None = None) -> str | None:
    """The hint "did you mean 'dot(x)'?" for a name that spells a derivative another way, or None.

    `accelerations` are the targets ddot() may take here (None: as `velocities`); an acceleration spelt
    where none is allowed is said to be so.
    """
    meant = meant_derivative(name, velocities)
    if meant is None:
        return None
    function, target = meant
    if function == "ddot" and accelerations is not None and target not in accelerations:
        return f"ddot({target}), the acceleration of {target}, is not allowed here"
    what = "velocity" if function == "dot" else "acceleration"
    return f"did you mean '{function}({target})'? The {what} of {target} is written {function}({target})"


_COMPARISON = re.compile(r"<=|>=|==|!=|<|>")


def split_equation(text: str, what: str = "the constraint") -> tuple[str, str | None, int]:
    """(lhs, rhs or None, offset of rhs) of an equation 'lhs = rhs' or an expression meaning '= 0'.

    Inequalities, '==' and more than one '=' are refused at their column, each with its own message.
    """
    comparison = _COMPARISON.search(text)
    if comparison:
        operator, column = comparison.group(0), comparison.start()
        if operator == "==":
            raise ExpressionError(f"{what} uses '==': an equation is written with one '='", column, "write 'lhs = rhs'")
        if operator == "!=":
            raise ExpressionError(f"{what} uses '!=': holocon's constraints are equations f(q, t) = 0", column, "write an equation 'lhs = rhs'")
        raise ExpressionError(
            f"{what} is an inequality ('{operator}'): holocon's constraints are equations f(q, t) = 0",
            column,
            "an inequality is a unilateral constraint (one that can come apart, like a contact), which holocon does not model;"
            " write an equation 'lhs = rhs'",
        )
    parts = text.split("=")
    if len(parts) > 2:
        raise ExpressionError("a constraint has at most one '='", len(parts[0]) + 1 + len(parts[1]), "write 'lhs = rhs' or an expression meaning '= 0'")
    if len(parts) == 2:
        return parts[0], parts[1], len(parts[0]) + 1
    return text, None, 0


def remembering(function: Callable[[sympy.Expr], T]) -> Callable[[sympy.Expr], T]:
    """`function` with a memo of its results, for one document or one derivation (expressions recur)."""
    memo: dict[sympy.Expr, T] = {}

    def remembered(expr: sympy.Expr) -> T:
        expr = as_expr(expr)
        if expr not in memo:
            memo[expr] = function(expr)
        return memo[expr]

    return remembered


def as_expr(value: object) -> sympy.Expr:
    """A sympy object from a sympy object or a Python number; refuses strings (never parses text)."""
    return _sympify(value)


_REFUSED_NODES: Mapping[type, str] = {
    ast.Attribute: "attribute access (a.b) is",
    ast.Subscript: "subscripts (a[i]) are",
    ast.Lambda: "lambda is",
    ast.ListComp: "comprehensions are",
    ast.SetComp: "comprehensions are",
    ast.DictComp: "comprehensions are",
    ast.GeneratorExp: "comprehensions are",
    ast.Starred: "starred arguments (*a) are",
    ast.NamedExpr: "the walrus operator := is",
    ast.Compare: "comparisons are",
    ast.BoolOp: "boolean operators (and, or) are",
    ast.IfExp: "conditional expressions (a if b else c) are",
    ast.Tuple: "tuples (a, b) are",
    ast.List: "lists [a, b] are",
    ast.Dict: "dicts are",
    ast.Set: "sets are",
    ast.JoinedStr: "strings are",
    ast.FormattedValue: "strings are",
    ast.Await: "await is",
    ast.Yield: "yield is",
    ast.YieldFrom: "yield is",
    ast.Slice: "slices are",
}

_OPERATOR_SYMBOLS: Mapping[type, str] = {
    ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.LShift: "<<", ast.RShift: ">>",
    ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.Invert: "~", ast.Not: "not",
}  # fmt: skip
_SUMS = (ast.Add, ast.Sub)
_PRODUCTS = (ast.Mult, ast.Div)


def _chain_group(node: ast.AST) -> tuple[type, ...] | None:
    """The operator group of a BinOp that continues a left-associated chain (a + b - c, a * b / c)."""
    if isinstance(node, ast.BinOp):
        for group in (_SUMS, _PRODUCTS):
            if isinstance(node.op, group):
                return group
    return None


class _Source:
    """The text after `^` -> `**`, with a map from its offsets back to the user's text."""

    def __init__(self, text: str, leading: int) -> None:
        pieces: list[str] = []
        self.origin: list[int] = []
        for index, char in enumerate(text):
            if char == "^":
                pieces.append("**")
                self.origin += [index + leading, index + leading]
            else:
                pieces.append(" " if char in "\n\t\r" else char)
                self.origin.append(index + leading)
        self.origin.append(len(text) + leading)
        self.text = "".join(pieces)

    def at(self, column: int) -> int:
        """The user's offset of a column of the rewritten text."""
        return self.origin[max(0, min(column, len(self.origin) - 1))]

    def offset(self, node: ast.AST) -> int:
        return self.at(getattr(node, "col_offset", 0) or 0)

    def segment(self, node: ast.AST) -> str:
        return self.text[node.col_offset : node.end_col_offset]  # type: ignore[attr-defined]


def _is_sum(node: ast.AST) -> bool:
    """A node that only adds or negates what is below it (a + b, a - b, -a, +a), so its terms are the sum's terms."""
    return (isinstance(node, ast.BinOp) and isinstance(node.op, _SUMS)) or (
        isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd))
    )


def _check_shape(tree: ast.AST, source: _Source, length: int) -> None:
    """Refuse oversized or over-deep trees before building anything (iteratively, no recursion).

    Nodes are counted per term of the top-level sum (see MAX_SUM_TERMS); `length` is the text's length.
    """
    body = tree.body if isinstance(tree, ast.Expression) else tree
    too_large = ExpressionError(
        f"expression is too large: more than {MAX_NODES} syntax nodes (limit {MAX_NODES})", source.offset(body), "split it into definitions"
    )
    total = 0
    counts: list[int] = []  # nodes of each term of the top-level sum (one term when it is not a sum)
    spans: list[int] = []  # characters of each term
    # (node, depth, term): term -1 marks the top-level sum's own + - nodes, which belong to no term
    stack: list[tuple[ast.AST, int, int]] = [(body, 1, -1 if _is_sum(body) else 0)]
    if not _is_sum(body):
        counts.append(0)
        spans.append(length)
    while stack:
        node, depth, term = stack.pop()
        total += 1
        if isinstance(node, ast.Name) and node.id.startswith("__"):
            # Named first, before whatever surrounds it: __import__('os').system(...) is refused for its name.
            raise ExpressionError(f"'{node.id}': double-underscore names are never allowed", source.offset(node))
        if term >= 0:
            counts[term] += 1
            if counts[term] > MAX_NODES:
                raise ExpressionError(too_large.message, source.offset(node) if len(counts) > 1 else too_large.offset, too_large.hint)
        if len(counts) > MAX_SUM_TERMS and total > MAX_NODES:
            raise ExpressionError(
                f"{too_large.message}: a sum of more than {MAX_SUM_TERMS} terms (limit {MAX_SUM_TERMS} terms of {MAX_NODES} nodes each)",
                too_large.offset, too_large.hint,
            )
        if depth > MAX_DEPTH:
            raise ExpressionError(
                f"expression is nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})",
                source.offset(node),
                "split it into definitions",
            )
        group = _chain_group(node)
        for child in ast.iter_child_nodes(node):
            # The left operand of a + b + c is the same sum continued, not a deeper level.
            same_chain = group is not None and child is node.left and _chain_group(child) == group  # type: ignore[attr-defined]
            child_term = term
            if term < 0 and not isinstance(child, (ast.operator, ast.unaryop)):
                if _is_sum(child):
                    child_term = -1
                else:
                    child_term = len(counts)
                    counts.append(0)
                    spans.append(_span(child))
            stack.append((child, depth if same_chain else depth + 1, child_term))
    if length > MAX_LENGTH and (len(counts) == 1 or max(spans) > MAX_LENGTH):
        raise ExpressionError(f"expression is longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})")


def _span(node: ast.AST) -> int:
    """Characters of a node's text (the expression is one line by then)."""
    start, end = getattr(node, "col_offset", None), getattr(node, "end_col_offset", None)
    return end - start if start is not None and end is not None else 0


def _digits(number: sympy.Rational) -> int:
    """Decimal digits of the larger of numerator and denominator."""
    return max(len(str(abs(number.p))), len(str(number.q)))


def _log10(value: int) -> float:
    """log10 of a positive integer of any size (no float overflow)."""
    text = str(value)
    head = text[:15]
    return len(text) - len(head) + math.log10(int(head))


def _log10_size(number: sympy.Rational) -> float:
    """log10 of the larger of |numerator| and denominator: a power n of it has about n times that many digits."""
    return max(_log10(abs(number.p)) if number.p else 0.0, _log10(number.q))


def _rationals(expr: sympy.Expr) -> Iterator[sympy.Rational]:
    return (atom for atom in expr.atoms(sympy.Rational))


def _powered_parts(base: sympy.Expr) -> tuple[list[sympy.Rational], list[sympy.Expr]]:
    """The numbers a power of `base` raises (not those in exponents) and the numeric exponents it multiplies."""
    numbers: list[sympy.Rational] = []
    exponents: list[sympy.Expr] = []
    stack = [base]
    while stack:
        current = stack.pop()
        if isinstance(current, sympy.Rational):
            numbers.append(current)
        elif isinstance(current, sympy.Pow):
            stack.append(current.base)
            if current.exp.is_Number:
                exponents.append(current.exp)
        elif isinstance(current, sympy.Mul):
            stack.extend(current.args)
        # A sum, function or symbol is raised as a whole: sympy does not distribute the power into it.
    return numbers, exponents


def _exponents(expr: sympy.Expr) -> Iterator[tuple[sympy.Expr, sympy.Expr]]:
    return ((power, power.exp) for power in expr.atoms(sympy.Pow) if power.exp.is_Number)


class _Builder:
    """Builds a sympy expression from a checked ast, one whitelisted node type at a time."""

    def __init__(self, source: _Source, namespace: Namespace) -> None:
        self.source = source
        self.namespace = namespace

    def fail(self, message: str, node: ast.AST, hint: str | None = None) -> ExpressionError:
        return ExpressionError(message, self.source.offset(node), hint)

    def build(self, node: ast.AST) -> sympy.Expr:
        if type(node) in _REFUSED_NODES:
            raise self.fail(f"{_REFUSED_NODES[type(node)]} not allowed in expressions", node)
        method = getattr(self, f"build_{type(node).__name__}", None)
        if method is None:
            raise self.fail(f"'{self.source.segment(node) or type(node).__name__}' is not allowed in expressions", node)
        return method(node)

    def build_Constant(self, node: ast.Constant) -> sympy.Expr:
        value = node.value
        if isinstance(value, (str, bytes)):
            raise self.fail("strings are not allowed in expressions; only numbers and names", node)
        if isinstance(value, bool) or value is None or value is Ellipsis:
            raise self.fail(f"'{self.source.segment(node)}' is not allowed in expressions; only numbers and names", node)
        return self.numeral(self.source.segment(node), node)

    def numeral(self, token: str, node: ast.AST) -> sympy.Expr:
        """A decimal numeral read exactly (0.1 is 1/10), within MAX_DIGITS."""
        if not _DECIMAL.fullmatch(token):
            raise self.fail(
                f"'{token}' is not a decimal number",
                node,
                "numbers are written like 12, 0.5 or 1e-3 (no 0x, 0o, 0b, _ or j)",
            )
        mantissa, _, exponent = token.lower().partition("e")
        significant = mantissa.replace(".", "").lstrip("0")
        scale = (int(exponent) if exponent else 0) + len(mantissa.split(".")[0].lstrip("0"))
        # Checked on the text, before Rational('1e999999999') would build a billion-digit integer.
        if significant and (abs(scale) > MAX_DIGITS or len(significant) > MAX_DIGITS):
            raise self.fail(
                f"number '{token}' is out of range (limit {MAX_DIGITS} digits)",
                node,
                f"numbers must be smaller than 1e{MAX_DIGITS} and, unless 0, larger than 1e-{MAX_DIGITS}",
            )
        number = sympy.Rational(token) if significant else sympy.Integer(0)
        if _digits(number) > MAX_DIGITS:
            raise self.fail(f"number '{token}' has more than {MAX_DIGITS} digits (limit {MAX_DIGITS})", node)
        return number

    def build_Name(self, node: ast.Name) -> sympy.Expr:
        name = node.id
        if name in self.namespace.names:
            return self.namespace.names[name]
        if name in CONSTANTS:
            return CONSTANTS[name]
        if name in FUNCTIONS or name in DERIVATIVE_FUNCTIONS:
            raise self.fail(f"function '{name}' used without arguments", node, f"write {name}(...)")
        if name.startswith("__"):
            raise self.fail(f"'{name}': double-underscore names are never allowed", node)
        declare = f"declare '{name}' under parameters, coordinates or definitions"
        derivative = derivative_hint(name, self._derivative_targets(), sorted(self.namespace.accelerations))
        if derivative:
            raise self.fail(f"unknown name '{name}'", node, derivative)
        suggestion = did_you_mean(name, self.namespace.known_names())
        raise self.fail(f"unknown name '{name}'", node, f"{suggestion} Or {declare}." if suggestion else declare)

    def _derivative_targets(self) -> list[str]:
        """The names dot() takes, coordinates first (a definition's rate is rarer)."""
        velocities = self.namespace.velocities
        return sorted(velocities, key=lambda name: (self.namespace.kinds.get(name) != "a coordinate", name))

    def build_UnaryOp(self, node: ast.UnaryOp) -> sympy.Expr:
        if isinstance(node.op, ast.USub):
            return -self.build(node.operand)
        if isinstance(node.op, ast.UAdd):
            return self.build(node.operand)
        raise self.fail(f"operator '{_OPERATOR_SYMBOLS.get(type(node.op), '?')}' is not allowed; only unary + and -", node)

    def build_BinOp(self, node: ast.BinOp) -> sympy.Expr:
        group = _chain_group(node)
        if group is not None:
            return self.build_chain(node, group)
        if not isinstance(node.op, ast.Pow):
            symbol = _OPERATOR_SYMBOLS.get(type(node.op), type(node.op).__name__)
            raise self.fail(f"operator '{symbol}' is not allowed; use + - * / ** (or ^)", node)
        base = self.build(node.left)
        exponent = self.build(node.right)
        self.check_power(base, exponent, node)
        result = base**exponent
        self.check_exponents(result, node)
        return result

    def build_chain(self, node: ast.BinOp, group: tuple[type, ...]) -> sympy.Expr:
        """a + b - c + ... (or a * b / c ...) built iteratively: long sums never recurse deeply."""
        links: list[tuple[ast.operator, ast.AST]] = []
        current: ast.AST = node
        while _chain_group(current) == group:
            links.append((current.op, current.right))  # type: ignore[attr-defined]
            current = current.left  # type: ignore[attr-defined]
        terms = [self.build(current)]
        for operator, operand in reversed(links):
            value = self.build(operand)
            if isinstance(operator, ast.Sub):
                value = -value
            elif isinstance(operator, ast.Div):
                if value == 0:
                    raise self.fail("division by zero", operand)
                value = 1 / value
            terms.append(value)
        result = sympy.Add(*terms) if group is _SUMS else sympy.Mul(*terms)
        if group is _PRODUCTS:
            self.check_exponents(result, node)
        return result

    def check_power(self, base: sympy.Expr, exponent: sympy.Expr, node: ast.AST) -> None:
        """Refuse, before sympy evaluates base**exponent, powers whose numbers would grow past the limits."""
        if not exponent.is_Number:
            return
        if abs(exponent) > MAX_EXPONENT:
            raise self.fail(
                f"exponent {exponent} is larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})",
                node,
                "large powers such as 2**2**2**2**2 or 9**9**9 are refused before they are computed",
            )
        # a literal zero only: base.is_zero asks the assumptions of a whole sum (80 ms for the double Atwood
        # machine's kinetic energy), and a symbolic zero such as x - x is already the number 0 here
        if base.is_Number and base.is_zero and exponent.is_negative:
            raise self.fail("division by zero (0 to a negative power)", node)
        # (c * x**a)**n computes c**n and x**(a*n): bound both before sympy does either.
        coefficients, exponents = _powered_parts(base)
        largest = max((_log10_size(number) for number in coefficients), default=0.0)
        if float(abs(exponent)) * largest > MAX_DIGITS:
            raise self.fail(
                f"the power would produce a number with more than {MAX_DIGITS} digits (limit {MAX_DIGITS})",
                node,
                "large powers such as ((9**9)**9)**9 are refused before they are computed",
            )
        # A root of a number is computed too (250**(1/7100) looks for an exact 7100th root): bound the order.
        roots = [exponent * inner for inner in exponents] + [exponent]
        order = max((int(root.q) for root in roots if root.is_Rational), default=1)
        if coefficients and order > MAX_EXPONENT:
            raise self.fail(
                f"a number raised to a power with denominator {order}: roots of order above {MAX_EXPONENT}"
                f" are refused (limit {MAX_EXPONENT})",
                node,
                "use a root of lower order, or make the number a parameter",
            )
        combined = max((abs(inner) for inner in exponents), default=sympy.Integer(1)) * abs(exponent)
        if combined > MAX_EXPONENT:
            raise self.fail(
                f"powers combine into exponent {combined}, larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})",
                node,
                "(x**a)**b is x**(a*b): large powers are refused before they are computed",
            )

    def check_exponents(self, result: sympy.Expr, node: ast.AST) -> None:
        """(x**a)**b and x**a * x**b combine into one exponent: that one is bounded too."""
        for _, exponent in _exponents(result):
            if abs(exponent) > MAX_EXPONENT:
                raise self.fail(
                    f"powers combine into exponent {exponent}, larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})",
                    node,
                )

    def build_Call(self, node: ast.Call) -> sympy.Expr:
        if not isinstance(node.func, ast.Name):
            raise self.fail("only calls of the listed functions by name are allowed", node)
        name = node.func.id
        if node.keywords:
            raise self.fail(f"keyword arguments are not allowed (in {name}())", node.keywords[0])
        for argument in node.args:
            if isinstance(argument, ast.Starred):
                raise self.fail("starred arguments (*a) are not allowed", argument)
        if name in DERIVATIVE_FUNCTIONS:
            return self.build_derivative(name, node)
        if name not in FUNCTIONS:
            if name.startswith("__"):
                raise self.fail(f"'{name}': double-underscore names are never allowed", node)
            raise self.fail(
                f"unknown function '{name}'",
                node,
                did_you_mean(name, list(FUNCTIONS)) or "functions: " + " ".join(FUNCTIONS),
            )
        arity = FUNCTION_ARITY[name]
        if len(node.args) != arity:
            raise self.fail(f"{name}() takes {arity} argument{'s' if arity > 1 else ''}, got {len(node.args)}", node)
        arguments = [self.build(argument) for argument in node.args]
        for argument, argument_node in zip(arguments, node.args):
            # Mechanics is real; and sympy's evaluation of atan2 and friends at complex numbers such as
            # acos(3300) can run without end.
            if argument.is_number and argument.is_extended_real is False:
                raise self.fail(f"the argument of {name}() is not a real number", argument_node)
        with distribute(True):  # a function's own simplification (cosh(-a) = cosh(a)) loops without it
            return FUNCTIONS[name](*arguments)

    def build_derivative(self, name: str, node: ast.Call) -> sympy.Expr:
        table = self.namespace.velocities if name == "dot" else self.namespace.accelerations
        if len(node.args) != 1 or not isinstance(node.args[0], ast.Name):
            raise self.fail(f"{name}() takes one coordinate or definition name, for example {name}(x)", node)
        target = node.args[0].id
        if target in table:
            return table[target]
        kind = self.namespace.kinds.get(target)
        if kind is not None:
            raise self.fail(f"{name}() takes a coordinate or a definition; '{target}' is {kind}", node.args[0])
        if target in self.namespace.names or target in CONSTANTS:
            raise self.fail(f"{name}() takes a coordinate or a definition; '{target}' is neither", node.args[0])
        if name == "ddot" and target in self.namespace.velocities:
            raise self.fail("ddot() is not allowed here", node)
        raise self.fail(
            f"unknown name '{target}' in {name}()",
            node.args[0],
            did_you_mean(target, sorted(table)),
        )


def _scan(text: str) -> None:
    """Refuse, character by character, what the language never contains (before Python's parser sees it)."""
    for index, char in enumerate(text):
        if not char.isascii():
            # Python would fold some of these (NFKC: U+FB01 'fi' -> 'fi') into ASCII names.
            raise ExpressionError(
                f"non-ASCII character {char!r} (U+{ord(char):04X}) in expression", index, "names are ASCII identifiers"
            )
        if not char.isprintable() and char not in "\n\t\r":
            raise ExpressionError(f"control character {char!r} in expression", index)
        if char == "#":
            # Python would read the rest as a comment and silently drop it.
            raise ExpressionError("'#' is not allowed in expressions (it would start a comment)", index)
        if char == "\\":
            raise ExpressionError("backslashes are not allowed in expressions", index)
    equals = _BARE_EQUALS.search(text)
    if equals and _paren_depth(text, equals.start()) == 0:
        raise ExpressionError("'=' is not allowed in an expression", equals.start(), "only a constraint may be an equation 'lhs = rhs'")
    run = _DIGIT_RUN.search(text)
    if run:
        raise ExpressionError(f"number has more than {MAX_DIGITS} digits (limit {MAX_DIGITS})", run.start())
    depth = 0
    for index, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if depth > MAX_DEPTH:
            raise ExpressionError(f"expression is nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})", index)


_PRIMED = re.compile(r"(?<![A-Za-z_0-9.'\"])([A-Za-z_][A-Za-z_0-9]*)\s*('+)")


def _refuse_primes(text: str, namespace: Namespace) -> None:
    """Refuse x' and x'' (Python would read a string), saying how a derivative is written."""
    primed = _PRIMED.search(text)
    if primed is None:
        return
    name, primes = primed.groups()
    written = f"{name}{primes}"
    targets = sorted(namespace.velocities)
    if len(primes) <= 2 and name in targets:
        hint = derivative_hint(written, targets, sorted(namespace.accelerations))
    else:
        hint = DERIVATIVE_HINT[0].upper() + DERIVATIVE_HINT[1:]
    raise ExpressionError(f"\"{written}\": a prime is not a derivative in holocon", primed.start(), hint)


def _paren_depth(text: str, end: int) -> int:
    return text.count("(", 0, end) - text.count(")", 0, end)


def _numeral_at(text: str, column: int) -> str | None:
    """The numeral-like token (digits, letters, dots) that covers `column`, if any."""
    for match in _NUMERAL_TOKEN.finditer(text):
        if match.start() <= column <= match.end():
            return match.group(0)
    return None


def _syntax_error(error: SyntaxError, source: _Source) -> ExpressionError:
    """A short message for Python's syntax errors, at the offending column."""
    column = (error.offset or 0) - 1
    if column < 0 or column >= len(source.text):
        column = len(source.text.rstrip())
    detail = (error.msg or "invalid syntax").split(" (")[0].split(";")[0]
    token = _numeral_at(source.text, column)
    hint = None
    if "leading zeros" in detail:
        detail, hint = "numbers cannot have leading zeros (012)", "write 12 (YAML 1.1 would read 012 as 10)"
    elif "decimal literal" in detail and token:
        detail = f"'{token}' is not a number"
    elif detail.startswith("invalid syntax"):
        detail = "invalid syntax"
        adjacent = _adjacent_operands(source.text, column)
        if adjacent is not None:
            # Python points at the start of the expression it could not read: the second operand is the mistake
            column, first, second = adjacent
            if first == "dot" and second.isidentifier():
                detail, hint = f"'dot {second}' without parentheses", f"write dot({second})"
            else:
                detail, hint = f"an operator is missing between '{first}' and '{second}'", "write * for a product"
    return ExpressionError(f"syntax error: {detail}", source.at(column), hint)


def _adjacent_operands(text: str, start: int) -> tuple[int, str, str] | None:
    """The first two operands side by side without an operator (`dot x`, `2 x`) from column `start` on:
    the second one's column and both texts."""
    import io
    import tokenize

    previous: tokenize.TokenInfo | None = None
    try:
        for token in tokenize.generate_tokens(io.StringIO(text).readline):
            operand = token.type in (tokenize.NAME, tokenize.NUMBER)
            if operand and previous is not None and token.start[1] >= start and not keyword.iskeyword(previous.string):
                return token.start[1], previous.string, token.string
            previous = token if operand or token.string == ")" else None
    except (tokenize.TokenError, SyntaxError):
        pass
    return None


def parse_expression(text: str, namespace: Namespace) -> sympy.Expr:
    """Parse `text` in the input language into sympy, refusing everything off the whitelist."""
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression, got {type(text).__name__}")
    if len(text) > MAX_SUM_LENGTH:
        raise ExpressionError(f"expression is longer than {MAX_SUM_LENGTH} characters (limit {MAX_SUM_LENGTH})")
    _scan(text)
    stripped = text.strip()
    if not stripped:
        raise ExpressionError("empty expression")
    source = _Source(stripped, len(text) - len(text.lstrip()))
    try:
        tree = ast.parse(source.text, mode="eval")
    except SyntaxError as error:
        _refuse_primes(text, namespace)  # x' reads as the start of a string: say what it meant instead
        raise _syntax_error(error, source) from None
    except (RecursionError, MemoryError, ValueError):
        if len(text) > MAX_LENGTH:
            raise ExpressionError(f"expression is longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})") from None
        raise ExpressionError(f"expression is too complex to parse (limit {MAX_DEPTH} levels)") from None
    _check_shape(tree, source, len(stripped))
    # Without distribution 2*(a + b) stays a product, as sympy keeps it in results such as
    # factor_terms((a + b)/2): so every expression holocon prints reads back to the same tree.
    # (A thread-local sympy setting, restored on leaving the block.)
    try:
        with distribute(False):
            result = _Builder(source, namespace).build(tree.body)
    except RecursionError:  # a safety net: the shape limits above keep the builder itself shallow
        raise ExpressionError("expression is too complex for sympy to build", source.at(0), "split it into definitions") from None
    except (ValueError, OverflowError, ZeroDivisionError, MemoryError) as error:  # sympy failing on numbers past the checks
        raise ExpressionError(f"sympy cannot evaluate this expression ({type(error).__name__})", source.at(0)) from None
    _check_result(result, source)
    return result


def _check_result(result: sympy.Expr, source: _Source) -> None:
    """What sympy made of the text: finite, and every number and exponent within the limits."""
    if result.has(*_UNDEFINED):
        raise ExpressionError(
            "expression is undefined or infinite (a division by zero, log(0), tan(pi/2), ...)", source.at(0)
        )
    for number in _rationals(result):
        if _digits(number) > MAX_DIGITS:
            raise ExpressionError(f"expression computes a number with more than {MAX_DIGITS} digits (limit {MAX_DIGITS})", source.at(0))
    for _, exponent in _exponents(result):
        if abs(exponent) > MAX_EXPONENT:
            raise ExpressionError(
                f"powers combine into exponent {exponent}, larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})", source.at(0)
            )


class _InputLanguagePrinter(StrPrinter):
    """sympy's str printer, with the few atoms it prints outside the input language rewritten."""

    def _print_Float(self, expr: sympy.Float) -> str:
        return repr(float(expr))

    def _print_ImaginaryUnit(self, expr: sympy.Expr) -> str:
        return "sqrt(-1)"

    # Functions sympy may produce that the language spells through its own (coth -> 1/tanh).
    def _print_coth(self, expr: sympy.Expr) -> str:
        return f"(1/tanh({self._print(expr.args[0])}))"

    def _print_sech(self, expr: sympy.Expr) -> str:
        return f"(1/cosh({self._print(expr.args[0])}))"

    def _print_csch(self, expr: sympy.Expr) -> str:
        return f"(1/sinh({self._print(expr.args[0])}))"

    def _print_acot(self, expr: sympy.Expr) -> str:
        return f"atan(1/({self._print(expr.args[0])}))"


class _RememberingPrinter(_InputLanguagePrinter):
    """The input-language printer remembering the text of every sum and product it printed (the text of a
    subexpression does not depend on where it stands: its parent adds the parentheses)."""

    def __init__(self, settings: dict[str, Any]) -> None:
        super().__init__(settings)
        self._texts: dict[sympy.Expr, str] = {}

    def _print_Add(self, expr: sympy.Expr, order: str | None = None) -> str:
        if expr not in self._texts:
            self._texts[expr] = super()._print_Add(expr, order)
        return self._texts[expr]

    def _print_Mul(self, expr: sympy.Expr) -> str:
        if expr not in self._texts:
            self._texts[expr] = super()._print_Mul(expr)
        return self._texts[expr]


_PRINTER = _InputLanguagePrinter({"order": None})


def to_text(expr: sympy.Expr, printer: StrPrinter = _PRINTER) -> str:
    """Print a sympy expression in the input language (reads back with parse_expression); a cached closed form as stored."""
    if type(expr).__name__ == "PrintedExpression":  # holocon.numeric.integrate's record of an expression printed by this function
        return expr.text
    return printer.doprint(as_expr(expr))


def text_printer() -> Callable[[sympy.Expr], str]:
    """to_text for one document: whole expressions and their sums and products are printed once.

    The denominators of a Cartesian pendulum's accelerations recur in its multipliers, forces and mu -> 0
    limit: printing the double Atwood machine's JSON document took 0.26 s, 0.10 s remembering them.
    """
    printer = _RememberingPrinter({"order": None})
    return remembering(lambda expr: to_text(expr, printer))
