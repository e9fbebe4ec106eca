"""The unit check of a system file: every energy term, constraint, force and definition in consistent units.

The loader has accepted each expression through the whitelist parser, so its text is re-read here with
Python's ast (safe: the same text, already whitelisted) to keep each term's column for messages. Units
are holocon.io.units.Unit values; a term that involves a name without a unit is not checked.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING

from holocon.errors import ExpressionError, SourcePosition, SystemFileError
from holocon.escape import one_line
from holocon.io.expr import CONSTANTS, _Source, split_equation
from holocon.io.units import ANGLES, DIMENSIONLESS, Unit, dimension_name, parse_unit, si_unit
from holocon.model import frozen_mapping

if TYPE_CHECKING:
    import sympy

    from holocon.io.load import _Reader
    from holocon.model import Parameter

TIME_DEFAULT = "s"
# functions of a dimensionless number of scale 1 (an angle in rad, omega*t); the inverse ones give an angle
ANGLE_FUNCTIONS = frozenset({"sin", "cos", "tan", "sec", "csc", "cot", "sinh", "cosh", "tanh", "exp", "log"})
INVERSE_FUNCTIONS = frozenset({"asin", "acos", "atan"})
ENERGY = si_unit((Fraction(2), Fraction(1), Fraction(-2), *(Fraction(0),) * 4))
MAX_SHOWN = 60  # characters of a term quoted in a message


class _Unknown(Exception):
    """A term involves a name without a unit: it is not checked."""


@dataclass(frozen=True)
class _Value:
    """The unit of a subexpression, and its value when it is a plain number (for exponents and zeros)."""

    unit: Unit
    number: Fraction | None = None


@dataclass(frozen=True)
class _Site:
    """One expression of the file: what it is for messages, its text and where its character i stands."""

    what: str
    text: str
    locate: Callable[[int], SourcePosition | None]


@dataclass(frozen=True)
class _Term:
    """A term of a sum as written: its node and its sign-free text."""

    node: ast.expr
    text: str
    offset: int  # in the site's text


def _shown(text: str) -> str:
    text = one_line(" ".join(text.split()))
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


def _factor_text(ratio: Unit) -> str:
    """A scale ratio for messages: 10000, 1/100, or a decimal when pi is involved."""
    if ratio.pi_power == 0:
        value = ratio.rational if ratio.rational >= 1 else 1 / ratio.rational
        return str(value) if value.denominator == 1 else f"{float(value):.6g}"
    value = ratio.scale if ratio.scale >= 1 else 1 / ratio.scale
    return f"{value:.6g}"


def _without_angles(unit: Unit) -> Unit:
    """The unit with its rad and sr factors dropped (their scale is 1, their dimension none)."""
    return Unit(tuple((name, power) for name, power in unit.factors if name not in ANGLES), unit.rational, unit.pi_power, unit.dimension)


def _angle_weight(unit: Unit) -> Fraction:
    return sum((abs(power) for name, power in unit.factors if name in ANGLES), Fraction(0))


def _agree(one: Unit, other: Unit) -> bool:
    return one.dimension == other.dimension and one.same_scale(other)


class _Checker:
    """Units of expressions of one system, name by name; raises SystemFileError at an inconsistent term."""

    def __init__(self, names: dict[str, Unit | None], time: Unit, coordinates: tuple[str, ...], derivatives: set[str]) -> None:
        self.names = names
        self.time = time
        self.coordinates = coordinates
        self.derivatives = derivatives  # names dot() may take (coordinates and definitions)
        self.source: _Source | None = None
        self.site: _Site | None = None

    # -- reading a site ---------------------------------------------------------------------------------

    def parse(self, site: _Site) -> ast.expr:
        stripped = site.text.strip()
        self.source = _Source(stripped, len(site.text) - len(site.text.lstrip()))
        self.site = site
        return ast.parse(self.source.text, mode="eval").body  # text the loader accepted: whitelisted

    def term(self, node: ast.expr) -> _Term:
        assert self.source is not None and self.site is not None
        start = self.source.offset(node)
        end = self.source.at(getattr(node, "end_col_offset", 0) or 0)
        return _Term(node, self.site.text[start:end], start)

    def terms(self, node: ast.expr) -> list[_Term]:
        """The terms of a sum as written (a + b - c: a, b, c), left to right."""
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            return self.terms(node.left) + self.terms(node.right)
        return [self.term(node)]

    def error(self, term: _Term, message: str, hint: str | None = None) -> SystemFileError:
        assert self.site is not None
        return SystemFileError(f"in {self.site.what}: {message}", self.site.locate(term.offset), hint)

    # -- units of expressions ---------------------------------------------------------------------------

    def unit_of(self, node: ast.expr) -> _Value:
        """The unit of a node; _Unknown when it involves a name without a unit."""
        if isinstance(node, ast.Constant):
            return _Value(DIMENSIONLESS, Fraction(str(node.value)))
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return _Value(DIMENSIONLESS)
            unit = self.names.get(node.id)
            if unit is None:
                raise _Unknown(node.id)
            return _Value(unit)
        if isinstance(node, ast.UnaryOp):
            inner = self.unit_of(node.operand)
            return _Value(inner.unit, -inner.number if inner.number is not None and isinstance(node.op, ast.USub) else inner.number)
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, (ast.Add, ast.Sub)):
                return self.sum(node, None)
            if isinstance(node.op, ast.Pow):
                return self.power(node)
            left, right = self.unit_of(node.left), self.unit_of(node.right)
            number = None
            if left.number is not None and right.number is not None:
                if isinstance(node.op, ast.Mult):
                    number = left.number * right.number
                elif right.number != 0:
                    number = left.number / right.number
            return _Value(left.unit * right.unit if isinstance(node.op, ast.Mult) else left.unit / right.unit, number)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            return self.call(node, node.func.id)
        return _Value(DIMENSIONLESS)  # the loader's whitelist admits nothing else

    def sum(self, node: ast.expr, expected: Unit | None, what: str = "") -> _Value:
        """A sum: its terms agree in dimension and scale (a literal 0 fits any); the first known one sets the unit."""
        terms = self.terms(node)
        known: list[tuple[_Term, _Value]] = []
        for term in terms:
            try:
                value = self.unit_of(term.node)
            except _Unknown:  # not checked; the sum takes the unit of its known terms, which it must have anyway
                continue
            if value.number == 0:
                continue
            known.append((term, value))
        if not known:
            if all(isinstance(term.node, ast.Constant) for term in terms):
                return _Value(DIMENSIONLESS, Fraction(0))
            raise _Unknown("")
        if len(known) == 1 and len(terms) == 1:
            return known[0][1]
        first_term, first = known[0]
        for term, value in known[1:]:
            if _agree(value.unit, first.unit):
                continue
            bad, good, good_value, bad_value = term, first_term, first, value
            if self.missing_dot(first_term, first.unit, value.unit) and not self.missing_dot(term, value.unit, first.unit):
                bad, good, good_value, bad_value = first_term, term, value, first  # the first term lacks the dot
            raise self.disagreement(bad, bad_value.unit, good, good_value.unit)
        number = None  # a sum is not folded to a number: exponents such as x**(1/2) are products and quotients
        # terms that agree may differ in angle factors (R*theta is m*rad, y is m): the fewest angles win, so
        # that the unit does not depend on the order the terms are written in
        return _Value(min((value.unit for _, value in known), key=_angle_weight), number)

    def disagreement(self, bad: _Term, found: Unit, good: _Term, reference: Unit) -> SystemFileError:
        if found.dimension == reference.dimension:
            return self.error(
                bad, f"the term {_shown(bad.text)} is in {found.text} and the term {_shown(good.text)} in {reference.text}:"
                f" they differ by a factor of {_factor_text(found / reference)}", "use one unit per dimension",
            )
        return self.error(
            bad, f"the term {_shown(bad.text)} has dimension {found.text}, expected {reference.text} as the term {_shown(good.text)}",
            self.dot_hint(bad, found, reference),
        )

    def missing_dot(self, term: _Term, found: Unit, expected: Unit) -> bool:
        return self.dot_hint(term, found, expected) is not None

    def dot_hint(self, term: _Term, found: Unit, expected: Unit) -> str | None:
        """'did you mean dot(x)?' when found/expected is [t] or [t]^2 and the term has a coordinate without dot()."""
        ratio = (found / expected).dimension
        time = self.time.dimension
        if not any(ratio == tuple(k * d for d in time) for k in (1, 2)):
            return None
        bare = [name.id for name in _bare_names(term.node) if name.id in self.derivatives]
        if not bare:
            return None
        ordered = sorted(set(bare), key=lambda name: (name not in self.coordinates, bare.index(name)))
        return f"did you mean dot({ordered[0]})?"

    def unit_hint(self, term: _Term) -> str | None:
        """'check the units of m (kg), g (m/s)': the term's parameters with their declared units."""
        names = dict.fromkeys(
            name.id for name in _bare_names(term.node) if name.id not in self.derivatives and self.names.get(name.id) is not None
        )
        if not names:
            return None
        return "check the units of " + ", ".join(f"{name} ({self.names[name].text})" for name in names)  # type: ignore[union-attr]

    def power(self, node: ast.BinOp) -> _Value:
        base = self.unit_of(node.left)
        try:
            exponent = self.unit_of(node.right)
        except _Unknown:
            if base.unit.dimensionless and base.unit.same_scale(DIMENSIONLESS):
                return _Value(DIMENSIONLESS)
            raise
        if exponent.number is None:
            if not exponent.unit.dimensionless or not exponent.unit.same_scale(DIMENSIONLESS):
                raise self.error(self.term(node.right), f"the exponent {_shown(self.term(node.right).text)} has dimension {exponent.unit.text}, expected 1 (dimensionless)")
            if not base.unit.dimensionless or not base.unit.same_scale(DIMENSIONLESS):
                raise self.error(
                    self.term(node), f"{_shown(self.term(node.left).text)}, in {base.unit.text}, is raised to the power {_shown(self.term(node.right).text)}, which is not a number",
                    "a quantity with a unit can be raised to a number only, such as 2 or 1/2",
                )
            return _Value(DIMENSIONLESS)
        number = None
        if base.number is not None and exponent.number.denominator == 1 and abs(exponent.number) <= 100 and base.number != 0:
            number = base.number ** int(exponent.number)
        return _Value(base.unit ** exponent.number, number)

    def call(self, node: ast.Call, name: str) -> _Value:
        if name in ("dot", "ddot"):
            target = node.args[0]
            inner = self.names.get(target.id) if isinstance(target, ast.Name) else None
            if inner is None:
                raise _Unknown(getattr(target, "id", ""))
            return _Value(inner / self.time if name == "dot" else inner / self.time**2)
        args = []
        for argument in node.args:
            try:
                args.append(self.unit_of(argument))
            except _Unknown:
                if name in ("Abs",):
                    raise
                args.append(None)
        if name == "sqrt":
            if args[0] is None:
                raise _Unknown("")
            return _Value(args[0].unit ** Fraction(1, 2))
        if name == "Abs":
            return _Value(args[0].unit, abs(args[0].number) if args[0].number is not None else None)
        if name == "sign":
            return _Value(DIMENSIONLESS)
        if name == "atan2":
            one, two = args
            if one is not None and two is not None and not _agree(one.unit, two.unit) and one.number != 0 and two.number != 0:
                first, second = self.term(node.args[0]), self.term(node.args[1])
                raise self.error(
                    second, f"the two arguments of atan2 differ: {_shown(first.text)} is {one.unit.text}, {_shown(second.text)} is {two.unit.text}",
                    "atan2(y, x) takes two lengths (or two quantities) in one unit",
                )
            return _Value(DIMENSIONLESS)
        if name not in ANGLE_FUNCTIONS | INVERSE_FUNCTIONS:
            return _Value(DIMENSIONLESS)  # the whitelist has no other function
        argument = args[0] if args else None
        if argument is not None and not (argument.unit.dimensionless and argument.unit.same_scale(DIMENSIONLESS)):
            term = self.term(node.args[0])
            if argument.unit.dimensionless and name in ANGLE_FUNCTIONS:  # an angle in deg: sin would take the number
                raise self.error(
                    term, f"the argument {_shown(term.text)} of {name} is in {argument.unit.text}; {name} needs a number of scale 1",
                    f"holocon takes {name} of the number: give {_angle_name(node.args[0])} in rad",
                )
            raise self.error(
                term, f"the argument {_shown(term.text)} of {name} has dimension {argument.unit.text}, expected 1 (dimensionless)",
                "functions such as sin, exp and log take dimensionless numbers (radians count as dimensionless)",
            )
        return _Value(DIMENSIONLESS)


