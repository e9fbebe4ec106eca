"""Units of measure: a whitelist grammar for unit text, exact unit algebra, canonical text and LaTeX.

sympy.physics.units is the table of unit names, scale factors and dimensions: its entries are written out
here (_SI, checked against sympy by sympy_table() in the tests), so that nothing in this module imports
sympy unless a value's number needs the expression parser (2*pi).
Unit text is parsed here by a small recursive-descent grammar over a whitelist of names; it never reaches
sympify or eval. Scales are exact: a rational times a power of pi (deg = pi/180 rad, cm = 1/100 m).
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

from holocon.errors import ExpressionError

MAX_UNIT_LENGTH = 200  # characters of one unit text
MAX_UNIT_POWER = 12  # |numerator| and denominator of a power in unit text
MAX_UNIT_DEPTH = 10  # nested parentheses
BASE_DIMENSIONS = ("length", "mass", "time", "current", "temperature", "amount_of_substance", "luminous_intensity")
# Angles are dimensionless (sin takes radians); they stay in the text so that rad/s^2 prints as written.
ANGLES = frozenset({"rad", "sr"})
# A unit with one of these dimensions (angles dropped) and SI scale 1 prints as the name.
NAMED = (("N", (1, 1, -2)), ("J", (2, 1, -2)), ("W", (2, 1, -3)), ("Pa", (-1, 1, -2)))

Dimension = tuple[Fraction, ...]  # exponents over BASE_DIMENSIONS
_ZERO: Dimension = (Fraction(0),) * len(BASE_DIMENSIONS)

# holocon name -> sympy.physics.units attribute. Physical constants (c, G, planck) are deliberately absent.
_SYMPY_NAMES = {
    "m": "meter", "g": "gram", "s": "second", "min": "minute", "h": "hour", "day": "day", "N": "newton",
    "J": "joule", "W": "watt", "Pa": "pascal", "Hz": "hertz", "rad": "radian", "deg": "degree", "sr": "steradian",
    "A": "ampere", "V": "volt", "K": "kelvin", "mol": "mole", "cd": "candela", "C": "coulomb", "ohm": "ohm",
    "ft": "foot", "inch": "inch", "lb": "pound", "mi": "mile", "L": "liter", "bar": "bar", "atm": "atmosphere",
}  # fmt: skip
# The SI prefixes (symbols as in sympy.physics.units.prefixes; micro as 'u') and the units that take them.
_PREFIXES = {"G": "G", "M": "M", "k": "k", "c": "c", "m": "m", "u": "mu", "n": "n"}
_PREFIX_EXPONENTS = {"G": 9, "M": 6, "k": 3, "c": -2, "m": -3, "u": -6, "n": -9}  # sympy_table() checks them
_PREFIXED = ("m", "g", "s", "N", "J", "W", "Pa", "Hz", "A", "V", "mol", "C", "ohm", "L")
_NAME = re.compile(r"[A-Za-z]+")


@dataclass(frozen=True)
class _Entry:
    """One unit name: its exact SI scale (rational times pi**pi_power) and its dimension."""

    rational: Fraction
    pi_power: Fraction
    dimension: Dimension


@dataclass(frozen=True)
class Unit:
    """A unit: its factors (name, power) in the order written, its exact SI scale and its dimension."""

    factors: tuple[tuple[str, Fraction], ...] = ()
    rational: Fraction = Fraction(1)
    pi_power: Fraction = Fraction(0)
    dimension: Dimension = _ZERO

    @property
    def scale(self) -> float:
        """The SI scale as a float (cm -> 0.01, deg -> pi/180)."""
        return float(self.rational) * math.pi ** float(self.pi_power)

    @property
    def exact_scale(self) -> tuple[Fraction, Fraction]:
        """The SI scale exactly: (rational, power of pi)."""
        return self.rational, self.pi_power

    @property
    def dimensionless(self) -> bool:
        """No dimension (angles count as dimensionless)."""
        return self.dimension == _ZERO

    @property
    def text(self) -> str:
        """The canonical text (contract: docs/system-format.md, "Units")."""
        return _canonical(self)

    @property
    def expanded(self) -> str:
        """The canonical text without the N/J/W/Pa names (kg*m^2/s^2 rather than J)."""
        return _format(self.factors)

    def ordered(self) -> Unit:
        """The same unit with its factors in a fixed order (composite names, mass, length, angle, time, ...).

        For units holocon derives (a product of the units of a term): the text does not depend on the order
        in which an expression happens to be written, so kg*m^2/(rad*s) whether T is m*R**2*... or R**2*m*...
        """
        return Unit(tuple(sorted(self.factors, key=lambda factor: (_rank(factor[0]), factor[0]))), self.rational, self.pi_power, self.dimension)

    def same_scale(self, other: Unit) -> bool:
        """Equal SI scales, exactly."""
        return self.rational == other.rational and self.pi_power == other.pi_power

    def __mul__(self, other: Unit) -> Unit:
        if other == DIMENSIONLESS:  # numbers in a term: most products of a long energy are by 1/2, pi, ...
            return self
        if self == DIMENSIONLESS:
            return other
        return _product(self, other)

    def __truediv__(self, other: Unit) -> Unit:
        return self * other ** -1

    def __pow__(self, power: int | Fraction) -> Unit:
        if power == 1 or self == DIMENSIONLESS:
            return self
        return _power(self, Fraction(power))

    def __str__(self) -> str:
        return self.text


DIMENSIONLESS = Unit()


# Memoised: the terms of a long energy repeat the same few units (kg, m/s, ...) thousands of times, and
# exact Fraction arithmetic on 7 dimensions is the cost of the check.
@lru_cache(maxsize=4096)
def _product(one: Unit, other: Unit) -> Unit:
    """one * other, factors merged in the order of first appearance."""
    merged = dict(one.factors)
    for name, power in other.factors:
        merged[name] = merged.get(name, Fraction(0)) + power
    return Unit(
        tuple((name, power) for name, power in merged.items() if power != 0),
        one.rational * other.rational, one.pi_power + other.pi_power,
        tuple(a + b for a, b in zip(one.dimension, other.dimension)),
    )


@lru_cache(maxsize=4096)
def _power(unit: Unit, power: Fraction) -> Unit:
    """unit ** power."""
    if power == 0:
        return DIMENSIONLESS
    rational = unit.rational**power
    if not isinstance(rational, Fraction):  # a root with no rational value: kept as close as a float goes
        rational = Fraction(float(rational)).limit_denominator(10**15)
    return Unit(
        tuple((name, p * power) for name, p in unit.factors),
        rational, unit.pi_power * power, tuple(d * power for d in unit.dimension),
    )


def _power_text(power: Fraction) -> str:
    if power == 1:
        return ""
    if power.denominator == 1:
        return f"^{power.numerator}"
    return f"^({power.numerator}/{power.denominator})"


def _format(factors: tuple[tuple[str, Fraction], ...]) -> str:
    top = [name + _power_text(power) for name, power in factors if power > 0]
    bottom = [name + _power_text(-power) for name, power in factors if power < 0]
    numerator = "*".join(top) or "1"
    if not bottom:
        return numerator
    denominator = bottom[0] if len(bottom) == 1 else "(" + "*".join(bottom) + ")"
    return f"{numerator}/{denominator}"


def _canonical(unit: Unit) -> str:
    rest = tuple((name, power) for name, power in unit.factors if name not in ANGLES)
    if rest and unit.rational == 1 and unit.pi_power == 0:
        for name, (length, mass, time) in NAMED:
            wanted = (Fraction(length), Fraction(mass), Fraction(time)) + (Fraction(0),) * 4
            if unit.dimension == wanted:
                angles = tuple((n, p) for n, p in unit.factors if n in ANGLES)
                return _format(((name, Fraction(1)), *angles))
    return _format(unit.factors)


# The SI scale (numerator, denominator, power of pi) and dimension of each name of _SYMPY_NAMES, as
# sympy.physics.units gives them (sympy_table() reads them; tests/test_units.py checks that the two agree).
# Written out so that reading a unit costs no import of sympy.physics.units (0.3 s a process) and a value
# such as --set l=80cm converts without sympy, in the sympy-free world of a cached solve.
_SI: dict[str, tuple[int, int, int, tuple[int, ...]]] = {
    "m": (1, 1, 0, (1, 0, 0, 0, 0, 0, 0)),
    "g": (1, 1000, 0, (0, 1, 0, 0, 0, 0, 0)),
    "s": (1, 1, 0, (0, 0, 1, 0, 0, 0, 0)),
    "min": (60, 1, 0, (0, 0, 1, 0, 0, 0, 0)),
    "h": (3600, 1, 0, (0, 0, 1, 0, 0, 0, 0)),
    "day": (86400, 1, 0, (0, 0, 1, 0, 0, 0, 0)),
    "N": (1, 1, 0, (1, 1, -2, 0, 0, 0, 0)),
    "J": (1, 1, 0, (2, 1, -2, 0, 0, 0, 0)),
    "W": (1, 1, 0, (2, 1, -3, 0, 0, 0, 0)),
    "Pa": (1, 1, 0, (-1, 1, -2, 0, 0, 0, 0)),
    "Hz": (1, 1, 0, (0, 0, -1, 0, 0, 0, 0)),
    "rad": (1, 1, 0, (0, 0, 0, 0, 0, 0, 0)),
    "deg": (1, 180, 1, (0, 0, 0, 0, 0, 0, 0)),
    "sr": (1, 1, 0, (0, 0, 0, 0, 0, 0, 0)),
    "A": (1, 1, 0, (0, 0, 0, 1, 0, 0, 0)),
    "V": (1, 1, 0, (2, 1, -3, -1, 0, 0, 0)),
    "K": (1, 1, 0, (0, 0, 0, 0, 1, 0, 0)),
    "mol": (1, 1, 0, (0, 0, 0, 0, 0, 1, 0)),
    "cd": (1, 1, 0, (0, 0, 0, 0, 0, 0, 1)),
    "C": (1, 1, 0, (0, 0, 1, 1, 0, 0, 0)),
    "ohm": (1, 1, 0, (2, 1, -3, -2, 0, 0, 0)),
    "ft": (381, 1250, 0, (1, 0, 0, 0, 0, 0, 0)),
    "inch": (127, 5000, 0, (1, 0, 0, 0, 0, 0, 0)),
    "lb": (45359237, 100000000, 0, (0, 1, 0, 0, 0, 0, 0)),
    "mi": (201168, 125, 0, (1, 0, 0, 0, 0, 0, 0)),
    "L": (1, 1000, 0, (3, 0, 0, 0, 0, 0, 0)),
    "bar": (100000, 1, 0, (-1, 1, -2, 0, 0, 0, 0)),
    "atm": (101325, 1, 0, (-1, 1, -2, 0, 0, 0, 0)),
}  # fmt: skip


def _entries(base: dict[str, _Entry]) -> dict[str, _Entry]:
    """The whole table: the named units, their prefixed forms (km, mg, ms, kN, ...) and those sympy lacks (rpm)."""
    table = dict(base)
    for prefix, exponent in _PREFIX_EXPONENTS.items():
        factor = Fraction(10) ** exponent
        for name in _PREFIXED:
            unit = base[name]
            table.setdefault(prefix + name, _Entry(unit.rational * factor, unit.pi_power, unit.dimension))
    second = base["s"]
    table["rpm"] = _Entry(Fraction(2, 60), Fraction(1), tuple(-d for d in second.dimension))  # 2*pi rad per minute
    return table


@lru_cache(maxsize=1)
def _table() -> dict[str, _Entry]:
    """holocon's unit names -> exact SI scale and dimension."""
    base = {
        name: _Entry(Fraction(numerator, denominator), Fraction(pi_power), tuple(Fraction(d) for d in dimension))
        for name, (numerator, denominator, pi_power, dimension) in _SI.items()
    }
    return _entries(base)


