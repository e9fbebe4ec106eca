"""Numeric form of a System: the index-1 equations and the constraint functions, generated once as numpy code.

The symbolic pieces come from the derivation's mass-matrix form (holocon.symbolic.derive, cached on disk by the
CLI): with E_i = d/dt(dL0/dqdot_i) + mu dL0/dqdot_i - dL0/dq_i = M qdd - b the motion obeys

    [ M  -J^T ] [ qdd    ]   [ b + Q ]
    [ J   0   ] [ Lambda ] = [  -c   ],       J qdd + c = d^2 f/dt^2,

and lambda_k = Lambda_k exp(mu t). Every function takes (t, q, qd, mu, p) or a prefix of it, with q, qd and
p numpy vectors in the order of system.coordinates and system.parameters; mu and parameters stay
arguments so that one generated model serves every --mu and --set. The functions are numpy code, so they
also accept arrays of states (one array per coordinate, one entry per run; holocon.numeric.ensemble uses that).

The functions are kept as their SOURCE TEXT (`NumericCode`), which the cache stores next to the derivation
(holocon.io.cache, a JSON payload, never a pickle of code). Source read back from the cache is executed only
after `validate_source` has parsed it and found nothing but one function of arithmetic, calls of the numpy
functions in FUNCTION_NAMES and list/tuple unpacking. This module imports neither sympy nor scipy at its top:
a cached solve builds its model from text with numpy alone (`model_from_code`).

The dynamics function returns the nonzero entries of M and of J (the -J^T block is J's mirror and is not
generated), then b + Q and -c; the generated code is tidied (`_tidy`: float literals, x*x for x**2, b - a for
-a + b, squared sums' bases as temporaries) and its list of numbers read into numpy by struct (`_Floats`), all
measured on the 100-chain. Each bias c_k keeps its constraint's grouping where that is shorter (`compact_bias`).
Where many entries are affine in the state with coefficients of mu and p alone (Cartesian systems: M, J of
distance constraints, b + Q), a single state's dynamics computes those as one sparse product per call and
generates only the others (`LinearPart`, `NumericModel.evaluator`); the full function stays for arrays of states.
Of those others, entries that are one formula of different state entries (a long chain's biases) are generated
once as a function of arrays over a gather (`RepeatedGroup`, `repeated_groups`).

The linear system of every step is solved by the cheapest of three layouts (`choose_layout`, measured in
benchmarks/numeric.py):
- "dense": the entries (and J's mirror) scattered into (n + m)^2 and numpy.linalg.solve (small systems);
- "schur": where M is diagonal (Cartesian coordinates), Lambda from the m x m Schur complement
  S = J M^-1 J^T (assembled from J's nonzero entries only) and qdd = M^-1 (b + Q + J^T Lambda);
- "banded": the same, with S solved as a symmetric positive definite band matrix when its bandwidth is
  small: LAPACK dptsv where S is tridiagonal (a chain), dpbsv otherwise.
The integration (holocon.numeric.integrate) limits BLAS to one thread around these small solves.
"""

from __future__ import annotations

import ast
import functools
import json
import math
import re
import struct
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from holocon.errors import SourcePosition
from holocon.model import SystemLookups, frozen_mapping

if TYPE_CHECKING:
    from holocon.model import Derivation, System

Vector = np.ndarray

# numpy names the generated code may call (lambdify's numpy printer): nothing that reaches files,
# processes, attributes or Python's own machinery.
FUNCTION_NAMES = frozenset({
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh", "arcsinh", "arccosh",
    "arctanh", "exp", "log", "sqrt", "abs", "sign", "power", "hypot", "exp2", "log2", "log10", "expm1", "log1p", "array",
})
CONSTANT_NAMES = frozenset({"pi", "e"})
ARGUMENT_PREFIX = "_a"  # generated argument names: _a0, _a1, ... (system files cannot name anything starting with _)
# Bounds on generated source, each far above what the generator emits for the shipped systems and the
# 100-chain, so that a cached text cannot make validation or a solve take unbounded time or memory:
MAX_SOURCE_CHARS = 8 * 1024 * 1024
MAX_EXPRESSION_DEPTH = 900  # syntax-tree levels (a 500-term sum is 500 levels; Python's compiler stops near 1000)
MAX_POWER_EXPONENT = 1024  # |n| of a constant exponent (expressions bound theirs to 100)
MAX_INTEGER_DIGITS = 320  # digits of an integer literal (only p/q of big rationals, which the language bounds to 100)
LAYOUTS = ("auto", "dense", "schur", "banded")
# Measured (benchmarks/numeric.py --part layouts): below this many unknowns the one dense LAPACK call beats
# the Schur complement's handful of numpy calls; the band solve wins once S is large and narrow.
SCHUR_MIN_UNKNOWNS = 24
BANDED_MIN_CONSTRAINTS = 8


class UnsafeSource(ValueError):
    """Generated source that is not the plain arithmetic holocon writes (refused, never executed)."""


# ---------------------------------------------------------------------------------------- system summary


@dataclass(frozen=True)
class ParameterInfo:
    """A parameter's name, default value and description, without its sympy symbol."""

    name: str
    value: float | None
    description: str = ""


