"""YAML system file -> validated System, keeping source positions for messages.

The YAML is composed into nodes with PyYAML's safe composer (no object construction at all) and
every scalar is interpreted here, so that `1e-3` is a number and `no`, `1:30` and `012` are
errors instead of YAML 1.1's False, 90 and 10.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import sympy
import yaml

from holocon.calculus import total_derivative
from holocon.errors import ExpressionError, SourcePosition, SystemFileError
from holocon.expr import (
    CONSTANTS,
    DERIVATIVE_FUNCTIONS,
    FUNCTIONS,
    Namespace,
    closest,
    is_valid_name,
    parse_expression,
)
from holocon.model import Parameter, System, frozen_mapping

MAX_FILE_BYTES = 256 * 1024
SUPPORTED_FORMAT = 1
KEYS = (
    "format", "name", "title", "description", "time", "coordinates", "independent", "parameters",
    "mu", "definitions", "kinetic", "potential", "lagrangian", "constraints", "forces", "initial",
)  # fmt: skip
STANDARD_TAGS = {
    "tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null", "tag:yaml.org,2002:map",
    "tag:yaml.org,2002:seq", "tag:yaml.org,2002:timestamp",
}  # fmt: skip
YAML_BOOLEANS = {"yes", "no", "on", "off", "true", "false", "y", "n"}
SYSTEM_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
MULTIPLIER_NAME = re.compile(r"^lambda_[0-9]+$")
BUILTIN_PACKAGE = "holocon.systems"


@dataclass(frozen=True)
class _Context:
    """The file being read, for positions in messages."""

    source: str

    def at(self, node: yaml.Node, offset: int = 0) -> SourcePosition:
        mark = node.start_mark
        shift = 1 if getattr(node, "style", None) in ("'", '"') else 0
        return SourcePosition(self.source, mark.line + 1, mark.column + 1 + shift + offset)

    def error(self, node: yaml.Node, message: str, hint: str | None = None, offset: int = 0) -> SystemFileError:
        return SystemFileError(message, self.at(node, offset), hint)


# --- YAML nodes ------------------------------------------------------------------------------------


def _decode(data: bytes, source: str) -> str:
    if len(data) > MAX_FILE_BYTES:
        raise SystemFileError(
            f"file is larger than {MAX_FILE_BYTES // 1024} KiB (limit {MAX_FILE_BYTES} bytes)",
            SourcePosition(source, 1, 1),
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        before = data[: error.start]
        line = before.count(b"\n") + 1
        column = len(before) - (before.rfind(b"\n") + 1) + 1
        raise SystemFileError(
            f"invalid UTF-8 (byte 0x{data[error.start]:02x})",
            SourcePosition(source, line, column),
            "save the file as UTF-8",
        ) from None
    return text.removeprefix("\ufeff")


def _compose(text: str, context: _Context) -> yaml.Node:
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                raise SystemFileError(
                    "YAML anchors and aliases (&name, *name) are not allowed",
                    SourcePosition(context.source, event.start_mark.line + 1, event.start_mark.column + 1),
                    "write the value out in full",
                )
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        position = SourcePosition(context.source, mark.line + 1, mark.column + 1) if mark else None
        raise SystemFileError(f"invalid YAML: {error.problem or error.context}", position) from None
    except yaml.YAMLError as error:
        raise SystemFileError(f"invalid YAML: {error}", SourcePosition(context.source, 1, 1)) from None
    if node is None:
        raise SystemFileError("the file is empty", SourcePosition(context.source, 1, 1), "see the example in the README")
    _check_tags(node, context)
    if not isinstance(node, yaml.MappingNode):
        raise context.error(node, "the top level of a system file must be a mapping of keys")
    return node


def _check_tags(node: yaml.Node, context: _Context) -> None:
    stack = [node]
    while stack:
        current = stack.pop()
        if current.tag not in STANDARD_TAGS:
            raise context.error(current, f"YAML tag '{current.tag}' is not allowed", "remove the tag")
        if isinstance(current, yaml.MappingNode):
            stack.extend(part for pair in current.value for part in pair)
        elif isinstance(current, yaml.SequenceNode):
            stack.extend(current.value)


def _items(node: yaml.Node, context: _Context, what: str) -> list[tuple[str, yaml.Node, yaml.Node]]:
    """The (key, key node, value node) pairs of a mapping, refusing duplicate keys."""
    if not isinstance(node, yaml.MappingNode):
        raise context.error(node, f"{what} must be a mapping (key: value lines)")
    seen: dict[str, yaml.Node] = {}
    items = []
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            raise context.error(key_node, f"keys of {what} must be plain names")
        key = key_node.value
        if key in seen:
            first = context.at(seen[key])
            raise context.error(
                key_node, f"duplicate key '{key}' in {what} (first at line {first.line}, here at line {key_node.start_mark.line + 1})",
                "keep one of them",
            )
        seen[key] = key_node
        items.append((key, key_node, value_node))
    return items


def _scalar(node: yaml.Node, context: _Context, what: str) -> str:
    if not isinstance(node, yaml.ScalarNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else "a mapping"
        raise context.error(node, f"{what} must be a single value, not {kind}")
    return node.value


def _is_null(node: yaml.Node) -> bool:
    return isinstance(node, yaml.ScalarNode) and node.tag == "tag:yaml.org,2002:null"


def _sequence(node: yaml.Node, context: _Context, what: str) -> list[yaml.Node]:
    if not isinstance(node, yaml.SequenceNode):
        raise context.error(node, f"{what} must be a list, for example [a, b]")
    return list(node.value)


# --- expressions -----------------------------------------------------------------------------------


def _expression(node: yaml.Node, namespace: Namespace, context: _Context, what: str) -> sympy.Expr:
    text = _scalar(node, context, what)
    if _is_null(node) or not text.strip():
        raise context.error(node, f"{what} is empty", "write an expression")
    return _parse_at(text, node, namespace, context, what)


def _parse_at(text: str, node: yaml.Node, namespace: Namespace, context: _Context, what: str, offset: int = 0) -> sympy.Expr:
    try:
        return parse_expression(text, namespace)
    except ExpressionError as error:
        single_line = node.start_mark.line == node.end_mark.line and getattr(node, "style", None) in (None, "'", '"')
        shift = offset + error.offset if single_line else 0
        message = error.message
        if text.strip().lower() in YAML_BOOLEANS:
            message = f"'{text.strip()}' is not a number or an expression"
        raise context.error(node, f"in {what}: {message}", error.hint, shift) from None


def _constant(node: yaml.Node, context: _Context, what: str, namespace: Namespace | None = None) -> sympy.Expr:
    """A number or constant expression (pi/6, 1e-3), optionally using parameters."""
    value = _expression(node, namespace or Namespace({}), context, what)
    if not value.is_number and namespace is None:
        raise context.error(node, f"{what} must be a number or a constant expression such as pi/6")
    if value.is_number and not value.is_real:
        raise context.error(node, f"{what} is not a real number")
    return value


# --- the system ------------------------------------------------------------------------------------


class _Reader:
    """Reads the top-level mapping key by key, building the namespace as it goes."""

    def __init__(self, root: yaml.MappingNode, context: _Context) -> None:
        self.context = context
        self.values: dict[str, yaml.Node] = {}
        self.positions: dict[str, SourcePosition] = {"": SourcePosition(context.source, 1, 1)}
        for key, key_node, value_node in _items(root, context, "the system"):
            if key not in KEYS:
                suggestion = closest(key, list(KEYS))
                raise context.error(
                    key_node, f"unknown key '{key}'",
                    f"did you mean '{suggestion}'?" if suggestion else "known keys: " + ", ".join(KEYS),
                )
            self.values[key] = value_node
            self.positions[key] = context.at(key_node)
        self.names: dict[str, sympy.Expr] = {}
        self.kinds: dict[str, str] = {}
        self.declared: dict[str, SourcePosition] = {}
        self.velocities: dict[str, sympy.Expr] = {}
        self.accelerations: dict[str, sympy.Expr] = {}

    def node(self, key: str) -> yaml.Node | None:
        return self.values.get(key)

    def require(self, key: str, hint: str) -> yaml.Node:
        if key not in self.values:
            raise SystemFileError(f"missing required key '{key}'", SourcePosition(self.context.source, 1, 1), hint)
        return self.values[key]

    def text(self, key: str, default: str = "") -> str:
        node = self.node(key)
        return default if node is None or _is_null(node) else _scalar(node, self.context, f"'{key}'")

    def namespace(self) -> Namespace:
        return Namespace(dict(self.names), dict(self.velocities), dict(self.accelerations), dict(self.kinds))

    def declare(self, name: str, node: yaml.Node, kind: str, reserved: set[str]) -> None:
        context = self.context
        if not is_valid_name(name):
            raise context.error(
                node, f"'{name}' is not a valid {kind} name",
                "use an ASCII identifier: letters, digits and _, not starting with a digit or _, not a Python keyword",
            )
        if name in reserved or MULTIPLIER_NAME.match(name):
            raise context.error(node, f"'{name}' is a reserved name and cannot be a {kind}", "choose another name")
        if name in self.declared:
            first = self.declared[name]
            raise context.error(
                node, f"'{name}' is declared twice (first as {self.kinds[name]} at line {first.line})", "rename one of them"
            )
        self.declared[name] = context.at(node)
        self.kinds[name] = {"coordinate": "a coordinate", "parameter": "a parameter", "definition": "a definition"}[kind]


def load_system_text(text: str | bytes, source: str = "<string>") -> System:
    """Parse and validate the text of a system file."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    decoded = _decode(data, source)
    context = _Context(source)
    reader = _Reader(_compose(decoded, context), context)
    return _build_system(reader, decoded)