def _angle_name(node: ast.expr) -> str:
    names = [name.id for name in _bare_names(node)]
    return names[0] if names else "the angle"


def _bare_names(node: ast.expr) -> list[ast.Name]:
    """Names in a node outside dot() and ddot(), in order."""
    found: list[ast.Name] = []
    stack = [node]
    while stack:
        current = stack.pop()
        if isinstance(current, ast.Call) and isinstance(current.func, ast.Name) and current.func.id in ("dot", "ddot"):
            continue
        if isinstance(current, ast.Name):
            found.append(current)
            continue
        stack.extend(reversed(list(ast.iter_child_nodes(current))))
    return [name for name in found if name.id not in CONSTANTS]


def _missing_warning(missing: Mapping[str, list[str]]) -> str | None:
    parts = []
    for kind, names in missing.items():
        if names:
            noun = kind if len(names) > 1 else kind[:-1]
            parts.append(f"{', '.join(names)} ({noun})")
    if not parts:
        return None
    listed = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    return f"units are given for some names but not for {listed}: their terms are not checked; give them under `units:` or as `unit:`"


def _scalar_site(reader: _Reader, node: object, what: str, offset: int = 0, text: str | None = None) -> _Site:
    context = reader.context
    value = getattr(node, "value", "") if text is None else text
    return _Site(what, value, lambda index: context.at(node, offset + index))  # type: ignore[arg-type]