@dataclass(frozen=True)
class SystemInfo(SystemLookups):
    """What solving and rendering need of a System, as plain data (names, numbers, texts and file positions).

    A cached solve works with this instead of a System, so it never imports sympy; `load()` gives the full
    System when symbolic work turns out to be needed after all.
    """

    name: str
    source: str
    text: str
    title: str
    description: str
    time_name: str
    coordinate_names: tuple[str, ...]
    parameters: tuple[ParameterInfo, ...]
    mu_value: float
    independent_names: tuple[str, ...] | None
    constraint_texts: tuple[str, ...]
    initial_keys: tuple[str, ...]
    positions: Mapping[str, SourcePosition] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=frozen_mapping)  # System.units: name -> canonical unit text

    @property
    def multiplier_names(self) -> tuple[str, ...]:
        """lambda_1 ... lambda_m, in the order of the constraints."""
        return tuple(f"lambda_{index + 1}" for index in range(len(self.constraint_texts)))


    def load(self) -> System:
        """The full System of this text (imports sympy)."""
        from holocon.io.load import load_system_text

        return load_system_text(self.text.encode("utf-8"), self.source)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON data (positions as [file, line, column])."""
        return {
            "name": self.name, "source": self.source, "text": self.text, "title": self.title, "description": self.description,
            "time_name": self.time_name, "coordinate_names": list(self.coordinate_names),
            "parameters": [[p.name, p.value, p.description] for p in self.parameters], "mu_value": self.mu_value,
            "independent_names": None if self.independent_names is None else list(self.independent_names),
            "constraint_texts": list(self.constraint_texts), "initial_keys": list(self.initial_keys),
            "positions": {key: [pos.file, pos.line, pos.column] for key, pos in self.positions.items()},
            "units": dict(self.units),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> SystemInfo:
        """The inverse of to_json (raises KeyError/TypeError/ValueError on anything malformed)."""
        independent = data["independent_names"]
        return cls(
            name=str(data["name"]), source=str(data["source"]), text=str(data["text"]), title=str(data["title"]),
            description=str(data["description"]), time_name=str(data["time_name"]),
            coordinate_names=tuple(str(name) for name in data["coordinate_names"]),
            parameters=tuple(ParameterInfo(str(n), None if v is None else float(v), str(d)) for n, v, d in data["parameters"]),
            mu_value=float(data["mu_value"]),
            independent_names=None if independent is None else tuple(str(name) for name in independent),
            constraint_texts=tuple(str(text) for text in data["constraint_texts"]),
            initial_keys=tuple(str(key) for key in data["initial_keys"]),
            positions={str(key): SourcePosition(str(f), int(line), int(col)) for key, (f, line, col) in data["positions"].items()},
            units=frozen_mapping({_unit_key(key): _unit_text(unit) for key, unit in data["units"].items()}),
        )


def system_info(system: System | SystemInfo) -> SystemInfo:
    """The plain-data summary of a System (a SystemInfo is returned as it is)."""
    if isinstance(system, SystemInfo):
        return system
    from holocon.io.expr import to_text

    return SystemInfo(
        name=system.name, source=system.source, text=system.text, title=system.title, description=system.description,
        time_name=system.time.name, coordinate_names=system.coordinate_names,
        parameters=tuple(ParameterInfo(p.name, p.value, p.description) for p in system.parameters), mu_value=float(system.mu_value),
        independent_names=None if system.independent is None else tuple(symbol.name for symbol in system.independent),
        constraint_texts=tuple(to_text(f) for f in system.constraints), initial_keys=tuple(system.initial),
        positions=dict(system.positions), units=frozen_mapping(system.units),
    )


# a stored unit is printed into CSV headers and plot labels: only the characters of a canonical unit text and of
# the keys of System.units are accepted from the cache, so a damaged entry is a miss, never markup
_UNIT_TEXT = re.compile(r"[A-Za-z0-9_*/^().\- ]{1,200}")
_UNIT_KEY = re.compile(r"(?:[A-Za-z][A-Za-z0-9_]*|d?dot\([A-Za-z][A-Za-z0-9_]*\)|[Qp]\([A-Za-z][A-Za-z0-9_]*\))")


def _unit_text(value: object) -> str:
    if not isinstance(value, str) or not _UNIT_TEXT.fullmatch(value):
        raise ValueError("not a unit text")
    return value


def _unit_key(value: object) -> str:
    if not isinstance(value, str) or not _UNIT_KEY.fullmatch(value):
        raise ValueError("not a unit key")
    return value


# ------------------------------------------------------------------------------------------ source code


def validate_source(source: str) -> str:
    """The name of the one function `source` defines, if it is plain generated arithmetic; else UnsafeSource.

    Allowed: one undecorated function without defaults, whose body assigns names (or unpacks a list of
    names) and returns; expressions of numbers, names, + - * / ** and calls of FUNCTION_NAMES. Every name
    read must be an argument, an earlier assignment, a FUNCTION_NAMES function or pi/e.
    """
    return _compiled(source).co_name


_BINARY_OPERATORS = frozenset({ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow})
_UNARY_OPERATORS = frozenset({ast.USub, ast.UAdd})
_NUMBER_TYPES = frozenset({int, float})  # exact types: bool (an int subclass), complex, str, bytes, None are refused


@functools.lru_cache(maxsize=32)
def _compiled(source: str) -> types.CodeType:
    """The code object of the one function of a validated source (UnsafeSource otherwise).

    One pass over the syntax tree, which is then compiled as it is (not parsed again). Memoized on the text:
    a cached solve validates its sources when it reads the entry and again when it builds the functions,
    and the same text always gets the same verdict (a refusal raises, and is not memoized).
    """
    if len(source) > MAX_SOURCE_CHARS:
        raise UnsafeSource("generated source too long")
    try:
        tree = ast.parse(source, mode="exec")
    except (SyntaxError, ValueError, MemoryError, RecursionError) as error:
        raise UnsafeSource(f"not Python: {error}") from None
    if len(tree.body) != 1 or type(tree.body[0]) is not ast.FunctionDef or tree.type_ignores:
        raise UnsafeSource("expected exactly one function definition")
    function = tree.body[0]
    arguments = function.args
    if function.decorator_list or function.returns or arguments.defaults or arguments.kw_defaults or arguments.vararg \
            or arguments.kwarg or arguments.kwonlyargs or arguments.posonlyargs or getattr(function, "type_params", None):
        raise UnsafeSource("unexpected function signature")
    if any(argument.annotation is not None for argument in arguments.args):
        raise UnsafeSource("annotations are not allowed")
    for argument in arguments.args:
        # an argument may not shadow numpy's functions or constants (generate_source names them _a0, _a1, ...)
        if argument.arg in FUNCTION_NAMES or argument.arg in CONSTANT_NAMES or argument.arg.startswith("__"):
            raise UnsafeSource(f"argument '{argument.arg}' is not allowed")
    known = {argument.arg for argument in arguments.args} | FUNCTION_NAMES | CONSTANT_NAMES
    body = function.body
    if not body or type(body[-1]) is not ast.Return or body[-1].value is None:
        raise UnsafeSource("the function must end in a return")
    for statement in body:
        kind = type(statement)
        if kind is ast.Assign:
            _check_expression(statement.value, known)
            for target in statement.targets:
                for name in _targets(target):
                    if name in FUNCTION_NAMES or name in CONSTANT_NAMES:
                        raise UnsafeSource(f"'{name}' may not be assigned")
                    known.add(name)
        elif kind is ast.Return:
            _check_expression(statement.value, known)
        else:
            raise UnsafeSource(f"{kind.__name__} statements are not allowed")
    try:
        module = compile(tree, "<holocon>", "exec")
    except (RecursionError, MemoryError, ValueError, SyntaxError) as error:
        raise UnsafeSource(f"not compilable: {error}") from None
    return next(const for const in module.co_consts if isinstance(const, types.CodeType) and const.co_name == function.name)


def _check_expression(expression: ast.expr, known: set[str]) -> None:
    """UnsafeSource unless `expression` is numbers, known names, + - * / ** and calls of FUNCTION_NAMES, within bounds.

    Integers appear only as an operand of a true division (the generator writes every other number as a float,
    _tidy), so every value is a float and every operation costs the same whatever the numbers: 9**9**9 or a
    chain of squarings of a big integer cannot be expressed. A constant exponent is at most MAX_POWER_EXPONENT.
    """
    stack: list[tuple[ast.expr, int, bool]] = [(expression, 1, False)]  # node, depth, under a division
    while stack:
        node, depth, divided = stack.pop()
        if depth > MAX_EXPRESSION_DEPTH:
            raise UnsafeSource(f"expression nested deeper than {MAX_EXPRESSION_DEPTH} levels")
        kind = type(node)
        if kind is ast.Name:
            if type(node.ctx) is not ast.Load or node.id not in known or node.id.startswith("__"):
                raise UnsafeSource(f"unknown name '{node.id}'")
        elif kind is ast.BinOp:
            operator = type(node.op)
            if operator not in _BINARY_OPERATORS:
                raise UnsafeSource(f"{operator.__name__} is not allowed")
            if operator is ast.Pow:
                _check_exponent(node.right)
            stack.append((node.left, depth + 1, operator is ast.Div))
            stack.append((node.right, depth + 1, operator is ast.Div))
        elif kind is ast.Constant:
            _check_number(node.value, divided)
        elif kind is ast.UnaryOp:
            if type(node.op) not in _UNARY_OPERATORS:
                raise UnsafeSource(f"{type(node.op).__name__} is not allowed")
            stack.append((node.operand, depth + 1, divided))  # -p/q is (-p)/q
        elif kind is ast.Call:
            if node.keywords or type(node.func) is not ast.Name or node.func.id not in FUNCTION_NAMES:
                raise UnsafeSource("only calls of numpy's elementary functions are allowed")
            stack.extend((argument, depth + 1, False) for argument in node.args)
        elif kind is ast.List or kind is ast.Tuple:
            if type(node.ctx) is not ast.Load:
                raise UnsafeSource("only names can be assigned")
            stack.extend((element, depth + 1, False) for element in node.elts)
        else:
            raise UnsafeSource(f"{kind.__name__} is not allowed")


def _check_number(value: object, divided: bool) -> None:
    """UnsafeSource unless value is a finite float, or an integer of bounded size that is an operand of a division."""
    kind = type(value)
    if kind is float:
        if not math.isfinite(value):
            raise UnsafeSource(f"constant {value!r} is not allowed")
    elif kind is int:
        if not divided:
            raise UnsafeSource("integer constants are allowed only in a division")
        if value.bit_length() > MAX_INTEGER_DIGITS * 10 // 3:
            raise UnsafeSource(f"integer constant of more than {MAX_INTEGER_DIGITS} digits")
    else:  # bool (an int subclass), complex, str, bytes, None, Ellipsis
        raise UnsafeSource(f"constant {value!r} is not allowed")


def _check_exponent(exponent: ast.expr) -> None:
    """A constant exponent (a number, its negation, or n/d as the printer writes 3/2) must be at most MAX_POWER_EXPONENT."""
    if not any(type(node) is ast.Name for node in ast.walk(exponent)):
        value = _constant_value(exponent)
        if abs(value) > MAX_POWER_EXPONENT:
            raise UnsafeSource(f"constant exponent above {MAX_POWER_EXPONENT}")


def _constant_value(node: ast.expr) -> float:
    """The value of a constant exponent: a number, +/- of one, or a quotient of two (nothing else is folded)."""
    kind = type(node)
    if kind is ast.Constant and type(node.value) in _NUMBER_TYPES:
        return float(node.value) if type(node.value) is float or node.value.bit_length() < 64 else float("inf")
    if kind is ast.UnaryOp and type(node.op) in _UNARY_OPERATORS:
        return _constant_value(node.operand)
    if kind is ast.BinOp and type(node.op) is ast.Div:
        numerator, denominator = _constant_value(node.left), _constant_value(node.right)
        return float("inf") if denominator == 0 or abs(denominator) < 1 else numerator / denominator
    raise UnsafeSource("a constant exponent must be a number or a quotient of two")


def _targets(target: ast.expr) -> list[str]:
    kind = type(target)
    if kind is ast.Name:
        if target.id.startswith("__"):
            raise UnsafeSource(f"name {target.id} is not allowed")
        return [target.id]
    if kind is ast.List or kind is ast.Tuple:
        return [name for element in target.elts for name in _targets(element)]
    raise UnsafeSource("only names can be assigned")


def _namespace() -> dict[str, object]:
    names: dict[str, object] = {"__builtins__": {}}
    names.update({name: getattr(np, name) for name in FUNCTION_NAMES})
    names.update({"pi": np.pi, "e": np.e})
    return names


def function_from_source(source: str, label: str = "generated", namespace: dict[str, object] | None = None) -> Callable:
    """The function a validated generated source defines, executed with numpy's functions (or `namespace`'s) and nothing else."""
    # The function is made from its compiled body alone (no module is run): a validated, closure-free
    # function of arithmetic whose only globals are numpy's elementary functions, or another library's versions of
    # FUNCTION_NAMES (the Taylor engine's heyoka expressions)
    body = _compiled(source).replace(co_filename=f"<holocon {label}>")
    return types.FunctionType(body, _namespace() if namespace is None else namespace, body.co_name)


_OPENERS = frozenset({"=", "(", "[", ","})
_CLOSERS = frozenset({",", ")", "]", "\n", "+", "-"})


def _tidy(source: str) -> str:
    """Generated source with integer literals written as floats, name**2 as (name*name) and -a + b as b - a.

    On Python floats (a single state) a call of the 100-chain's dynamics took 95 instead of 133 us, with the
    same numbers: int op float converts the int exactly below 2**53 (and numpy casts a Python int operand to
    float64 anyway), and x*x is the correctly rounded square, which numpy's x**2 on arrays computes too. The
    parentheses keep the order of evaluation. Token by token, not through ast.unparse, whose recursion a
    200-term sum exceeds.
    """
    import io
    import tokenize

    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    line_starts = [0]
    for line in source.splitlines(keepends=True):
        line_starts.append(line_starts[-1] + len(line))

    def offset(position: tuple[int, int]) -> int:
        return line_starts[position[0] - 1] + position[1]

    edits: list[tuple[int, int, str]] = []
    index = 0
    while index < len(tokens):
        token = tokens[index]
        following = [tokens[index + k].string if index + k < len(tokens) else "" for k in (1, 2, 3)]
        if token.type == tokenize.NAME and following[:2] == ["**", "2"] and following[2] != "**" \
                and (index == 0 or tokens[index - 1].string != "."):
            edits.append((offset(token.start), offset(tokens[index + 2].end), f"({token.string}*{token.string})"))
            index += 3
            continue
        # -a + b (a unary minus and an add) as b - a: one subtraction, the same correctly rounded value
        if token.string == "-" and index > 0 and tokens[index - 1].string in _OPENERS and following[1] == "+" \
                and index + 4 < len(tokens) and tokens[index + 1].type == tokenize.NAME \
                and tokens[index + 3].type == tokenize.NAME and tokens[index + 4].string in _CLOSERS:
            edits.append((offset(token.start), offset(tokens[index + 3].end), f"{following[2]} - {following[0]}"))
            index += 4
            continue
        if token.type == tokenize.NUMBER and token.string.isdigit():
            if int(token.string) < 2**53:
                edits.append((offset(token.start), offset(token.end), f"{int(token.string)}.0"))
            elif following[0] != "/" and (index == 0 or tokens[index - 1].string != "/"):
                # an integer beside a float converts to its nearest float anyway; only p/q keeps exact integers
                # (validate_source admits integers nowhere else, so no value of generated code is an integer)
                edits.append((offset(token.start), offset(token.end), repr(float(int(token.string)))))
        index += 1
    pieces, last = [], 0
    for begin, finish, text in edits:
        pieces += [source[last:begin], text]
        last = finish
    return "".join(pieces) + source[last:]


def _common_subexpressions(expr: object) -> tuple[list, object]:
    """sympy.cse, and every non-symbol base b of b**2 made a subexpression of its own, so that _tidy writes it b*b.

    A float's ** 2.0 is a call of C pow (the grouped bias of a chain's rod has two per constraint); b*b is one
    multiplication with the same correctly rounded result.
    """
    import sympy

    replacements, reduced = sympy.cse(expr, list=False)
    taken = set().union(*(getattr(e, "free_symbols", set()) for e in (*(e for _, e in replacements), *_leaves(reduced))))
    names = sympy.numbered_symbols("sq", exclude=taken | {symbol for symbol, _ in replacements})
    bases: dict[sympy.Expr, sympy.Symbol] = {}
    hoisted: list[tuple[sympy.Symbol, sympy.Expr]] = []

    def named(power: sympy.Pow) -> sympy.Expr:
        if power.base not in bases:
            bases[power.base] = next(names)
            hoisted.append((bases[power.base], power.base))
        return bases[power.base] ** 2

    def name_bases(e: sympy.Expr) -> sympy.Expr:
        if not isinstance(e, sympy.Basic):
            return e
        return e.replace(lambda x: x.is_Pow and x.exp == 2 and not x.base.is_Symbol, named)

    result: list[tuple[sympy.Symbol, sympy.Expr]] = []
    for symbol, value in replacements:
        value = name_bases(value)
        result += hoisted
        hoisted.clear()
        result.append((symbol, value))
    reduced = _map_leaves(reduced, name_bases)
    return result + hoisted, reduced


def _leaves(expr: object) -> list:
    return [leaf for item in expr for leaf in _leaves(item)] if isinstance(expr, (list, tuple)) else [expr]


def _map_leaves(expr: object, function: Callable) -> object:
    if isinstance(expr, (list, tuple)):
        return type(expr)(_map_leaves(item, function) for item in expr)
    return function(expr)


def generate_source(args: list, expr: object, shared: bool = True) -> str:
    """The source text of lambdify(args, expr, modules="numpy"), tidied (_tidy) and checked by validate_source.

    shared: common subexpressions computed once (_common_subexpressions); without, each entry is printed as it is.
    Every symbol of `args` is printed by its position (ARGUMENT_PREFIX + index), never by its name: a user's
    parameter called `e`, `power` or `array` cannot meet numpy's names in the generated namespace, and the
    same system under other names generates the same code.
    """
    import inspect

    import sympy

    symbols = [symbol for symbol in _leaves(args) if isinstance(symbol, sympy.Symbol)]
    names = {symbol: f"{ARGUMENT_PREFIX}{index}" for index, symbol in enumerate(dict.fromkeys(symbols))}
    # lambdify prints the signature with its own printer: it gets symbols of the positional names, and the
    # expressions (left as built: xreplace would re-evaluate them) print theirs through the printer
    positional = _map_leaves(args, lambda symbol: sympy.Symbol(names[symbol]) if symbol in names else symbol)
    function = sympy.lambdify(positional, expr, modules="numpy", printer=_positional_printer(names),
                              cse=_common_subexpressions if shared else False)
    source = _tidy(inspect.getsource(function))
    validate_source(source)
    return source


def _positional_printer(names: Mapping[object, str]) -> object:
    """lambdify's numpy printer (its settings as lambdify makes them), printing the given symbols by position."""
    from sympy.printing.numpy import NumPyPrinter

    class PositionalPrinter(NumPyPrinter):
        def _print_Symbol(self, expr: object) -> str:
            return names.get(expr) or super()._print_Symbol(expr)

    return PositionalPrinter({"fully_qualified_modules": False, "inline": True, "allow_unknown_functions": True,
                              "user_functions": {}})


