"""Python arguments -> the same validated System as a system file (holocon.system), and a System -> file text.

A system built from Python goes through the loader's validation unchanged: its arguments become the tree
of nodes a YAML file is composed into (text, lists, mappings; no marks, so no positions), sympy objects
printed in the expression language first, so that the whitelist parser reads every expression, whichever
way it came. The writer prints a System back through the same printer, so its file loads to an equal one.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import sympy
import yaml
from sympy.core.function import AppliedUndef
from sympy.core.sympify import SympifyError

from holocon.errors import SystemFileError
from holocon.io.expr import as_expr, to_text
from holocon.io.load import _name_problem, validate_tree
from holocon.model import Drawing, System

SOURCE = "<python>"
_STR, _NULL = "tag:yaml.org,2002:str", "tag:yaml.org,2002:null"
_SEQ, _MAP = "tag:yaml.org,2002:seq", "tag:yaml.org,2002:map"
_UNDEFINED = (sympy.oo, -sympy.oo, sympy.zoo, sympy.nan)
# holocon's own velocity and acceleration symbols (System.velocities) print as the language writes them
_DERIVATIVE_SYMBOL = re.compile(r"(dot|ddot)\(([A-Za-z][A-Za-z0-9_]*)\)")
_PLAIN_TAGS = {_STR, "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"}
_NAMES = ("'time'",)  # single values that are names
_NAME_LISTS = ("'coordinates'", "'independent'")
# How the loader names the entries of a key in its messages ('{}' the entry's name or number).
_ENTRIES = {
    "'constraints'": "constraint {}", "'parameters'": "the value of parameter '{}'", "'definitions'": "definition '{}'",
    "'forces'": "the force on '{}'", "'initial'": "the initial value of '{}'",
}  # fmt: skip


def system(
    *,
    coordinates: Sequence[object],
    kinetic: object = None,
    potential: object = None,
    lagrangian: object = None,
    constraints: Sequence[object] = (),
    parameters: Mapping[object, object] | None = None,
    mu: object = None,
    forces: Mapping[object, object] | None = None,
    definitions: Mapping[object, object] | None = None,
    initial: Mapping[object, object] | None = None,
    independent: Sequence[object] | None = None,
    name: str = "system",
    title: str = "",
    description: str = "",
    time: sympy.Symbol | str | None = None,
    units: Mapping[object, object] | None = None,
) -> System:
    """A validated System from sympy objects (Symbols, dynamicsymbols, sp.Eq) or expression strings.

    Every argument is checked as the same key of a system file is, with the same messages (without
    file:line:column); the System's `text` is its to_yaml(), so caches and `holocon check` work on it.
    `units` maps the time, coordinates, parameters and definitions to unit text ('m', 'kg*m^2', 'rad') or
    holocon.io.units.Unit values; a parameter may also be given as {"value": 0.3, "unit": "kg"}.
    """
    time_name = time if isinstance(time, str) else time.name if isinstance(time, sympy.Symbol) else "t"
    convert = _Converter(time_name)
    values: dict[str, object] = {
        "name": name, "title": title or None, "description": description or None, "time": time,
        "coordinates": coordinates, "independent": independent, "parameters": parameters, "mu": mu, "definitions": definitions,
        "kinetic": kinetic, "potential": potential, "lagrangian": lagrangian, "constraints": None if isinstance(constraints, (list, tuple)) and not constraints else constraints,
        "forces": forces, "initial": initial, "units": _unit_texts(units),
    }  # fmt: skip
    pairs = [(_scalar(key), convert.node(value, _what(key))) for key, value in values.items() if value is not None]
    built = validate_tree(yaml.MappingNode(_MAP, pairs), SOURCE)
    return replace(built, text=to_yaml(built))


def _unit_texts(units: Mapping[object, object] | None) -> Mapping[object, object] | None:
    """Unit values as unit text for the loader to parse (a Unit prints canonically)."""
    if units is None:
        return None
    from holocon.io.units import Unit

    return {name: unit.text if isinstance(unit, Unit) else unit for name, unit in units.items()}


def _what(key: str) -> str:
    """How the loader names a key in its messages."""
    return f"'{key}'"


def _scalar(text: str) -> yaml.ScalarNode:
    return yaml.ScalarNode(_STR, text)


@dataclass(frozen=True)
class _Converter:
    """Python values -> nodes: text for single values, lists and mappings kept as such for the loader to judge."""

    time: str

    def node(self, value: object, what: str) -> yaml.Node:
        if value is None:
            return yaml.ScalarNode(_NULL, "")
        entry = _ENTRIES.get(what, what)
        if isinstance(value, Mapping):
            keys = [self.name(key, what) for key in value]
            return yaml.MappingNode(_MAP, [
                (_scalar(key), self.node(item, entry.format(key))) for key, item in zip(keys, value.values())
            ])  # fmt: skip
        if isinstance(value, (list, tuple)):
            if what in _NAME_LISTS:
                return yaml.SequenceNode(_SEQ, [_scalar(self.name(item, what)) for item in value])
            return yaml.SequenceNode(_SEQ, [self.node(item, entry.format(index + 1)) for index, item in enumerate(value)])
        return _scalar(self.name(value, what) if what in _NAMES else self.text(value, what))

    def name(self, value: object, what: str) -> str:
        """A name to declare or refer to (a coordinate, a key): a Symbol's or dynamicsymbol's name, for the loader to judge."""
        if isinstance(value, sympy.Symbol) and not isinstance(value, sympy.Dummy):
            return value.name
        if self.of_time(value):
            return value.func.__name__
        return self.text(value, what)

    def text(self, value: object, what: str) -> str:
        """A value as expression-language text: strings as given (the parser reads them), sympy objects printed."""
        if isinstance(value, str):
            return value
        if isinstance(value, bool):
            return str(value)  # refused by the parser, as 'True' in a file is
        if isinstance(value, float) and not math.isfinite(value):
            raise SystemFileError(f"in {what}: {value!r} is not a finite number", None, "give a finite value")
        if isinstance(value, sympy.Equality):  # an equation: only a constraint may be one, the parser says so
            return f"{self.text(value.lhs, what)} = {self.text(value.rhs, what)}"
        try:
            expr = as_expr(value)
        except (SympifyError, TypeError):
            raise SystemFileError(
                f"{what} must be a sympy expression, a number or a string, not {type(value).__name__}", None
            ) from None
        return to_text(self.plain(expr, what))

    def plain(self, expr: sympy.Basic, what: str) -> sympy.Basic:
        """`expr` with dynamicsymbols as names and their derivatives as dot()/ddot(), or an error it cannot be written."""
        expr = expr.xreplace({derivative: self.derivative(derivative, what) for derivative in expr.atoms(sympy.Derivative)})
        functions = {}
        for applied in expr.atoms(AppliedUndef):
            if self.of_time(applied):
                functions[applied] = sympy.Symbol(applied.func.__name__)
            elif len(applied.args) == 1 and isinstance(applied.args[0], sympy.Symbol):
                raise SystemFileError(
                    f"in {what}: '{applied}' is a function of '{applied.args[0]}', not of the time '{self.time}'", None,
                    f"coordinates are dynamicsymbols of the time; pass time={applied.args[0]} or use {self.time}",
                )
            # other applied functions print as calls, which the parser refuses as unknown functions (as in a file)
        expr = expr.xreplace(functions)
        for symbol in sorted(expr.free_symbols, key=str):
            printed = to_text(symbol)  # a Dummy prints as _name
            problem = _name_problem(printed) if not _DERIVATIVE_SYMBOL.fullmatch(printed) else None
            if problem:
                raise SystemFileError(
                    f"in {what}: the sympy symbol '{printed}' is not a name of the expression language: {problem}", None,
                    "name symbols with ASCII identifiers such as m, theta or x_1",
                )
        if expr.has(*_UNDEFINED):
            raise SystemFileError(f"in {what}: expression is undefined or infinite (a division by zero, log(0), tan(pi/2), ...)", None)
        return expr

    def of_time(self, applied: object) -> bool:
        """A dynamicsymbol: an undefined function of the time alone, such as x(t)."""
        if not isinstance(applied, AppliedUndef):
            return False
        args = applied.args
        return len(args) == 1 and isinstance(args[0], sympy.Symbol) and args[0].name == self.time

    def derivative(self, derivative: sympy.Derivative, what: str) -> sympy.Symbol:
        """Derivative(x(t), t) -> dot(x), Derivative(x(t), (t, 2)) -> ddot(x); the language has no other derivative."""
        inner, variables = derivative.expr, derivative.variables
        if not self.of_time(inner):
            raise SystemFileError(
                f"in {what}: the derivative {derivative} is not of a coordinate or definition of the time '{self.time}'", None,
                "the language writes dot(q) and ddot(q) of coordinates and definitions only: evaluate the derivative (.doit())",
            )
        if any(not isinstance(variable, sympy.Symbol) or variable.name != self.time for variable in variables):
            raise SystemFileError(f"in {what}: the derivative {derivative} is not with respect to the time '{self.time}'", None)
        if len(variables) > 2:
            raise SystemFileError(
                f"in {what}: the derivative {derivative} is of order {len(variables)}", None,
                "the language has dot(q) and ddot(q): first and second derivatives only",
            )
        return sympy.Symbol(f"{'dot' if len(variables) == 1 else 'ddot'}({inner.func.__name__})")


# --- System -> system file text -----------------------------------------------------------------------


def to_yaml(system: System) -> str:
    """System-file text for `system` (expressions through holocon's printer) that loads to an equal System."""
    lines = [f"name: {_value(system.name)}"]
    for key in ("title", "description"):
        if getattr(system, key):
            lines.append(f"{key}: {_quoted(getattr(system, key))}")  # free text is always quoted: any character is safe
    if system.time.name != "t":
        lines.append(f"time: {_value(system.time.name)}")
    lines += ["coordinates:", *(f"  - {_value(q.name)}" for q in system.coordinates)]
    if system.independent is not None:
        lines += ["independent:", *(f"  - {_value(q.name)}" for q in system.independent)]
    if system.parameters:
        lines.append("parameters:")
        for parameter in system.parameters:
            lines += [f"  {_value(parameter.name)}:", f"    value: {'null' if parameter.value is None else repr(float(parameter.value))}"]
            if parameter.unit:
                lines.append(f"    unit: {_value(parameter.unit)}")
            if parameter.description:
                lines.append(f"    description: {_quoted(parameter.description)}")
    if system.mu_value:
        lines.append(f"mu: {float(system.mu_value)!r}")  # in 1/[t]: a unit given for it was converted on loading
    named = [system.time.name, *system.coordinate_names, *(name for name, _ in system.definitions)]
    declared = [(name, system.units[name]) for name in named if name in system.units]
    if declared:
        lines += ["units:", *(f"  {_value(name)}: {_value(unit)}" for name, unit in declared)]
    if system.definitions:
        lines += ["definitions:", *(f"  {_value(name)}: {_expression(value)}" for name, value in system.definitions)]
    if system.kinetic is not None:
        lines.append(f"kinetic: {_expression(system.kinetic)}")
        if system.potential is not None and system.potential != 0:
            lines.append(f"potential: {_expression(system.potential)}")
    else:
        lines.append(f"lagrangian: {_expression(system.lagrangian0)}")
    if system.constraints:
        lines += ["constraints:", *(f"  - {_expression(constraint)}" for constraint in system.constraints)]  # each means = 0
    forces = [(q.name, force) for q, force in zip(system.coordinates, system.forces) if force != 0]
    if forces:
        lines += ["forces:", *(f"  {_value(name)}: {_expression(force)}" for name, force in forces)]
    if system.initial:
        lines += ["initial:", *(f"  {_value(key)}: {_expression(value)}" for key, value in system.initial.items())]
    if system.drawing is not None:
        lines += _drawing_lines(system.drawing)
    return "\n".join(lines) + "\n"


def _drawing_lines(drawing: Drawing) -> list[str]:
    lines = ["draw:", "  points:"]
    for name, x, y in drawing.points:
        lines += [f"    {_value(name)}:", f"      - {_expression(x)}", f"      - {_expression(y)}"]
    if drawing.shapes:
        lines.append("  shapes:")
        for shape in drawing.shapes:
            if shape.curve is not None and shape.span is not None:  # a curve: [x, y] of its parameter, and the range
                lines += [f"    - {shape.kind}:", *(f"        - {_expression(part)}" for part in shape.curve)]
                lines += ["      s:", *(f"        - {_expression(end)}" for end in shape.span), f"      samples: {shape.samples}"]
                continue
            lines += [f"    - {shape.kind}:", *(f"        - {_value(point)}" for point in shape.points)]
            for key in ("radius", "width", "height", "angle"):
                if getattr(shape, key) is not None:
                    lines.append(f"      {key}: {_expression(getattr(shape, key))}")
    view = [(key, getattr(drawing, key)) for key in ("follow", "width", "height") if getattr(drawing, key) is not None]
    if view:
        lines.append("  view:")
        lines += [f"    {key}: {_value(value) if key == 'follow' else _expression(value)}" for key, value in view]
    return lines


def _expression(expr: sympy.Expr) -> str:
    return _value(to_text(expr))


def _value(text: str) -> str:
    """`text` as a YAML scalar: plain where YAML reads it back as the same text (x, m*g*y, 0.5), quoted otherwise."""
    try:
        node = yaml.compose(f"key: {text}\n", Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return _quoted(text)
    ok = (
        isinstance(node, yaml.MappingNode) and len(node.value) == 1 and isinstance(node.value[0][1], yaml.ScalarNode)
        and node.value[0][1].style is None and node.value[0][1].value == text and node.value[0][1].tag in _PLAIN_TAGS
    )
    return text if ok else _quoted(text)


def _quoted(text: str) -> str:
    """A double-quoted YAML scalar (PyYAML's emitter escapes what its reader would refuse), on one line."""
    return yaml.safe_dump(text, default_style='"', allow_unicode=True, width=2**31 - 1).rstrip("\n")