def check_units(
    reader: _Reader, time_name: str, coordinates: tuple[sympy.Symbol, ...], parameters: tuple[Parameter, ...],
    definitions: tuple[tuple[str, sympy.Expr], ...],
) -> dict[str, object]:
    """System.units and System.warnings of a file that gives units; SystemFileError at the first inconsistent term."""
    import yaml

    declared = reader.units
    time = declared.get(time_name) or parse_unit(TIME_DEFAULT)
    coordinate_names = tuple(q.name for q in coordinates)
    names: dict[str, Unit | None] = {time_name: time, "mu": time**-1}
    names.update({name: declared.get(name) for name in coordinate_names})
    names.update({p.name: declared.get(p.name) for p in parameters})
    checker = _Checker(names, time, coordinate_names, {*coordinate_names, *(name for name, _ in definitions)})

    # definitions, in order: each carries its derived unit, which agrees with a declared one
    definition_nodes = {}
    node = reader.node("definitions")
    if isinstance(node, yaml.MappingNode):
        definition_nodes = {key.value: value for key, value in node.value}
    for name, _ in definitions:
        value_node = definition_nodes.get(name)
        derived = None
        if value_node is not None:
            site = _scalar_site(reader, value_node, f"definition '{name}'")
            try:
                derived = checker.sum(checker.parse(site), None).unit
            except _Unknown:
                derived = None
        given = declared.get(name)
        if given is not None and derived is not None and not _agree(given, derived):
            unit_node = reader.unit_nodes[name]
            relation = (
                f"differ by a factor of {_factor_text(derived / given)}" if given.dimension == derived.dimension
                else f"differ in dimension ({dimension_name(derived)}, not {dimension_name(given)})"
            )
            raise SystemFileError(
                f"definition '{name}' is in {derived.text} by its expression, but its unit is given as {given.text}: they {relation}",
                reader.context.at(unit_node), "give the unit its expression has, or correct the expression",
            )
        names[name] = given or derived

    energy = _check_energy(reader, checker)
    constraint_units = _check_constraints(reader, checker)
    _check_forces(reader, checker, coordinate_names, energy)

    units: dict[str, Unit] = {}
    for name in (time_name, *coordinate_names, *(p.name for p in parameters), *(name for name, _ in definitions)):
        if names.get(name) is not None:
            units[name] = names[name]  # type: ignore[assignment]
    for q in coordinate_names:
        if names[q] is not None:
            units[f"dot({q})"] = names[q] / time  # type: ignore[operator]
            units[f"ddot({q})"] = names[q] / time**2  # type: ignore[operator]
    for index, unit in enumerate(constraint_units, start=1):
        if unit is not None:
            units[f"f_{index}"] = unit
            if energy is not None:
                units[f"lambda_{index}"] = energy / unit
    if energy is not None:
        for q in coordinate_names:
            if names[q] is not None:
                units[f"Q({q})"] = energy / names[q]  # type: ignore[operator]
        for q in coordinate_names:
            if names[q] is not None:
                units[f"p({q})"] = energy * time / names[q]  # type: ignore[operator]
        units["energy"] = energy
    units["mu"] = time**-1
    # derived units print in a fixed factor order, whatever the order of the terms they come from
    units = {name: unit if name in declared else unit.ordered() for name, unit in units.items()}
    missing = {
        "coordinates": [q for q in coordinate_names if names[q] is None],
        "parameters": [p.name for p in parameters if names[p.name] is None],
    }
    warning = _missing_warning(missing)
    return {"units": frozen_mapping({name: unit.text for name, unit in units.items()}), "warnings": (warning,) if warning else ()}