# --------------------------------------------------------------------------------------------- the code


CODE_FUNCTIONS = ("dynamics", "constraints", "jacobian", "constraint_rate", "energy", "potential")
SPLIT_FUNCTIONS = ("linear", "nonlinear")  # present together, with NumericCode.linear (see LinearPart)
REPEATED_PREFIX = "repeated_"  # the sources of NumericCode.repeated's templates: repeated_0, repeated_1, ...
# Measured on the n-chain's bias (in process, a loaded machine): the rods' template took 8 us over its gathered
# arrays whatever their length, where generated Python arithmetic costs about 0.2 us per bias (19-26 us for the
# 100-chain's): below about 30 members a group stays in the generated code.
REPEATED_MIN_ENTRIES = 32
MAX_REPEATED_GROUPS = 64  # bounds the sources a cached entry may hold
# Measured on the n-chain (one dynamics output per call, in process): with 78 affine entries (10-chain) the split
# took 13.0 against 11.9 us, with 158 (20-chain) 18.5 against 22.2, with 318 (40-chain) 27 against 40 and with
# 798 (100-chain) 58 against 107 us: the break-even is near 100 entries.
LINEAR_SPLIT_MIN_ENTRIES = 120
FEW_ENTRIES = 8  # generated entries beside the split's up to which the evaluation sets them one by one