def sympy_table() -> dict[str, _Entry]:
    """The same table read from sympy.physics.units (names, scale factors, dimensions): the source of _SI."""
    import sympy
    from sympy.physics import units
    from sympy.physics.units.prefixes import PREFIXES
    from sympy.physics.units.systems.si import SI, dimsys_SI

    bases = (units.meter, units.kilogram, units.second, units.ampere, units.kelvin, units.mole, units.candela)

    def entry(scale: sympy.Expr, dependencies: dict) -> _Entry:
        named = {str(dimension.name): power for dimension, power in dependencies.items()}
        named.pop("steradian", None)  # sympy gives sr a dimension of its own; SI counts it as 1, as rad
        dimension = tuple(Fraction(int(named.get(base, 0))) for base in BASE_DIMENSIONS)
        coherent = sympy.Integer(1)
        for base, power in zip(bases, dimension):
            coherent *= SI.get_quantity_scale_factor(base) ** int(power)
        rational, rest = (scale / coherent).as_coeff_Mul()  # every scale in the table is a rational times a power of pi
        pi_power = 0 if rest == 1 else 1 if rest == sympy.pi else rest.exp if rest.is_Pow and rest.base == sympy.pi else None
        if pi_power is None or not rational.is_Rational:
            raise ValueError(f"the scale of a unit is not a rational times a power of pi: {scale}")
        return _Entry(Fraction(int(rational.p), int(rational.q)), Fraction(int(pi_power)), dimension)

    base = {}
    for name, attribute in _SYMPY_NAMES.items():
        quantity = getattr(units, attribute)
        dependencies = dimsys_SI.get_dimensional_dependencies(SI.get_quantity_dimension(quantity))
        base[name] = entry(SI.get_quantity_scale_factor(quantity), dependencies)
    exponents = {prefix: int(PREFIXES[symbol].args[2]) for prefix, symbol in _PREFIXES.items()}
    if exponents != _PREFIX_EXPONENTS:
        raise ValueError(f"sympy's SI prefixes differ from holocon's: {exponents}")
    return _entries(base)