def load_system(path: str | Path) -> System:
    """Read and validate a system file (a path, or the name of a built-in system)."""
    resolved = resolve_system_path(path)
    try:
        data = Path(resolved).read_bytes()
    except OSError as error:
        raise SystemFileError(f"cannot read the file: {error.strerror}", None) from None
    return load_system_text(data, str(path))


def builtin_systems() -> dict[str, Path]:
    """The systems shipped with holocon: name (file stem) -> path inside the installed package."""
    folder = resources.files(BUILTIN_PACKAGE)
    return {
        Path(entry.name).stem: Path(str(entry))
        for entry in sorted(folder.iterdir(), key=lambda item: item.name)
        if entry.name.endswith(".yaml")
    }


def resolve_system_path(path: str | Path) -> Path:
    """A path as given, or a built-in system's path when `path` names one and no such file exists."""
    candidate = Path(path)
    if candidate.exists():
        return candidate
    builtins = builtin_systems()
    if str(path) in builtins:
        return builtins[str(path)]
    return candidate


def _build_system(reader: _Reader, text: str) -> System:
    context = reader.context
    format_node = reader.node("format")
    if format_node is not None and _scalar(format_node, context, "'format'").strip() != str(SUPPORTED_FORMAT):
        raise context.error(format_node, f"unsupported format '{format_node.value}'", f"this holocon reads format {SUPPORTED_FORMAT}")
    name_node = reader.require("name", "add a line such as 'name: my-system'")
    name = _scalar(name_node, context, "'name'")
    if not SYSTEM_NAME.match(name):
        raise context.error(name_node, f"'{name}' is not a valid system name", "use letters, digits, - and _")

    time_name = reader.text("time", "t").strip()
    time_node = reader.node("time")
    reserved = {"mu", *DERIVATIVE_FUNCTIONS, *FUNCTIONS, *CONSTANTS}
    if time_node is not None and (not is_valid_name(time_name) or time_name in reserved):
        raise context.error(time_node, f"'{time_name}' cannot be the time variable", "use an identifier such as t or tau")
    time = sympy.Symbol(time_name, real=True)
    mu = sympy.Symbol("mu", real=True)
    reserved.add(time_name)
    reader.names.update({time_name: time, "mu": mu})

    coordinates = _read_coordinates(reader, reserved)
    velocities = tuple(sympy.Symbol(f"dot({q.name})", real=True) for q in coordinates)
    accelerations = tuple(sympy.Symbol(f"ddot({q.name})", real=True) for q in coordinates)
    for q, qd, qdd in zip(coordinates, velocities, accelerations):
        reader.velocities[q.name] = qd
        reader.accelerations[q.name] = qdd

    parameters = _read_parameters(reader, reserved)
    derivative = lambda expr: total_derivative(expr, time, coordinates, velocities, accelerations)  # noqa: E731
    definitions = _read_definitions(reader, reserved, derivative)

    mu_node = reader.node("mu")
    mu_value = float(_constant(mu_node, context, "'mu'")) if mu_node is not None else 0.0

    kinetic, potential, lagrangian0 = _read_energy(reader, accelerations)
    constraints = _read_constraints(reader, coordinates, velocities, accelerations)
    forces = _read_forces(reader, coordinates, accelerations)
    independent = _read_independent(reader, coordinates, len(constraints))
    initial = _read_initial(reader, coordinates, parameters)

    return System(
        name=name,
        source=context.source,
        time=time,
        mu=mu,
        coordinates=coordinates,
        velocities=velocities,
        accelerations=accelerations,
        lagrangian0=lagrangian0,
        kinetic=kinetic,
        potential=potential,
        constraints=constraints,
        forces=forces,
        parameters=parameters,
        mu_value=mu_value,
        title=reader.text("title"),
        description=reader.text("description"),
        definitions=definitions,
        independent=independent,
        initial=frozen_mapping(initial),
        positions=frozen_mapping(reader.positions),
        text=text,
    )