@dataclass(frozen=True)
class LinearPart:
    """The entries of the dynamics output that are affine in the state y = (q, qd) with coefficients of mu and p.

    They are computed per step as one sparse product, sum_k coefficient_k * y[columns[k]] into entry rows[k],
    plus a constant, instead of by generated Python arithmetic: for Cartesian systems that is M (constant), J
    (linear in q for distance constraints) and b + Q (gravity, mu and drag terms), all but the bias c.
    Generated: "linear" (mu, p) -> the coefficients, then one constant per entry; "nonlinear" (t, z, mu, p)
    -> the other entries of the output, in order, where z = y[state] is the part of the state they read.
    """

    positions: tuple[int, ...]  # indices into the dynamics output, increasing
    rows: tuple[int, ...]  # for each coefficient: its entry, an index into positions
    columns: tuple[int, ...]  # for each coefficient: its index in y = (q, qd)
    state: tuple[int, ...] = ()  # the indices in y of the state the other entries read (the chain's bias: dot(q) only)
    # the indices in p of the parameters they read (None: all); unpacking the 100-chain's 201 unread ones cost more
    # than its one remaining generated entry
    parameters: tuple[int, ...] | None = None

    def others(self, outputs: int) -> list[int]:
        """The indices of the dynamics output's other entries (the generated ones), increasing."""
        return sorted(set(range(outputs)) - set(self.positions))

    def to_json(self) -> dict[str, list[int]]:
        """Plain JSON data."""
        return {"positions": list(self.positions), "rows": list(self.rows), "columns": list(self.columns), "state": list(self.state),
                **({} if self.parameters is None else {"parameters": list(self.parameters)})}

    @classmethod
    def from_json(cls, data: Mapping[str, Any], outputs: int, states: int, parameter_count: int) -> LinearPart:
        """The inverse of to_json; ValueError on an index out of range (a stored entry is never trusted)."""
        positions = tuple(int(i) for i in data["positions"])
        rows, columns = tuple(int(i) for i in data["rows"]), tuple(int(i) for i in data["columns"])
        state = tuple(int(i) for i in data["state"])
        parameters = None if data.get("parameters") is None else tuple(int(i) for i in data["parameters"])
        if len(rows) != len(columns) or any(not 0 <= i < outputs for i in positions) or list(positions) != sorted(set(positions)) \
                or any(not 0 <= r < len(positions) for r in rows) or any(not 0 <= c < states for c in (*columns, *state)) \
                or any(not 0 <= k < parameter_count for k in parameters or ()):
            raise ValueError("linear part out of range")
        return cls(positions, rows, columns, state, parameters)


@dataclass(frozen=True)
class RepeatedGroup:
    """Entries of the dynamics output that are one expression (a template) of different state entries and parameters.

    A long chain's biases are the same formula for every rod: generated as one function of arrays, template(t, L, mu)
    with L[j] the j-th leaf of every member, gathered from w = (q, qd, p), they cost a handful of numpy operations per
    call instead of Python arithmetic per entry. Its source is NumericCode.sources[REPEATED_PREFIX + index].
    """

    positions: tuple[int, ...]  # indices into the dynamics output, one per member (in the order of the members)
    leaves: tuple[tuple[int, ...], ...]  # for each leaf of the template: each member's index into w = (q, qd, p)

    def to_json(self) -> dict[str, list]:
        """Plain JSON data."""
        return {"positions": list(self.positions), "leaves": [list(leaf) for leaf in self.leaves]}

    @classmethod
    def from_json(cls, data: Mapping[str, Any], outputs: int, arguments: int) -> RepeatedGroup:
        """The inverse of to_json; ValueError on an index out of range or leaves of another length than the members."""
        positions = tuple(int(i) for i in data["positions"])
        leaves = tuple(tuple(int(i) for i in leaf) for leaf in data["leaves"])
        if not positions or len(set(positions)) != len(positions) or any(not 0 <= i < outputs for i in positions) \
                or any(len(leaf) != len(positions) or any(not 0 <= i < arguments for i in leaf) for leaf in leaves):
            raise ValueError("repeated group out of range")
        return cls(positions, leaves)


def repeated_groups(entries: Sequence[Any], leaves: Sequence[Any], minimum: int = REPEATED_MIN_ENTRIES) -> list[tuple[Any, list[int], list[list[int]]]]:
    """Groups of `entries` that are one template in placeholder symbols: (template, member indices, leaf index lists).

    Each entry's symbols among `leaves` are numbered in a traversal whose order does not depend on their names
    (commutative arguments sorted by a digest of their shape), then replaced by placeholders L0, L1, ...; entries
    with the same resulting expression form a group when there are at least `minimum` of them. Substituting a
    member's own leaves back gives the entry itself, so a group is exact by construction. Linear in the size of
    the entries (one traversal and one xreplace each).
    """
    import hashlib

    import sympy

    index = {symbol: k for k, symbol in enumerate(leaves)}
    digests: dict[Any, bytes] = {}

    def digest(expr: Any) -> bytes:
        known = digests.get(expr)
        if known is not None:
            return known
        if expr in index:
            text = b"leaf"
        elif not expr.args:
            text = b"atom:" + str(expr).encode()
        else:
            children = [digest(arg) for arg in expr.args]
            if expr.is_Add or expr.is_Mul:
                children.sort()
            text = type(expr).__name__.encode() + b"(" + b",".join(children) + b")"
        digests[expr] = result = hashlib.blake2b(text, digest_size=12).digest()
        return result

    placeholders = sympy.symbols(f"L0:{max(len(leaves), 1)}", real=True)
    found: dict[Any, tuple[list[int], list[list[int]]]] = {}
    for position, entry in enumerate(entries):
        entry = sympy.Integer(entry) if isinstance(entry, int) else entry  # a plain 0 among the derived entries
        order: list[Any] = []
        seen: set[Any] = set()
        stack = [entry]
        try:
            while stack:  # preorder, children in digest order (ties keep sympy's order)
                expr = stack.pop()
                if expr in index:
                    if expr not in seen:
                        seen.add(expr)
                        order.append(expr)
                    continue
                children = list(expr.args)
                if expr.is_Add or expr.is_Mul:
                    children.sort(key=digest)
                stack.extend(reversed(children))
        except RecursionError:  # digest recurses: an entry nested deeper than Python allows stays generated code
            continue
        if not order:
            continue
        template = entry.xreplace({symbol: placeholders[k] for k, symbol in enumerate(order)})
        members, columns = found.setdefault(template, ([], [[] for _ in order]))
        members.append(position)
        for column, symbol in zip(columns, order):
            column.append(index[symbol])
    groups = [(template, members, columns) for template, (members, columns) in found.items() if len(members) >= minimum]
    groups.sort(key=lambda group: group[1][0])
    return groups[:MAX_REPEATED_GROUPS]