_RANKS = (2, 1, 4, 5, 6, 7, 8)  # of BASE_DIMENSIONS: mass 1, length 2, (angles 3), time 4, ...


def _rank(name: str) -> int:
    """Where a unit name goes among derived factors: composite units (N, J, Hz) first, then kg, m, rad, s, ..."""
    if name in ANGLES or name == "deg":
        return 3
    dimension = _table()[name].dimension
    bases = [index for index, power in enumerate(dimension) if power != 0]
    if len(bases) == 1 and dimension[bases[0]] == 1:
        return _RANKS[bases[0]]
    return 0


def unit_names() -> tuple[str, ...]:
    """Every unit name the grammar knows."""
    return tuple(sorted(_table()))


def _suggestion(name: str) -> str | None:
    """The unit a misspelt name most likely means: a plural (kgs), a long name (meter, seconds), else the closest."""
    from holocon.io.expr import closest  # only on an error

    long_names = {attribute: short for short, attribute in _SYMPY_NAMES.items()} | {"kilogram": "kg", "metre": "m", "sec": "s"}
    for candidate in (name, name.removesuffix("s"), name.lower()):
        if candidate in _table() and candidate != name:
            return candidate
        if candidate.lower() in long_names:
            return long_names[candidate.lower()]
    return closest(name, unit_names())