def _energy_description(energy: Unit | None) -> str:
    if energy is None or energy.same_scale(DIMENSIONLESS):
        return f"energy {ENERGY.expanded}"
    return f"energy {energy.text}"


def _check_energy(reader: _Reader, checker: _Checker) -> Unit | None:
    """Every top-level term of T and V (or L) is an energy in one unit: the first energy term's, radians dropped."""
    sites = [
        (key, _scalar_site(reader, reader.values[key], f"'{key}'"))
        for key in ("kinetic", "potential", "lagrangian") if key in reader.values
    ]
    parsed = [(site, checker.terms(checker.parse(site))) for _, site in sites]
    energy: Unit | None = None
    for site, terms in parsed:  # the reference: the first term that is an energy
        checker.parse(site)
        for term in terms:
            try:
                value = checker.unit_of(term.node)
            except _Unknown:
                continue
            if value.number != 0 and value.unit.dimension == ENERGY.dimension:
                energy = _without_angles(value.unit)
                break
        if energy is not None:
            break
    for (key, site), _ in zip(sites, parsed):
        tree = checker.parse(site)
        for term in checker.terms(tree):
            try:
                value = checker.unit_of(term.node)
            except _Unknown:
                continue
            if value.number == 0:
                continue
            found = value.unit
            if found.dimension != ENERGY.dimension:
                expected = energy or ENERGY
                hint = checker.dot_hint(term, found, expected)
                if hint and key == "potential":  # a potential holds no velocities: a time too many is a parameter's unit
                    hint = checker.unit_hint(term)
                raise checker.error(
                    term, f"the term {_shown(term.text)} has dimension {found.text}, expected {_energy_description(energy)}", hint,
                )
            if energy is not None and not found.same_scale(energy):
                raise checker.error(
                    term, f"the term {_shown(term.text)} is in {found.text}, the energy in {energy.text}:"
                    f" they differ by a factor of {_factor_text(found / energy)}", "use one unit per dimension",
                )
    return energy


