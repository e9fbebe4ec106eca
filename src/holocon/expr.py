"""The expression language: a whitelist parser (text -> sympy) and the printer back to text.

User text is parsed with Python's `ast` and every node is checked against a whitelist before a
sympy object is built from it; nothing is ever passed to eval, exec, sympify or parse_expr.
"""

from __future__ import annotations

import ast
import difflib
import keyword
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import sympy
from sympy.printing.str import StrPrinter

from holocon.errors import ExpressionError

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

MAX_LENGTH = 5000
MAX_NODES = 2000
MAX_DEPTH = 60
MAX_INTEGER_DIGITS = 40
MAX_FLOAT = 1e300
MAX_EXPONENT = 100  # |n| in x**n for a numeric n
MAX_RESULT_DIGITS = 100  # digits of a number computed from literals (9**9**9 is refused)


@dataclass(frozen=True)
class Namespace:
    """What names mean in one system: plain names, dot(name) and ddot(name)."""

    names: Mapping[str, sympy.Expr]
    velocities: Mapping[str, sympy.Expr] = field(default_factory=dict)
    accelerations: Mapping[str, sympy.Expr] = field(default_factory=dict)
    kinds: Mapping[str, str] = field(default_factory=dict)  # name -> "coordinate", "parameter", ...

    def known_names(self) -> list[str]:
        """Every name an expression may use, for suggestions."""
        return sorted(set(self.names) | set(CONSTANTS))


def is_valid_name(name: str) -> bool:
    """An ASCII identifier that is not a Python keyword and has no leading underscore."""
    return (
        name.isascii()
        and name.isidentifier()
        and not keyword.iskeyword(name)
        and not name.startswith("_")
    )


def closest(name: str, candidates: list[str]) -> str | None:
    """The candidate most like `name`, if any is close."""
    matches = difflib.get_close_matches(name, candidates, n=1, cutoff=0.5)
    return matches[0] if matches else None


def _did_you_mean(name: str, candidates: list[str]) -> str | None:
    best = closest(name, candidates)
    return f"did you mean '{best}'?" if best else None


_REFUSED_NODES: Mapping[type, str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscripts",
    ast.Lambda: "lambda",
    ast.ListComp: "comprehensions",
    ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions",
    ast.GeneratorExp: "comprehensions",
    ast.Starred: "starred arguments",
    ast.NamedExpr: "the walrus operator :=",
    ast.Compare: "comparisons",
    ast.BoolOp: "boolean operators",
    ast.IfExp: "conditional expressions",
    ast.Tuple: "tuples",
    ast.List: "lists",
    ast.Dict: "dicts",
    ast.Set: "sets",
    ast.JoinedStr: "strings",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.Slice: "slices",
}

_BINARY_OPERATORS: Mapping[type, str] = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Pow: "**",
}


class _Source:
    """The text after `^` -> `**`, with a map from its offsets back to the user's text."""

    def __init__(self, text: str) -> None:
        pieces: list[str] = []
        self.origin: list[int] = []
        for index, char in enumerate(text):
            if char == "^":
                pieces.append("**")
                self.origin += [index, index]
            else:
                pieces.append(char)
                self.origin.append(index)
        self.origin.append(len(text))
        self.text = "".join(pieces)

    def offset(self, node: ast.AST) -> int:
        column = getattr(node, "col_offset", 0) or 0
        return self.origin[min(column, len(self.origin) - 1)]


def _check_shape(tree: ast.AST, source: _Source) -> None:
    """Refuse oversized or over-deep trees before building anything (iteratively, no recursion)."""
    count = 0
    stack: list[tuple[ast.AST, int]] = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise ExpressionError(
                f"expression has more than {MAX_NODES} nodes (limit {MAX_NODES})",
                source.offset(node),
                "split it into definitions",
            )
        if depth > MAX_DEPTH:
            raise ExpressionError(
                f"expression is nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})",
                source.offset(node),
                "split it into definitions",
            )
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))