def _unit_of_name(name: str) -> Unit:
    entry = _table()[name]
    return Unit(((name, Fraction(1)),), entry.rational, entry.pi_power, entry.dimension)


class _Parser:
    """unit := term (('*' | '/' | ' ') term)* ; term := atom (('^' | '**') power)? ; atom := NAME | 1 | ( unit )."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.at = 0
        self.depth = 0

    def error(self, message: str, offset: int | None = None, hint: str | None = None) -> ExpressionError:
        return ExpressionError(message, self.at if offset is None else offset, hint)

    def skip(self) -> None:
        while self.at < len(self.text) and self.text[self.at] == " ":
            self.at += 1

    def peek(self) -> str:
        self.skip()
        return self.text[self.at] if self.at < len(self.text) else ""

    def unit(self) -> Unit:
        result = self.term()
        while True:
            char = self.peek()
            if char == "*" and not self.text.startswith("**", self.at):
                self.at += 1
                result = result * self.term()
            elif char == "/":
                self.at += 1
                result = result / self.term()
            elif char and (char.isalpha() or char in "(1"):  # a space between factors multiplies
                result = result * self.term()
            else:
                return result

    def term(self) -> Unit:
        base = self.atom()
        char = self.peek()
        if char == "^" or self.text.startswith("**", self.at):
            start = self.at
            self.at += 1 if char == "^" else 2
            result = base ** self.power()
            # (m^12)^12 nested ten times would be a power of 12**10: every power stays small
            if any(abs(power) > MAX_UNIT_POWER for _, power in result.factors):
                raise self.error(f"a power in a unit is at most {MAX_UNIT_POWER} (in size)", start)
            return result
        return base

    def atom(self) -> Unit:
        char = self.peek()
        start = self.at
        if char == "(":
            self.depth += 1
            if self.depth > MAX_UNIT_DEPTH:
                raise self.error(f"unit is nested more than {MAX_UNIT_DEPTH} levels deep (limit {MAX_UNIT_DEPTH})")
            self.at += 1
            inner = self.unit()
            if self.peek() != ")":
                raise self.error("unclosed '(' in the unit", start)
            self.at += 1
            self.depth -= 1
            return inner
        if char == "1" and not self.text[self.at + 1 : self.at + 2].isdigit() and self.text[self.at + 1 : self.at + 2] != ".":
            self.at += 1
            return DIMENSIONLESS
        match = _NAME.match(self.text, self.at)
        if match is None:
            found = f"'{char}'" if char else "the end"
            hint = "a unit is names such as kg, m, s with *, /, ^ and parentheses; numbers other than 1 are not units"
            raise self.error(f"expected a unit name, found {found}", hint=hint)
        name = match.group()
        if name not in _table():
            best = _suggestion(name)
            hint = f"did you mean '{best}'?" if best else "units: SI names with prefixes (m, cm, kg, s, N, J, rad, deg, ...), ft, inch, lb, rpm"
            raise self.error(f"unknown unit '{name}'", start, hint)
        self.at = match.end()
        return _unit_of_name(name)

    def power(self) -> Fraction:
        self.skip()
        start = self.at
        match = re.compile(r"\(\s*([-+]?\d+)\s*(?:/\s*(\d+)\s*)?\)|[-+]?\d+").match(self.text, self.at)
        if match is None:
            raise self.error("a power in a unit must be an integer such as 2 or -1, or a fraction such as (1/2)")
        numerator = match.group(1) if match.group(1) is not None else match.group()
        denominator = match.group(2) or "1"
        if len(numerator.lstrip("+-")) > 3 or len(denominator) > 3 or abs(int(numerator)) > MAX_UNIT_POWER or int(denominator) > MAX_UNIT_POWER:
            raise self.error(f"a power in a unit is at most {MAX_UNIT_POWER} (in size)", start)
        if int(denominator) == 0:
            raise self.error("a power in a unit divides by zero", start)
        self.at = match.end()
        return Fraction(int(numerator), int(denominator))


def parse_unit(text: str) -> Unit:
    """Unit text (kg m^2/s^2, 1/min, rad) -> a Unit; ExpressionError with the offset in `text` on a bad unit."""
    if not isinstance(text, str):
        raise ExpressionError(f"a unit must be text such as kg or m/s^2, not {type(text).__name__}")
    if len(text) > MAX_UNIT_LENGTH:
        raise ExpressionError(f"unit is longer than {MAX_UNIT_LENGTH} characters (limit {MAX_UNIT_LENGTH})", MAX_UNIT_LENGTH)
    bad = re.search(r"[^A-Za-z0-9 */^()+\-]", text)
    if bad:
        raise ExpressionError(f"unexpected character {bad.group()!r} in the unit", bad.start(), "a unit is names such as kg, m, s with *, /, ^ and parentheses")
    if not text.strip():
        raise ExpressionError("the unit is empty", 0, "write 1 for a dimensionless quantity")
    parser = _Parser(text)
    unit = parser.unit()
    parser.skip()
    if parser.at < len(text):
        raise parser.error(f"unexpected {text[parser.at]!r} in the unit")
    return unit


def dimension_text(unit: Unit) -> str:
    """The dimension of a unit in SI base units, canonical: kg*m^2/s^2 (angles dropped), 1 when none."""
    symbols = ("m", "kg", "s", "A", "K", "mol", "cd")
    order = (1, 0, 2, 3, 4, 5, 6)  # kg before m, as in kg*m^2/s^2
    return _format(tuple((symbols[i], unit.dimension[i]) for i in order if unit.dimension[i] != 0))


def si_unit(dimension: Dimension) -> Unit:
    """The coherent SI unit of a dimension (kg, m, s, ...; scale 1)."""
    symbols = ("m", "kg", "s", "A", "K", "mol", "cd")
    order = (1, 0, 2, 3, 4, 5, 6)
    return Unit(tuple((symbols[i], dimension[i]) for i in order if dimension[i] != 0), Fraction(1), Fraction(0), dimension)


# --- LaTeX, no sympy -------------------------------------------------------------------------------------

_LATEX_TOKEN = re.compile(r"\s*(?:(?P<name>[A-Za-z]+)|(?P<power>\^(?:\(-?\d+/\d+\)|-?\d+))|(?P<op>[*/()])|(?P<one>1))")


def unit_latex(text: str) -> str:
    """LaTeX (no $) of a canonical unit text: m/s^2 -> \\mathrm{m}/\\mathrm{s}^{2}."""
    parts: list[str] = []
    at = 0
    while at < len(text):
        match = _LATEX_TOKEN.match(text, at)
        if match is None or match.end() == at:
            raise ValueError(f"not a canonical unit text: {text!r}")
        at = match.end()
        if match.group("name"):
            name = match.group("name")
            if name == "ohm":
                parts.append(r"\Omega")
            elif name.startswith("u") and len(name) > 1:  # micro
                parts.append(r"\mu\mathrm{" + name[1:] + "}")
            else:
                parts.append(r"\mathrm{" + name + "}")
        elif match.group("power"):
            parts.append("^{" + match.group("power")[1:].strip("()") + "}")
        elif match.group("op") == "*":
            parts.append(r"\,")
        elif match.group("op"):
            parts.append(match.group("op"))
        else:
            parts.append("1")
    return "".join(parts)


# --- values with units (command lines) ----------------------------------------------------------------

_PLAIN_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_VALUE_TOKEN = re.compile(r"(?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<word>[A-Za-z_][A-Za-z_0-9]*)|.", re.DOTALL)


# the functions of the expression language (holocon.io.expr.FUNCTIONS, which imports sympy): sqrt(2) m is a number and a unit
_FUNCTION_NAMES = frozenset({
    "sin", "cos", "tan", "sec", "csc", "cot", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log",
    "sqrt", "Abs", "sign",
})  # fmt: skip


def split_value(text: str) -> tuple[str, str]:
    """A value's number and unit: '80 cm' -> ('80', 'cm'), '30deg' -> ('30', 'deg'), '2*pi' -> ('2*pi', '')."""
    stripped = text.strip()
    for match in _VALUE_TOKEN.finditer(stripped):
        word = match.group("word")
        called = word in _FUNCTION_NAMES and stripped[match.end() :].lstrip().startswith("(")
        if word is not None and word not in ("pi", "E") and not called:  # the first name not of the number starts the unit
            number = stripped[: match.start()].rstrip()
            unit = stripped[match.start() :].strip()
            if number.endswith("*") and not number.endswith("**"):  # 80*cm
                number = number[:-1].rstrip()
            elif number.endswith("/") and not number.endswith("//"):  # 0.5/s: a number per unit
                number, unit = number[:-1].rstrip(), f"1/({unit})"
            return number, unit
    return stripped, ""