def _read_coordinates(reader: _Reader, reserved: set[str]) -> tuple[sympy.Symbol, ...]:
    context = reader.context
    node = reader.require("coordinates", "add a line such as 'coordinates: [x, y]'")
    entries = _sequence(node, context, "'coordinates'")
    if not entries:
        raise context.error(node, "'coordinates' is empty", "list at least one coordinate")
    coordinates = []
    for index, entry in enumerate(entries):
        name = _scalar(entry, context, "a coordinate").strip()
        reader.declare(name, entry, "coordinate", reserved)
        reader.positions[f"coordinates.{index}"] = context.at(entry)
        symbol = sympy.Symbol(name, real=True)
        reader.names[name] = symbol
        coordinates.append(symbol)
    return tuple(coordinates)


def _read_parameters(reader: _Reader, reserved: set[str]) -> tuple[Parameter, ...]:
    context = reader.context
    node = reader.node("parameters")
    if node is None or _is_null(node):
        return ()
    parameters = []
    for name, key_node, value_node in _items(node, context, "'parameters'"):
        reader.declare(name, key_node, "parameter", reserved)
        reader.positions[f"parameters.{name}"] = context.at(key_node)
        description = ""
        value_expr: yaml.Node | None = value_node
        if isinstance(value_node, yaml.MappingNode):
            value_expr = None
            for field_name, field_key, field_value in _items(value_node, context, f"parameter '{name}'"):
                if field_name == "value":
                    value_expr = None if _is_null(field_value) else field_value
                elif field_name == "description":
                    description = _scalar(field_value, context, "a description")
                else:
                    suggestion = closest(field_name, ["value", "description"])
                    raise context.error(
                        field_key, f"unknown key '{field_name}' in parameter '{name}'",
                        f"did you mean '{suggestion}'?" if suggestion else "a parameter has 'value' and 'description'",
                    )
        elif _is_null(value_node):
            value_expr = None
        value = None
        if value_expr is not None:
            value = float(_constant(value_expr, context, f"the value of parameter '{name}'"))
        symbol = sympy.Symbol(name, real=True)
        reader.names[name] = symbol
        parameters.append(Parameter(name, symbol, value, description))
    return tuple(parameters)