@dataclass(frozen=True)
class NumericCode:
    """The generated functions of a system as source text, with the layout of `dynamics`' output."""

    info: SystemInfo
    sources: Mapping[str, str]  # CODE_FUNCTIONS (+ "initial" when the initial values are numbers of the parameters)
    nonzero: tuple[int, ...]  # flat (n + m)^2 positions of the generated entries of M, then of J (row by row)
    conservative: bool
    linear: LinearPart | None = None  # with sources "linear" and "nonlinear": the faster form of one state's dynamics
    repeated: tuple[RepeatedGroup, ...] = ()  # with linear: entries computed by templates (sources repeated_0, ...)

    def read_as(self, source: str) -> NumericCode:
        """The same code for the same text read under another name (messages and positions name `source`)."""
        import dataclasses

        positions = {key: SourcePosition(source, pos.line, pos.column) for key, pos in self.info.positions.items()}
        return dataclasses.replace(self, info=dataclasses.replace(self.info, source=source, positions=positions))

    def to_json(self) -> str:
        """The JSON text the cache stores."""
        return json.dumps({"info": self.info.to_json(), "sources": dict(self.sources), "nonzero": list(self.nonzero),
                           "conservative": self.conservative, "linear": None if self.linear is None else self.linear.to_json(),
                           "repeated": [group.to_json() for group in self.repeated]},
                          sort_keys=True)

    @classmethod
    def checked(cls, text: str) -> NumericCode:
        """from_json, with every source validated (parsed, never executed): UnsafeSource if one is not ours."""
        code = cls.from_json(text)
        for source in code.sources.values():
            validate_source(source)
        return code

    @classmethod
    def from_json(cls, text: str) -> NumericCode:
        """Parse (not execute) a stored NumericCode; ValueError/KeyError/TypeError on anything malformed."""
        data = json.loads(text)
        sources = {str(key): str(value) for key, value in data["sources"].items()}
        stored_groups = data.get("repeated", [])
        if type(stored_groups) is not list or len(stored_groups) > MAX_REPEATED_GROUPS:
            raise ValueError("unexpected repeated groups")
        templates = tuple(f"{REPEATED_PREFIX}{k}" for k in range(len(stored_groups)))
        if any(name not in sources for name in (*CODE_FUNCTIONS, *templates)) \
                or any(key not in (*CODE_FUNCTIONS, *SPLIT_FUNCTIONS, "initial", *templates) for key in sources):
            raise ValueError("unexpected set of functions")
        nonzero = tuple(int(index) for index in data["nonzero"])
        info = SystemInfo.from_json(data["info"])
        n, size = len(info.coordinate_names), len(info.coordinate_names) + len(info.constraint_texts)
        if any(not 0 <= index < size * size or index % size >= n for index in nonzero):
            raise ValueError("matrix entries outside M and J")
        split = data["linear"]
        if (split is None) != all(name not in sources for name in SPLIT_FUNCTIONS) or (split is not None and not all(name in sources for name in SPLIT_FUNCTIONS)):
            raise ValueError("the linear part and its functions go together")
        linear = None if split is None else LinearPart.from_json(split, len(nonzero) + size, 2 * n, len(info.parameters))
        outputs, arguments = len(nonzero) + size, 2 * n + len(info.parameters)
        repeated = tuple(RepeatedGroup.from_json(group, outputs, arguments) for group in stored_groups)
        if repeated:
            taken = [i for group in repeated for i in group.positions]
            if linear is None or len(set(taken)) != len(taken) or set(taken) & set(linear.positions):
                raise ValueError("repeated groups must be disjoint and beside a linear part")
        return cls(info, sources, nonzero, bool(data["conservative"]), linear, repeated)


def generate_code(system: System, derivation: Derivation | None = None) -> NumericCode:
    """Generate the source of the numeric functions from the derivation's mass-matrix form (mu symbolic)."""
    import sympy

    from holocon.symbolic.derive import augmented_matrix, derive, energy_function

    if derivation is None:
        derivation = derive(system, explicit=False)
    if derivation.mu_value is not None:
        raise ValueError("the numeric model needs a derivation with mu symbolic")
    t, mu = system.time, system.mu
    q, qd = list(system.coordinates), list(system.velocities)
    p = [parameter.symbol for parameter in system.parameters]
    n, m = len(q), len(system.constraints)

    augmented = augmented_matrix(derivation.mass_matrix, derivation.constraint_jacobian)
    # M's and J's nonzero entries, row by row (M first): the -J^T block is J's mirror and is not generated,
    # which made the 100-chain's output 1296 -> 898 numbers per call (each costs ~30 ns to read into numpy)
    nonzero = [(i, j) for i in range(n + m) for j in range(n) if augmented[i, j] != 0]
    right_side = [*derivation.forcing, *(-compact_bias(f, c, system) for f, c in zip(system.constraints, derivation.constraint_bias))]
    # flat lists, not Matrix (which lambdify returns as numpy.array([[f1], [f2], ...]) built on every call)
    constraints = list(system.constraints) if m else [sympy.Integer(0)]
    # J's nonzero entries in the order of the dynamics output (a chain's dense J is 99 % zeros)
    jacobian = [augmented[i, j] for i, j in nonzero if i >= n]
    rate = [f.diff(t) for f in constraints]

    lagrangian0 = system.lagrangian0
    energy = energy_function(lagrangian0, qd)
    potential = -lagrangian0.xreplace({v: 0 for v in qd})
    conservative = (
        not lagrangian0.has(t)
        and not any(f.has(t) for f in system.constraints)
        and all(force == 0 for force in system.forces)
    )
    outputs = [*(augmented[i, j] for i, j in nonzero), *right_side]
    sources = {
        "dynamics": generate_source([t, q, qd, mu, p], outputs),
        "constraints": generate_source([t, q, p], constraints),
        "jacobian": generate_source([t, q, p], jacobian),
        "constraint_rate": generate_source([t, q, p], rate),
        "energy": generate_source([t, q, qd, p], energy),
        "potential": generate_source([t, q, p], potential),
    }
    from holocon.io.expr import as_expr

    initial = [as_expr(value) for value in system.initial.values()]
    if all(value.free_symbols <= set(p) for value in initial):
        # the file's initial values as numbers of the parameters, so that a cached solve with --set needs no sympy
        sources["initial"] = generate_source([p], [*initial, 0])
    state_symbols = [*q, *qd]
    linear, coefficients = affine_part(outputs, t, state_symbols)
    if len(linear.positions) >= LINEAR_SPLIT_MIN_ENTRIES:
        import dataclasses

        others = linear.others(len(outputs))
        found = repeated_groups([outputs[i] for i in others], [*state_symbols, *p])
        repeated = tuple(RepeatedGroup(tuple(others[k] for k in members), tuple(map(tuple, columns))) for _, members, columns in found)
        for k, (template, _, columns) in enumerate(found):
            placeholders = sympy.symbols(f"L0:{len(columns)}", real=True)
            sources[f"{REPEATED_PREFIX}{k}"] = generate_source([t, list(placeholders), mu], template)
        grouped = {i for group in repeated for i in group.positions}
        rest = [outputs[i] for i in others if i not in grouped]
        read = set().union(*(getattr(expr, "free_symbols", set()) for expr in rest))
        state = tuple(k for k, symbol in enumerate(state_symbols) if symbol in read)
        parameters = tuple(k for k, symbol in enumerate(p) if symbol in read)
        linear = dataclasses.replace(linear, state=state, parameters=parameters)
        # the trailing 0 keeps lambdify's list a list when it has one entry or none
        sources["linear"] = generate_source([mu, p], [*coefficients, 0], shared=False)
        sources["nonlinear"] = generate_source([t, [state_symbols[k] for k in state], mu, [p[k] for k in parameters]], [*rest, 0])
    else:
        linear, repeated = None, ()
    return NumericCode(system_info(system), sources, tuple(i * (n + m) + j for i, j in nonzero), conservative, linear, repeated)


def affine_part(outputs: Sequence[Any], time: Any, state: Sequence[Any]) -> tuple[LinearPart, list]:
    """The outputs affine in `state` with coefficients free of the state and of time, and those coefficients
    (then each entry's constant), read off each sum's terms; an entry whose terms are not of that shape is left out."""
    import sympy

    from holocon.io.expr import as_expr

    index = {symbol: k for k, symbol in enumerate(state)}
    positions: list[int] = []
    rows: list[int] = []
    columns: list[int] = []
    coefficients: list[sympy.Expr] = []
    constants: list[sympy.Expr] = []
    for position, expr in enumerate(outputs):
        expr = as_expr(expr)
        free = expr.free_symbols
        if time in free:
            continue
        present = [symbol for symbol in free if symbol in index]
        terms: dict[int, sympy.Expr] = {}
        constant = sympy.Integer(0)
        for term in sympy.Add.make_args(expr):
            coefficient, variable = term.as_independent(*present, as_Add=False) if present else (term, sympy.Integer(1))
            if variable == 1:
                constant += coefficient
            elif variable in index:
                terms[index[variable]] = terms.get(index[variable], sympy.Integer(0)) + coefficient
            else:
                break
        else:
            entry = len(positions)
            positions.append(position)
            for column in sorted(terms):
                rows.append(entry)
                columns.append(column)
                coefficients.append(terms[column])
            constants.append(constant)
    return LinearPart(tuple(positions), tuple(rows), tuple(columns)), [*coefficients, *constants]


def compact_bias(constraint: object, bias: object, system: System) -> object:
    """The bias c_k of J qdd + c = d^2 f_k/dt^2 in its shorter form: the derivation's expanded one or f_k's own grouping.

    For the chain's rods the grouped 2*(dot(x2) - dot(x1))**2 + ... has half the float operations of the
    expanded polynomial (a sixth of the 100-chain's dynamics code).
    """
    from holocon.symbolic.calculus import operation_count, second_derivative_at_rest

    grouped = second_derivative_at_rest(constraint, system.time, system.coordinates, system.velocities)
    return grouped if grouped is not None and operation_count(grouped) < operation_count(bias) else bias