_ARITHMETIC = {ast.Add: float.__add__, ast.Sub: float.__sub__, ast.Mult: float.__mul__, ast.Div: float.__truediv__}


def _arithmetic(node: ast.expr) -> float | None:
    """A number written with + - * / ** (small powers), pi and E, evaluated without sympy; None for anything else."""
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in ("pi", "E"):
        return math.pi if node.id == "pi" else math.e
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        inner = _arithmetic(node.operand)
        return None if inner is None else -inner if isinstance(node.op, ast.USub) else inner
    if isinstance(node, ast.BinOp):
        left, right = _arithmetic(node.left), _arithmetic(node.right)
        if left is None or right is None:
            return None
        if isinstance(node.op, ast.Pow):
            return left**right if abs(right) <= 100 and (left > 0 or right.is_integer()) else None
        operation = _ARITHMETIC.get(type(node.op))
        return None if operation is None or (isinstance(node.op, ast.Div) and right == 0) else operation(left, right)
    return None


def _number(text: str, what: str) -> float:
    if _PLAIN_NUMBER.fullmatch(text):
        return float(text)
    if len(text) <= MAX_UNIT_LENGTH and re.fullmatch(r"[0-9eE.+\-*/^() piE]*", text):
        try:  # 2*pi, pi/6, 1/3: no sympy (a cached solve runs without it); anything else goes to the parser
            value = _arithmetic(ast.parse(text.replace("^", "**").strip(), mode="eval").body)
        except (SyntaxError, ValueError, OverflowError, ZeroDivisionError, RecursionError, MemoryError):
            value = None
        if value is not None and math.isfinite(value):
            return value
    import sympy

    from holocon.io.expr import Namespace, parse_expression

    try:
        value = parse_expression(text, Namespace({}))
    except ExpressionError as error:
        raise ExpressionError(f"{what}: '{text}' is not a number ({error.message})") from None
    if value.free_symbols or not value.is_number:
        raise ExpressionError(f"{what}: '{text}' is not a number")
    return float(sympy.N(value))