def _read_definitions(
    reader: _Reader, reserved: set[str], derivative: Callable[[sympy.Expr], sympy.Expr]
) -> tuple[tuple[str, sympy.Expr], ...]:
    context = reader.context
    node = reader.node("definitions")
    if node is None or _is_null(node):
        return ()
    items = _items(node, context, "'definitions'")
    later = {name for name, _, _ in items}
    definitions = []
    for name, key_node, value_node in items:
        later.discard(name)
        reader.declare(name, key_node, "definition", reserved)
        reader.positions[f"definitions.{name}"] = context.at(key_node)
        try:
            value = _expression(value_node, reader.namespace(), context, f"definition '{name}'")
        except SystemFileError as error:
            used = next((other for other in later | {name} if re.search(rf"\b{re.escape(other)}\b", value_node.value or "")), None)
            if used is not None and "unknown name" in error.message:
                what = "itself" if used == name else f"'{used}', which is defined later"
                raise SystemFileError(
                    f"definition '{name}' refers to {what}", error.position,
                    "definitions are read in order: each may use only the ones above it (no cycles)",
                ) from None
            raise
        reader.names[name] = value
        reader.velocities[name] = derivative(value)
        reader.accelerations[name] = derivative(reader.velocities[name])
        definitions.append((name, value))
    return tuple(definitions)