# -------------------------------------------------------------------------------------- linear algebra


@dataclass(frozen=True)
class _Structure:
    """Where M's and J's entries sit in the dynamics output, J's mirror -J^T, and the pattern of S = J M^-1 J^T."""

    count: int  # generated matrix entries: M's, then J's
    j_start: int  # J's entries are values[j_start:count]
    j_rows: np.ndarray
    j_cols: np.ndarray
    mirror: np.ndarray  # flat (n + m)^2 position of -J_kj (row j, column n + k) for each J entry
    diagonal: np.ndarray | None  # output index of M_ii, i = 0..n-1, when M is diagonal (None otherwise)
    pair_left: np.ndarray  # for each product J_ki J_li (k >= l): positions in the J entry list
    pair_right: np.ndarray
    pair_slot: np.ndarray  # where the product lands in the flat m x m matrix
    pair_mirror: np.ndarray  # the transposed flat m x m slot (dense Schur layout)
    bandwidth: int


def _structure(nonzero: np.ndarray, n: int, m: int) -> _Structure:
    """The index arrays of the generated entries; the Schur complement's too when M is diagonal with no zero on it."""
    size = n + m
    rows, cols = np.divmod(nonzero, size)
    in_m = rows < n
    j_start = int(np.count_nonzero(in_m))
    if np.any(in_m[j_start:]) or np.any(cols >= n):
        raise ValueError("the generated entries must be M's, then J's")
    j_rows, j_cols = rows[j_start:] - n, cols[j_start:]
    mirror = j_cols * size + n + j_rows
    diagonal = None
    if not np.any(rows[:j_start] != cols[:j_start]) and j_start == n:
        diagonal = np.empty(n, dtype=np.intp)
        diagonal[rows[:j_start]] = np.arange(n)
    left, right = [], []
    for i in range(n):
        entries = np.flatnonzero(j_cols == i)
        for a in entries:
            for b in entries:
                if j_rows[a] >= j_rows[b]:
                    left.append(a)
                    right.append(b)
    left_a, right_a = np.array(left, dtype=np.intp), np.array(right, dtype=np.intp)
    k, l = j_rows[left_a], j_rows[right_a]
    bandwidth = int((k - l).max(initial=0))
    return _Structure(len(nonzero), j_start, j_rows, j_cols, mirror, diagonal, left_a, right_a, k * m + l, l * m + k, bandwidth)


def choose_layout(nonzero: np.ndarray, n: int, m: int, layout: str = "auto") -> str:
    """The linear-algebra layout for these sizes and this sparsity (see the module docstring)."""
    structure = _structure(nonzero, n, m) if m else None
    diagonal = structure is not None and structure.diagonal is not None
    if layout != "auto":
        if layout in ("schur", "banded") and not diagonal:
            raise ValueError(f"the {layout} layout needs a diagonal mass matrix")
        return layout
    if not diagonal or n + m < SCHUR_MIN_UNKNOWNS:
        return "dense"
    if m >= BANDED_MIN_CONSTRAINTS and structure.bandwidth <= m // 4:
        return "banded"
    return "schur"