def _check_constraints(reader: _Reader, checker: _Checker) -> list[Unit | None]:
    """Both sides of each constraint agree; the unit of f_k = lhs - rhs, or None when unknown."""
    import yaml

    node = reader.node("constraints")
    if not isinstance(node, yaml.SequenceNode):
        return []
    units: list[Unit | None] = []
    for index, entry in enumerate(node.value, start=1):
        text = entry.value
        what = f"constraint {index}"
        try:
            lhs_text, rhs_text, rhs_offset = split_equation(text, what)
        except ExpressionError:  # the loader has accepted it
            units.append(None)
            continue
        sides: list[tuple[_Term, Unit] | None] = []
        for side_text, offset in ((lhs_text, 0), (rhs_text, rhs_offset)):
            if side_text is None:
                continue
            site = _scalar_site(reader, entry, what, offset, side_text)
            tree = checker.parse(site)
            try:
                value = checker.sum(tree, None)
            except _Unknown:
                sides.append(None)
                continue
            term = checker.term(tree)
            term = _Term(term.node, side_text.strip(), term.offset + offset)
            sides.append(None if value.number == 0 else (term, value.unit))
        known = [side for side in sides if side is not None]
        if len(known) == 2 and not _agree(known[0][1], known[1][1]):
            (lhs, lhs_unit), (rhs, rhs_unit) = known
            checker.site = _Site(what, text, lambda index, entry=entry: reader.context.at(entry, index))
            if lhs_unit.dimension == rhs_unit.dimension:
                message = (f"the two sides of {what} differ: {_shown(lhs.text)} is in {lhs_unit.text}, {_shown(rhs.text)} in {rhs_unit.text}:"
                           f" they differ by a factor of {_factor_text(lhs_unit / rhs_unit)}")
                raise SystemFileError(message, reader.context.at(entry, rhs.offset), "use one unit per dimension")
            message = f"the two sides of {what} differ: {_shown(lhs.text)} is {lhs_unit.text}, {_shown(rhs.text)} is {rhs_unit.text}"
            raise SystemFileError(message, reader.context.at(entry, rhs.offset), "both sides of an equation have one dimension")
        units.append(_measured(min((unit for _, unit in known), key=_angle_weight)) if known else None)
    return units