def _read_energy(reader: _Reader, accelerations: tuple[sympy.Symbol, ...]) -> tuple[sympy.Expr | None, sympy.Expr | None, sympy.Expr]:
    context = reader.context
    namespace = reader.namespace()
    has_kinetic = "kinetic" in reader.values
    has_lagrangian = "lagrangian" in reader.values
    if has_kinetic and has_lagrangian:
        raise context.error(reader.values["lagrangian"], "give either 'kinetic' (with 'potential') or 'lagrangian', not both")
    if not has_kinetic and not has_lagrangian:
        raise SystemFileError(
            "missing required key 'kinetic' (or 'lagrangian')", SourcePosition(context.source, 1, 1),
            "add the kinetic energy, for example 'kinetic: m*dot(x)**2/2'",
        )
    if has_lagrangian:
        if "potential" in reader.values:
            raise context.error(reader.values["potential"], "'potential' goes with 'kinetic', not with 'lagrangian'", "fold it into the Lagrangian")
        lagrangian = _expression(reader.values["lagrangian"], namespace, context, "'lagrangian'")
        _refuse_accelerations(lagrangian, accelerations, reader.values["lagrangian"], context, "'lagrangian'")
        return None, None, lagrangian
    kinetic = _expression(reader.values["kinetic"], namespace, context, "'kinetic'")
    _refuse_accelerations(kinetic, accelerations, reader.values["kinetic"], context, "'kinetic'")
    potential = sympy.Integer(0)
    if "potential" in reader.values:
        potential = _expression(reader.values["potential"], namespace, context, "'potential'")
        _refuse_accelerations(potential, accelerations, reader.values["potential"], context, "'potential'")
    return kinetic, potential, kinetic - potential


def _refuse_accelerations(expr: sympy.Expr, accelerations: tuple[sympy.Symbol, ...], node: yaml.Node, context: _Context, what: str) -> None:
    if expr.has(*accelerations):
        raise context.error(node, f"{what} contains an acceleration", "energies depend on coordinates and velocities only")


def _split_equation(text: str, node: yaml.Node, context: _Context) -> tuple[str, str | None, int]:
    parts = text.split("=")
    if len(parts) > 2 or "==" in text:
        raise context.error(node, "a constraint has at most one '='", "write 'lhs = rhs' or an expression meaning '= 0'")
    if len(parts) == 2:
        return parts[0], parts[1], len(parts[0]) + 1
    return text, None, 0