class _Solver:
    """Solves [M -J^T; J 0] [qdd; Lambda] = [b + Q; -c] from the dynamics output in the chosen layout."""

    def __init__(self, nonzero: np.ndarray, n: int, m: int, layout: str) -> None:
        self.n, self.m, self.layout = n, m, layout
        self.nonzero = nonzero
        s = self.structure = _structure(nonzero, n, m)
        self.count, self.j_start = s.count, s.j_start
        if s.diagonal is not None:
            # one gather per step for everything taken from the output by index: M_ii at J's columns, then the
            # right factor of each product in S and of each term of J M^-1 (b + Q) (measured: each numpy call costs
            # ~2 us here whatever its size, which dominates the 10-chain's solve)
            j_count = len(s.j_rows)
            self.gather = np.concatenate([s.diagonal[s.j_cols], s.j_start + s.pair_right, s.count + s.j_cols])
            self.j_count = j_count
            # the left factors (entries of J M^-1) of those products: one multiplication and one bincount give S's
            # entries and J M^-1 (b + Q) together, each sum over the same terms in the same order as two would
            self.left = np.concatenate([s.pair_left, np.arange(j_count, dtype=np.intp)])
            self.space = m * m  # the slots of S's entries before J M^-1 (b + Q)'s; the band layout's are fewer
            # M's diagonal is the first n outputs when generated row by row: a slice (a view), not a gather
            self.diagonal_slice = bool(np.array_equal(s.diagonal, np.arange(n)))
            # the products off S's diagonal, and their mirrored slots (dense Schur layout), once instead of per step
            self.off_diagonal = np.flatnonzero(s.pair_slot != s.pair_mirror)
            self.mirror_slot = s.pair_mirror[self.off_diagonal]
        if layout == "banded":
            from scipy.linalg import lapack

            s_rows, s_cols = np.divmod(s.pair_slot, m)
            if s.bandwidth <= 1:
                # tridiagonal S: LAPACK dptsv on its diagonal (slots 0..m-1) and subdiagonal (m..2m-2), a
                # third of dpbsv's time per call at m = 100 (3.7 against 11 us, measured)
                self.band_slot = (s_rows - s_cols) * m + s_cols
                self.space = 2 * m
                self.ptsv = lapack.dptsv
            else:
                # lower band storage ab[k - l, l] = S[k, l], laid out column-major so that LAPACK gets it without a copy
                self.band_slot = s_cols * (s.bandwidth + 1) + (s_rows - s_cols)
                self.space = (s.bandwidth + 1) * m
                self.pbsv = lapack.dpbsv
        if s.diagonal is not None:
            self.slot = np.concatenate([self.band_slot if layout == "banded" else s.pair_slot, self.space + s.j_rows])

    def jacobian_times(self, values: np.ndarray, vector: np.ndarray) -> np.ndarray:
        """J @ vector, from J's entries in a dynamics output."""
        s = self.structure
        return np.bincount(s.j_rows, values[self.j_start : self.count] * vector[s.j_cols], minlength=self.m)

    def solve(self, values: np.ndarray, out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """qdd and Lambda from one dynamics output (a float array); qdd written into `out` when given (and returned)."""
        n, m, count = self.n, self.m, self.count
        s = self.structure
        if self.layout == "dense":
            size = n + m
            matrix = np.zeros(size * size)
            matrix[self.nonzero] = values[:count]
            matrix[s.mirror] = -values[self.j_start : count]
            solution = np.linalg.solve(matrix.reshape(size, size), values[count:])
            if out is not None:
                out[...] = solution[:n]
                return out, solution[n:]
            return solution[:n], solution[n:]
        j = values[self.j_start : count]
        forcing = values[count : count + n]
        bias = values[count + n :]
        gathered = values[self.gather]
        first, space = self.j_count, self.space
        scaled = j / gathered[:first]  # the entries of J M^-1
        products = scaled[self.left] * gathered[first:]
        sums = np.bincount(self.slot, products, minlength=space + m)
        right = bias - sums[space:]
        if self.layout == "banded":
            if s.bandwidth <= 1:
                # positional overwrite flags (d, e, b): 2.2 against 3.2 us with keywords at m = 40, measured
                _, _, multipliers, info = self.ptsv(sums[:m], sums[m : 2 * m - 1], right, 1, 1, 1)
            else:
                band = sums[:space].reshape(m, s.bandwidth + 1).T
                _, multipliers, info = self.pbsv(band, right, lower=1, overwrite_ab=1, overwrite_b=1)
            if info != 0:
                raise np.linalg.LinAlgError("the Schur complement is not positive definite")
        else:
            schur = sums[:space]
            schur += np.bincount(self.mirror_slot, products[self.off_diagonal], minlength=space)
            multipliers = np.linalg.solve(schur.reshape(m, m), right)
        mass = values[:n] if self.diagonal_slice else values[s.diagonal]
        qdd = np.divide(forcing + np.bincount(s.j_cols, j * multipliers[s.j_rows], minlength=n), mass, out=out)
        return qdd, multipliers


# ------------------------------------------------------------------------------------------------ model


@dataclass(frozen=True)
class NumericModel:
    """numpy functions of one system, generated by lambdify with common subexpressions shared."""

    system: System | SystemInfo
    n: int  # coordinates
    m: int  # constraints
    dynamics: Callable[..., list]  # (t, q, qd, mu, p) -> the nonzero entries of M, then of J, then b + Q and -c
    nonzero: np.ndarray  # the flat positions of those M and J entries in [M -J^T; J 0], (n + m) x (n + m)
    constraints: Callable[..., Vector]  # (t, q, p) -> f
    jacobian: Callable[..., Vector]  # (t, q, p) -> J = df/dq: its nonzero entries, in the order of dynamics' J entries
    constraint_rate: Callable[..., Vector]  # (t, q, p) -> df/dt, so that the velocity constraint is J qd + df/dt
    energy: Callable[..., float]  # (t, q, qd, p) -> h = qd . dL0/dqd - L0
    potential: Callable[..., float]  # (t, q, p) -> -L0 at qd = 0 (V for natural Lagrangians)
    conservative: bool  # h is conserved at mu = 0: no explicit t in L0 or constraints, no forces
    code: NumericCode | None = None  # the source of the functions above (what the cache stores)
    layout: str = "auto"  # how accelerations() solves the linear system: one of LAYOUTS
    initial: Callable[..., list] | None = None  # (p) -> the file's initial values, in info.initial_keys order
    linear: Callable[..., list] | None = None  # (mu, p) -> code.linear's coefficients, then its constants
    nonlinear: Callable[..., list] | None = None  # (t, q, qd, mu, p) -> the other entries of the dynamics output
    repeated: tuple[Callable, ...] = ()  # code.repeated's templates: (t, L, mu) -> one group's entries
    _solver: Any = field(default=None, repr=False, compare=False)
    _floats: Any = field(default=None, repr=False, compare=False)  # {"dynamics" | "constraints": _Floats}

    def __post_init__(self) -> None:
        nonzero = np.asarray(self.nonzero, dtype=np.intp)
        object.__setattr__(self, "nonzero", nonzero)
        layout = choose_layout(nonzero, self.n, self.m, self.layout)
        object.__setattr__(self, "layout", layout)
        object.__setattr__(self, "_solver", _Solver(nonzero, self.n, self.m, layout))
        sizes = {"dynamics": len(nonzero) + self.n + self.m, "constraints": max(self.m, 1)}
        object.__setattr__(self, "_floats", {name: _Floats(size) for name, size in sizes.items()})

    @property
    def info(self) -> SystemInfo:
        """The plain-data summary of the system."""
        return self.code.info if self.code is not None else system_info(self.system)

    @property
    def mirror(self) -> np.ndarray:
        """The flat positions of -J^T's entries in [M -J^T; J 0], one per J entry (dynamics' last len(mirror) matrix entries)."""
        return self._solver.structure.mirror

    @property
    def pattern(self) -> np.ndarray:
        """The flat positions of every nonzero entry of [M -J^T; J 0]: the generated ones and J's mirror."""
        return np.concatenate([self.nonzero, self.mirror])

    def accelerations(self, t: float, q: Vector, qd: Vector, mu: float, p: Vector) -> tuple[Vector, Vector]:
        """qdd and the scaled multipliers Lambda_k = lambda_k exp(-mu t) at one state (numpy linear solve)."""
        # Only the nonzero entries are generated and scattered into place: building M, J (mostly zeros for
        # a chain) as nested lists and joining them was two thirds of the time per step of an 8-chain.
        return self._solver.solve(self.dynamics_values(t, plain(q), plain(qd), mu, plain(p)))

    def dynamics_values(self, t: float, q: list, qd: list, mu: float, p: list) -> np.ndarray:
        """The dynamics output at one state (q, qd, p as lists of Python floats) as a float array."""
        return self._floats["dynamics"](self.dynamics(t, q, qd, mu, p))

    def evaluator(self, mu: float, p: list) -> Callable[[float, np.ndarray], np.ndarray]:
        """values(t, y): the dynamics output at one state y = (q, qd) for this mu and p, the same numbers as
        dynamics_values; with code.linear, its affine entries come from one sparse product per call."""
        n, dynamics, floats = self.n, self.dynamics, self._floats["dynamics"]
        split = self.code.linear if self.code is not None and self.nonlinear is not None else None
        if split is None:
            return lambda t, y: floats(dynamics(t, y[:n].tolist(), y[n:].tolist(), mu, p))
        values = np.asarray(self.linear(mu, p)[:-1], dtype=float)
        linear_positions = np.array(split.positions, dtype=np.intp)
        count, size, read = len(linear_positions), floats.size, np.array(split.state, dtype=np.intp)
        groups = self.code.repeated
        grouped = {i for group in groups for i in group.positions}
        others = [i for i in split.others(size) if i not in grouped]
        other_positions = np.array(others, dtype=np.intp)
        nonlinear, other = self.nonlinear, _Floats(len(others) + 1)
        read_parameters = list(p) if split.parameters is None else [p[k] for k in split.parameters]
        # Each entry is (its terms' sum, which bincount adds in order from 0) + its constant, added after the
        # bincount: the same two roundings as with the constant as a last term, without gathering a 1 for every
        # entry (the 100-chain's 798 constants were a third of the gather and the products). Entries without
        # terms are 0 + constant either way.
        terms = len(split.rows)
        coefficients, constants = values[:terms], values[terms:]
        rows = np.array(split.rows, dtype=np.intp)
        width = 2 * n
        template_leaves = [i for group in groups for leaf in group.leaves for i in leaf]
        gather = np.array([*split.columns, *template_leaves], dtype=np.intp)
        # w = (q, qd, p) only when a template reads a parameter; else the gather reads y itself (no concatenation)
        tail = np.array(p, dtype=float) if any(i >= width for i in template_leaves) else None
        plan, start = [], terms
        for function, group in zip(self.repeated, groups):
            stop = start + len(group.leaves) * len(group.positions)
            plan.append((function, _index_or_slice(group.positions), start, stop, len(group.leaves)))
            start = stop
        target = _index_or_slice(split.positions)
        # a few generated entries are set one by one from Python floats: a fancy assignment from a packed array
        # costs several numpy calls for the 100-chain's single remaining entry
        one_by_one = len(others) <= FEW_ENTRIES

        def evaluate(t: float, y: np.ndarray) -> np.ndarray:
            output = np.empty(size)
            if one_by_one:
                if others:
                    for i, value in zip(others, nonlinear(t, y[read].tolist(), mu, read_parameters)):
                        output[i] = value
            else:
                output[other_positions] = other(nonlinear(t, y[read].tolist(), mu, read_parameters))[:-1]
            leaves = (y if tail is None else np.concatenate((y, tail)))[gather]
            sums = np.bincount(rows, coefficients * leaves[:terms], minlength=count)
            if type(target) is slice:
                np.add(sums, constants, out=output[target])
            else:
                output[target] = sums + constants
            for function, positions, begin, end, members in plan:
                output[positions] = function(t, leaves[begin:end].reshape(members, -1), mu)
            return output

        return evaluate

    def residuals(self, t: float, q: Vector, qd: Vector, p: Vector) -> tuple[Vector, Vector]:
        """Position and velocity constraint residuals f(q, t) and J qd + df/dt."""
        if not self.m:
            return np.zeros(0), np.zeros(0)
        return self.constraint_values(t, q, p), self.jacobian_matrix(t, q, p) @ qd + self.rate_values(t, q, p)

    def jacobian_matrix(self, t: float, q: Vector, p: Vector) -> np.ndarray:
        """J as an m x n array."""
        s = self._solver.structure
        matrix = np.zeros((self.m, self.n))
        matrix[s.j_rows, s.j_cols] = _real_or_nan(self.jacobian, _as_floats, t, q, p, len(s.j_rows))
        return matrix

    def constraint_values(self, t: float, q: Vector, p: Vector) -> Vector:
        """f as a vector."""
        return _real_or_nan(self.constraints, self._floats["constraints"], t, q, p, self.m).reshape(self.m)

    def rate_values(self, t: float, q: Vector, p: Vector) -> Vector:
        """df/dt as a vector."""
        return _real_or_nan(self.constraint_rate, self._floats["constraints"], t, q, p, self.m).reshape(self.m)

    def initial_values(self, p: Vector) -> dict[str, float] | None:
        """The file's initial values at parameters p, or None when they are not plain numbers of the parameters."""
        if self.initial is None:
            return None
        values = self.initial(p)
        return {key: float(value) for key, value in zip(self.info.initial_keys, values)}


def _real_or_nan(
    function: Callable, convert: Callable[[Sequence[float]], np.ndarray], t: float, q: Vector, p: Vector, size: int,
) -> np.ndarray:
    """convert(function(t, q, p)), with NaN for what Python's arithmetic cannot give a real number here: every entry
    after a division by zero or an overflow, an entry that is complex (a negative number to a fractional power). A
    batch of states evaluated by numpy is not finite there either, and every caller treats a non-finite value as no
    value. Entries are looked at only when the conversion refuses them, off the integrator's path."""
    try:
        values = function(t, plain(q), plain(p))
    except ArithmeticError:
        return np.full(size, np.nan)
    try:
        return convert(values)
    except TypeError:  # a complex entry
        return np.array([math.nan if isinstance(value, complex) else value for value in values], dtype=float)


def _as_floats(values: Sequence[float]) -> np.ndarray:
    """A generated function's list of numbers as a float array (TypeError for a complex entry)."""
    return np.asarray(values, dtype=float)


class _Floats:
    """A generated function's list of numbers as a new float array, filled by struct in one C loop: three times
    as fast as numpy.asarray on the list (10 against 29 us for the 100-chain's 898 numbers), the same values."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.pack_into = struct.Struct(f"{size}d").pack_into

    def __call__(self, values: Sequence[float]) -> np.ndarray:
        array = np.empty(self.size)
        try:
            self.pack_into(array, 0, *values)
        except (struct.error, TypeError):  # not numbers, or not as many (arrays of states): numpy's conversion
            return np.asarray(values, dtype=float).reshape(-1)
        return array


def _index_or_slice(positions: Sequence[int]) -> slice | np.ndarray:
    """Increasing consecutive positions as a slice (an assignment through a view), others as an index array."""
    first = positions[0] if len(positions) else 0
    if list(positions) == list(range(first, first + len(positions))):
        return slice(first, first + len(positions))
    return np.array(positions, dtype=np.intp)


def plain(vector: Vector) -> Vector | list:
    """A single state as a list of Python floats: the generated code then does float arithmetic, twice as fast
    as on numpy scalars (measured: 81 vs 149 us per dynamics call of the 100-chain), with identical results."""
    return vector.tolist() if isinstance(vector, np.ndarray) and vector.ndim == 1 else vector


def model_from_code(code: NumericCode, system: System | SystemInfo | None = None, layout: str = "auto") -> NumericModel:
    """Execute validated generated source into a NumericModel (numpy only; UnsafeSource if the text is not ours)."""
    functions = {name: function_from_source(code.sources[name], name) for name in CODE_FUNCTIONS}
    initial = function_from_source(code.sources["initial"], "initial") if "initial" in code.sources else None
    split = {name: function_from_source(code.sources[name], name) for name in SPLIT_FUNCTIONS if name in code.sources}
    repeated = tuple(function_from_source(code.sources[f"{REPEATED_PREFIX}{k}"], "repeated") for k in range(len(code.repeated)))
    info = code.info
    return NumericModel(
        system=info if system is None else system,
        n=len(info.coordinate_names),
        m=len(info.constraint_texts),
        nonzero=np.array(code.nonzero, dtype=np.intp),
        conservative=code.conservative,
        code=code,
        layout=layout,
        initial=initial,
        repeated=repeated,
        **split,
        **functions,
    )


def build_numeric_model(system: System, derivation: Derivation | None = None, layout: str = "auto") -> NumericModel:
    """Generate the numpy functions of a system once (lambdify with cse), from its derivation with mu symbolic."""
    return model_from_code(generate_code(system, derivation), system, layout)


def solver_layout_names() -> Sequence[str]:
    """The layouts accelerations() can use (for benchmarks and tests)."""
    return LAYOUTS


# ------------------------------------------------------------------------------- printed closed forms
#
# A cached closed form carries its expressions printed three ways (holocon's language, short numbers and
# LaTeX); the LaTeX goes into `holocon report`'s document. Text read back from the cache is checked like a
# user's input: LaTeX may hold only the characters and the commands sympy's latex printer writes for the
# expressions of a closed form (nothing that reads a file, defines a macro or changes catcodes: no \input,
# no \def, no ^^ notation, no # or %), with balanced braces; the other two only the characters of expressions.

LATEX_COMMANDS = frozenset({
    # structure, operators and constants
    "left", "right", "frac", "sqrt", "cdot", "times", "operatorname", "mathrm", "text", "infty", "pi", "Re", "Im",
    "tilde", "delta", "theta", "log", "ln", "exp",
    # functions sympy names by command
    "sin", "cos", "tan", "cot", "sec", "csc", "sinh", "cosh", "tanh", "coth", "arcsin", "arccos", "arctan", "arg",
    # Greek letters (either case) and sympy's other named symbols
    "alpha", "beta", "gamma", "epsilon", "varepsilon", "zeta", "eta", "vartheta", "iota", "kappa", "lambda",
    "mu", "nu", "xi", "omicron", "varpi", "rho", "varrho", "sigma", "varsigma", "tau", "upsilon", "phi", "varphi", "chi",
    "psi", "omega", "Alpha", "Beta", "Gamma", "Delta", "Epsilon", "Zeta", "Eta", "Theta", "Iota", "Kappa", "Lambda", "Mu",
    "Nu", "Xi", "Omicron", "Pi", "Rho", "Sigma", "Tau", "Upsilon", "Phi", "Chi", "Psi", "Omega",
    "aleph", "beth", "daleth", "ell", "eth", "gimel", "hbar", "hslash", "mho", "wp",
    # sympy's name modifiers (xdot, xbar, ...)
    "acute", "bar", "breve", "check", "ddddot", "dddot", "ddot", "dot", "grave", "hat", "mathring", "vec",
    "overline", "boldsymbol", "mathbf", "mathcal", "mathscr", "mathfrak", "langle", "rangle", "prime",
})
MAX_PRINTED_CHARS = 1024 * 1024
_LATEX_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 +-*/=().,;:!'|<>[]{}_^\\")
_TEXT_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 +-*/().,_^")
_LATEX_SPACING = frozenset(",;:! {}|")  # \, \; \: \! \  \{ \} \|


def check_printed_latex(latex: str) -> str:
    """`latex` if it is LaTeX of the kind sympy prints for an expression (see LATEX_COMMANDS); else UnsafeSource."""
    if type(latex) is not str or len(latex) > MAX_PRINTED_CHARS:
        raise UnsafeSource("printed LaTeX too long or not text")
    if not set(latex) <= _LATEX_CHARACTERS or "^^" in latex:
        raise UnsafeSource("unexpected characters in printed LaTeX")
    depth, index = 0, 0
    while index < len(latex):
        char = latex[index]
        if char == "\\":
            end = index + 1
            while end < len(latex) and latex[end].isalpha():
                end += 1
            command = latex[index + 1 : end]
            if command:
                if command not in LATEX_COMMANDS:
                    raise UnsafeSource(f"LaTeX command \\{command} is not one sympy prints")
                index = end
                continue
            if end >= len(latex) or latex[end] not in _LATEX_SPACING:
                raise UnsafeSource("unexpected LaTeX control symbol")
            index = end + 1
            continue
        if char == "{":
            depth += 1
        elif char == "}":
            depth -= 1
            if depth < 0:
                raise UnsafeSource("unbalanced braces in printed LaTeX")
        index += 1
    if depth:
        raise UnsafeSource("unbalanced braces in printed LaTeX")
    return latex


def check_printed_text(text: str) -> str:
    """`text` if it holds only the characters of a printed expression (names, numbers, operators); else UnsafeSource."""
    if type(text) is not str or len(text) > MAX_PRINTED_CHARS or not set(text) <= _TEXT_CHARACTERS:
        raise UnsafeSource("unexpected characters in a printed expression")
    return text


def check_closed_code(text: str) -> dict[str, Any]:
    """A cached closed form's JSON (holocon.numeric.integrate writes it), every field checked before any reaches an output.

    The evaluation source is validated as generated code, each expression's names and printed forms as above,
    the reason (shown when there is no closed form) as one line of plain text. UnsafeSource/ValueError otherwise.
    """
    data = json.loads(text)
    if type(data) is not dict:
        raise ValueError("not a closed form")
    reason = data.get("reason", "")
    if type(reason) is not str or len(reason) > MAX_PRINTED_CHARS or not reason.isprintable():
        raise UnsafeSource("unexpected characters in the reason")
    if data.get("expressions") is None:
        return data
    validate_source(data["source"])
    for name, entry in data["expressions"]:
        if type(name) is not str or not name.isidentifier() or not name.isascii():
            raise UnsafeSource("a closed form names something that is not a coordinate or multiplier")
        check_printed_text(entry["text"])
        check_printed_text(entry["short"])
        check_printed_latex(entry["latex"])
    return data