def value_in_unit(text: str, unit: str, what: str) -> float:
    """A command-line value, with or without a unit (80cm, 0.8, 30deg, 2*pi), as a number in `unit` ('' = none)."""
    number_text, unit_text = split_value(text)
    if not number_text:
        raise ExpressionError(f"{what}: '{text}' has no number before its unit", 0, "write for example 80cm or 0.8")
    if unit_text and number_text[-1] in "*+-^(":  # 2**x, 1+x: a name inside the number, not a unit after it
        raise ExpressionError(f"{what}: '{text}' is not a number (with a unit after it)", 0, "write for example 80cm or 0.8")
    try:
        given = parse_unit(unit_text) if unit_text else None
    except ExpressionError as error:
        raise ExpressionError(f"{what}: in '{text}': {error.message}", 0, error.hint) from None
    number = _number(number_text, what)
    if not math.isfinite(number):
        raise ExpressionError(f"{what}: '{text}' is not a finite number", 0)
    if given is None:
        return number
    if not unit:
        raise ExpressionError(
            f"{what} has no unit in the system; '{text}' has the unit {given.text}",
            0, "give the number alone, or give the name a unit in the system file",
        )
    target = parse_unit(unit)
    if given.dimension != target.dimension:
        raise ExpressionError(
            f"{what} is in {target.text}; '{text}' has dimension {dimension_name(given)}",
            0, f"give a value in {target.text} or a unit of the same dimension",
        )
    ratio = given / target
    # number * numerator / denominator, not number * float(scale): 6/min is 0.1/s exactly, not 0.09999999999999999
    value = number * math.pi ** float(ratio.pi_power) if ratio.pi_power else number
    return value * ratio.rational.numerator / ratio.rational.denominator


_DIMENSION_NAMES = {
    (1, 0, 0): "length", (0, 1, 0): "mass", (0, 0, 1): "time", (0, 0, 0): "1 (dimensionless)", (1, 0, -1): "velocity",
    (1, 0, -2): "acceleration", (0, 0, -1): "1/time", (1, 1, -2): "force", (2, 1, -2): "energy", (2, 1, -3): "power",
    (-1, 1, -2): "pressure",
}  # fmt: skip


def dimension_name(unit: Unit) -> str:
    """A dimension in words where it has a common name (length, time, energy), else in SI base units."""
    dimension = unit.dimension
    if all(d == 0 for d in dimension[3:]):
        key = tuple(int(d) if d.denominator == 1 else None for d in dimension[:3])
        if key in _DIMENSION_NAMES:
            return _DIMENSION_NAMES[key]
    return dimension_text(unit)