def _read_constraints(
    reader: _Reader, coordinates: tuple[sympy.Symbol, ...], velocities: tuple[sympy.Symbol, ...], accelerations: tuple[sympy.Symbol, ...]
) -> tuple[sympy.Expr, ...]:
    context = reader.context
    node = reader.node("constraints")
    if node is None or _is_null(node):
        return ()
    namespace = reader.namespace()
    constraints = []
    for index, entry in enumerate(_sequence(node, context, "'constraints'")):
        what = f"constraint {index + 1}"
        reader.positions[f"constraints.{index}"] = context.at(entry)
        text = _scalar(entry, context, what)
        if _is_null(entry) or not text.strip():
            raise context.error(entry, f"{what} is empty")
        lhs_text, rhs_text, rhs_offset = _split_equation(text, entry, context)
        lhs = _parse_at(lhs_text, entry, namespace, context, what)
        rhs = _parse_at(rhs_text, entry, namespace, context, what, rhs_offset) if rhs_text is not None else sympy.Integer(0)
        constraint = lhs - rhs
        if constraint.has(*velocities, *accelerations):
            raise context.error(
                entry, f"{what} contains a velocity, so it is not holonomic",
                "holonomic constraints relate coordinates and time only: f(q, t) = 0",
            )
        if not constraint.has(*coordinates):
            raise context.error(entry, f"{what} involves no coordinate", "a constraint must relate coordinates (and maybe time)")
        constraints.append(constraint)
    if len(constraints) >= len(coordinates):
        raise context.error(
            node, f"{len(constraints)} constraints for {len(coordinates)} coordinates leave no motion",
            "there must be fewer constraints than coordinates",
        )
    return tuple(constraints)


def _read_forces(reader: _Reader, coordinates: tuple[sympy.Symbol, ...], accelerations: tuple[sympy.Symbol, ...]) -> tuple[sympy.Expr, ...]:
    context = reader.context
    node = reader.node("forces")
    forces = {q.name: sympy.Integer(0) for q in coordinates}
    if node is None or _is_null(node):
        return tuple(forces.values())
    namespace = reader.namespace()
    for name, key_node, value_node in _items(node, context, "'forces'"):
        if name not in forces:
            suggestion = closest(name, list(forces))
            raise context.error(key_node, f"'forces' names '{name}', which is not a coordinate", f"did you mean '{suggestion}'?" if suggestion else None)
        reader.positions[f"forces.{name}"] = context.at(key_node)
        forces[name] = _expression(value_node, namespace, context, f"the force on '{name}'")
        _refuse_accelerations(forces[name], accelerations, value_node, context, f"the force on '{name}'")
    return tuple(forces.values())


def _read_independent(reader: _Reader, coordinates: tuple[sympy.Symbol, ...], constraint_count: int) -> tuple[sympy.Symbol, ...] | None:
    context = reader.context
    node = reader.node("independent")
    if node is None or _is_null(node):
        return None
    by_name = {q.name: q for q in coordinates}
    chosen = []
    for entry in _sequence(node, context, "'independent'"):
        name = _scalar(entry, context, "an independent coordinate").strip()
        if name not in by_name:
            suggestion = closest(name, list(by_name))
            raise context.error(entry, f"'{name}' in 'independent' is not a coordinate", f"did you mean '{suggestion}'?" if suggestion else None)
        if by_name[name] in chosen:
            raise context.error(entry, f"'{name}' is listed twice in 'independent'")
        chosen.append(by_name[name])
    expected = len(coordinates) - constraint_count
    if len(chosen) != expected:
        raise context.error(
            node, f"'independent' lists {len(chosen)} coordinates; {len(coordinates)} coordinates with {constraint_count} constraints leave {expected}",
            f"list exactly {expected}",
        )
    return tuple(chosen)


def _read_initial(reader: _Reader, coordinates: tuple[sympy.Symbol, ...], parameters: tuple[Parameter, ...]) -> dict[str, sympy.Expr]:
    context = reader.context
    node = reader.node("initial")
    if node is None or _is_null(node):
        return {}
    allowed = [q.name for q in coordinates] + [f"dot({q.name})" for q in coordinates]
    namespace = Namespace({p.name: p.symbol for p in parameters}, kinds={p.name: "a parameter" for p in parameters})
    initial = {}
    for key, key_node, value_node in _items(node, context, "'initial'"):
        normalized = key.replace(" ", "")
        if normalized not in allowed:
            suggestion = closest(normalized, allowed)
            raise context.error(
                key_node, f"'initial' names '{key}', which is not a coordinate or its velocity",
                f"did you mean '{suggestion}'?" if suggestion else "use 'q' or 'dot(q)'",
            )
        reader.positions[f"initial.{normalized}"] = context.at(key_node)
        initial[normalized] = _constant(value_node, context, f"the initial value of '{key}'", namespace)
    return initial