def _literal_magnitude_digits(value: sympy.Expr) -> float:
    """Decimal digits of a numeric literal value (0 for zero), for growth limits."""
    magnitude = abs(float(value)) if value.is_finite else math.inf
    return math.log10(magnitude) if magnitude > 0 else 0.0


class _Builder:
    """Builds a sympy expression from a checked ast, one whitelisted node type at a time."""

    def __init__(self, source: _Source, namespace: Namespace) -> None:
        self.source = source
        self.namespace = namespace

    def fail(self, message: str, node: ast.AST, hint: str | None = None) -> ExpressionError:
        return ExpressionError(message, self.source.offset(node), hint)

    def build(self, node: ast.AST) -> sympy.Expr:
        if type(node) in _REFUSED_NODES:
            raise self.fail(f"{_REFUSED_NODES[type(node)]} are not allowed in expressions", node)
        method = getattr(self, f"build_{type(node).__name__}", None)
        if method is None:
            raise self.fail(f"'{type(node).__name__}' is not allowed in expressions", node)
        return method(node)

    def build_Constant(self, node: ast.Constant) -> sympy.Expr:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = "strings" if isinstance(value, (str, bytes)) else f"the literal {value!r}"
            raise self.fail(f"{kind} are not allowed in expressions; only numbers", node)
        if isinstance(value, int):
            if len(str(value)) > MAX_INTEGER_DIGITS:
                raise self.fail(
                    f"integer literal has more than {MAX_INTEGER_DIGITS} digits"
                    f" (limit {MAX_INTEGER_DIGITS})",
                    node,
                )
            return sympy.Integer(value)
        if not math.isfinite(value) or abs(value) > MAX_FLOAT:
            raise self.fail(f"number literal is too large (limit {MAX_FLOAT:g})", node)
        return sympy.Rational(repr(value))

    def build_Name(self, node: ast.Name) -> sympy.Expr:
        name = node.id
        if name in self.namespace.names:
            return self.namespace.names[name]
        if name in CONSTANTS:
            return CONSTANTS[name]
        if name in FUNCTIONS or name in DERIVATIVE_FUNCTIONS:
            raise self.fail(f"function '{name}' used without arguments", node, f"write {name}(...)")
        raise self.fail(
            f"unknown name '{name}'", node, _did_you_mean(name, self.namespace.known_names())
        )

    def build_UnaryOp(self, node: ast.UnaryOp) -> sympy.Expr:
        operand = self.build(node.operand)
        if isinstance(node.op, ast.USub):
            return -operand
        if isinstance(node.op, ast.UAdd):
            return operand
        raise self.fail("only unary + and - are allowed", node)

    def build_BinOp(self, node: ast.BinOp) -> sympy.Expr:
        if type(node.op) not in _BINARY_OPERATORS:
            raise self.fail(
                f"operator '{type(node.op).__name__}' is not allowed; use + - * / ** (or ^)", node
            )
        left = self.build(node.left)
        right = self.build(node.right)
        if isinstance(node.op, ast.Pow):
            self.check_power(left, right, node)
            return left**right
        if isinstance(node.op, ast.Div) and right == 0:
            raise self.fail("division by zero", node)
        return {
            ast.Add: lambda: left + right,
            ast.Sub: lambda: left - right,
            ast.Mult: lambda: left * right,
            ast.Div: lambda: left / right,
        }[type(node.op)]()

    def check_power(self, base: sympy.Expr, exponent: sympy.Expr, node: ast.AST) -> None:
        if exponent.is_number:
            if not exponent.is_finite or abs(float(exponent)) > MAX_EXPONENT:
                raise self.fail(f"exponent is larger than {MAX_EXPONENT} (limit {MAX_EXPONENT})", node)
            if base.is_number and base.is_finite:
                if base == 0 and exponent.is_negative:
                    raise self.fail("division by zero (0 to a negative power)", node)
                digits = abs(float(exponent)) * _literal_magnitude_digits(base)
                if digits > MAX_RESULT_DIGITS:
                    raise self.fail(
                        f"number grows past {MAX_RESULT_DIGITS} digits (limit {MAX_RESULT_DIGITS})",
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
                raise self.fail("starred arguments are not allowed", argument)
        if name in DERIVATIVE_FUNCTIONS:
            return self.build_derivative(name, node)
        if name not in FUNCTIONS:
            dunder = name.startswith("__")
            raise self.fail(
                f"unknown function '{name}'" + (" (double-underscore names are never allowed)" if dunder else ""),
                node,
                _did_you_mean(name, list(FUNCTIONS)) or "functions: " + " ".join(FUNCTIONS),
            )
        arity = FUNCTION_ARITY[name]
        if len(node.args) != arity:
            raise self.fail(f"{name}() takes {arity} argument{'s' if arity > 1 else ''}, got {len(node.args)}", node)
        return FUNCTIONS[name](*(self.build(argument) for argument in node.args))

    def build_derivative(self, name: str, node: ast.Call) -> sympy.Expr:
        table = self.namespace.velocities if name == "dot" else self.namespace.accelerations
        if len(node.args) != 1 or not isinstance(node.args[0], ast.Name):
            raise self.fail(f"{name}() takes one coordinate or definition name", node)
        target = node.args[0].id
        if target in table:
            return table[target]
        kind = self.namespace.kinds.get(target)
        if kind is not None:
            raise self.fail(f"{name}() takes a coordinate or a definition; '{target}' is {kind}", node.args[0])
        if name == "ddot" and target in self.namespace.velocities:
            raise self.fail("ddot() is not allowed here", node)
        raise self.fail(
            f"unknown name '{target}' in {name}()",
            node.args[0],
            _did_you_mean(target, sorted(table)),
        )


def parse_expression(text: str, namespace: Namespace) -> sympy.Expr:
    """Parse `text` in the input language into sympy, refusing everything off the whitelist."""
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression is longer than {MAX_LENGTH} characters (limit {MAX_LENGTH})")
    for index, char in enumerate(text):
        if not char.isascii():
            raise ExpressionError(
                f"non-ASCII character {char!r} in expression", index, "names are ASCII identifiers"
            )
        if not char.isprintable() and char not in "\n\t":
            raise ExpressionError(f"control character {char!r} in expression", index)
    if text.count("(") > MAX_DEPTH:
        depth = 0
        for index, char in enumerate(text):
            depth += {"(": 1, ")": -1}.get(char, 0)
            if depth > MAX_DEPTH:
                raise ExpressionError(
                    f"expression is nested more than {MAX_DEPTH} levels deep (limit {MAX_DEPTH})", index
                )
    if not text.strip():
        raise ExpressionError("empty expression")
    source = _Source(text.strip().replace("\n", " ").replace("\t", " "))
    leading = len(text) - len(text.lstrip())
    source.origin = [offset + leading for offset in source.origin]
    try:
        tree = ast.parse(source.text, mode="eval")
    except SyntaxError as error:
        column = max((error.offset or 1) - 1, 0)
        detail = (error.msg or "invalid syntax").split(" (")[0]
        if "leading zeros" in detail:
            detail = "numbers cannot have leading zeros (012); write 12"
        raise ExpressionError(f"syntax error: {detail}", source.origin[min(column, len(source.origin) - 1)]) from None
    except (RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"expression is too complex to parse (limit {MAX_DEPTH} levels)") from None
    _check_shape(tree, source)
    return _Builder(source, namespace).build(tree.body)


class _InputLanguagePrinter(StrPrinter):
    """sympy's str printer, with floats printed so that they read back to the same double."""

    def _print_Float(self, expr: sympy.Float) -> str:
        return repr(float(expr))


_PRINTER = _InputLanguagePrinter({"order": None})


def to_text(expr: sympy.Expr) -> str:
    """Print a sympy expression in the input language (reads back with parse_expression)."""
    return _PRINTER.doprint(sympy.sympify(expr))