def _measured(unit: Unit) -> Unit:
    """A constraint's unit: an arc length (R - a)*phi measures a length, so radians go unless they are all it has."""
    plain = _without_angles(unit)
    return plain if plain.factors else unit


def _check_forces(reader: _Reader, checker: _Checker, coordinates: tuple[str, ...], energy: Unit | None) -> None:
    """Each force Q_i is energy/[q_i], term by term."""
    import yaml

    node = reader.node("forces")
    if not isinstance(node, yaml.MappingNode):
        return
    for key_node, value_node in node.value:
        name = key_node.value
        q_unit = checker.names.get(name)
        site = _scalar_site(reader, value_node, f"the force on '{name}'")
        tree = checker.parse(site)
        expected = (energy or ENERGY) / q_unit if q_unit is not None else None
        for term in checker.terms(tree):
            try:
                value = checker.unit_of(term.node)
            except _Unknown:
                continue
            if value.number == 0 or expected is None:
                continue
            if value.unit.dimension != expected.dimension:
                expected_text = expected.text if energy is not None else (ENERGY / q_unit).text  # type: ignore[operator]
                raise checker.error(
                    term, f"the term {_shown(term.text)} has dimension {value.unit.text}, expected {expected_text} (energy/[{name}], {name} in {q_unit.text})",  # type: ignore[union-attr]
                    checker.dot_hint(term, value.unit, expected) or "a generalized force on q does work Q*dq: energy per unit of q",
                )
            if energy is not None and not value.unit.same_scale(expected):
                raise checker.error(
                    term, f"the term {_shown(term.text)} is in {value.unit.text}, expected {expected.text}:"
                    f" they differ by a factor of {_factor_text(value.unit / expected)}", "use one unit per dimension",
                )
