"""YAML system file -> validated System, keeping source positions for messages.

The YAML is composed into nodes with PyYAML's safe composer (no object construction at all) and
every scalar is interpreted here, so that `1e-3` is a number and `no`, `1:30` and `012` are
errors instead of YAML 1.1's False, 90 and 10.
"""

from __future__ import annotations

import bisect
import keyword
import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from importlib import resources
from pathlib import Path

import sympy
import yaml

from holocon.errors import ExpressionError, SourcePosition, SystemFileError, counted
from holocon.escape import one_line
from holocon.io.expr import (
    CONSTANTS,
    DERIVATIVE_FUNCTIONS,
    FUNCTIONS,
    MAX_NAME_LENGTH,
    Namespace,
    derivative_hint,
    did_you_mean,
    is_valid_name,
    parse_expression,
    split_equation,
)
from holocon.io.units import Unit, parse_unit
from holocon.model import Drawing, Parameter, Shape, System, frozen_mapping
from holocon.symbolic.calculus import total_derivative

MAX_FILE_BYTES = 256 * 1024
# Sizes a system file can ask for (docs/system-format.md, "Limits"); each is checked as its part of the
# file is read, before anything is built from it. The shipped systems use a small part of each.
MAX_YAML_DEPTH = 20  # nested lists and mappings (the top-level mapping is level 1; a system needs 5)
MAX_SYSTEM_NAME_LENGTH = 64  # characters of 'name' (it names output files)
MAX_TITLE_LENGTH = 200  # characters of 'title'
MAX_DESCRIPTION_LENGTH = 5000  # characters of the file's 'description'
MAX_PARAMETER_DESCRIPTION_LENGTH = 500  # characters of a parameter's 'description'
MAX_COORDINATES = 500  # also bounds constraints, forces, 'independent' and 'initial'
MAX_PARAMETERS = 1000
MAX_DEFINITIONS = 500
# A definition is written out wherever it is used and differentiated twice as it is read, at a cost that
# grows with the cube of its depth (sin(sin(...))) and the square of its size: 5000 nodes or 60 levels
# (one expression's limits) would take minutes, these take seconds.
MAX_DEFINITION_NODES = 500  # nodes of a definition, with the definitions it uses written out
MAX_DEFINITION_DEPTH = 30  # levels of a definition, written out the same way
MAX_DRAW_POINTS = 200  # points of 'draw'
MAX_DRAW_SHAPES = 200  # shapes of 'draw'
MAX_SHAPE_POINTS = 200  # points named by one shape (a path, string, mass or trace)
MAX_DRAWN_POINTS = 1000  # points named by all the shapes together (each is drawn on every frame)
MAX_ENTRIES = 1000  # entries of any other list or mapping ('initial' has at most 2 per coordinate)
# Counted while the YAML is composed, so that a list of 100,000 entries costs its first few hundred.
ENTRY_LIMITS: dict[tuple[str, ...], tuple[int, str]] = {
    ("coordinates",): (MAX_COORDINATES, "coordinates"),
    ("parameters",): (MAX_PARAMETERS, "parameters"),
    ("definitions",): (MAX_DEFINITIONS, "definitions"),
    ("draw", "points"): (MAX_DRAW_POINTS, "points in 'draw'"),
    ("draw", "shapes"): (MAX_DRAW_SHAPES, "shapes in 'draw'"),
}
SUPPORTED_FORMAT = 1
KEYS = (
    "format", "name", "title", "description", "time", "coordinates", "independent", "parameters",
    "mu", "definitions", "kinetic", "potential", "lagrangian", "constraints", "forces", "initial", "draw", "units",
)  # fmt: skip
STANDARD_TAGS = {
    "tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null", "tag:yaml.org,2002:map",
    "tag:yaml.org,2002:seq", "tag:yaml.org,2002:timestamp",
}  # fmt: skip
YAML_BOOLEANS = {"yes", "no", "on", "off", "true", "false", "y", "n"}
SEXAGESIMAL = re.compile(r"[-+]?[0-9][0-9_]*(:[0-5]?[0-9])+(\.[0-9_]*)?")
SYSTEM_NAME = re.compile(r"[A-Za-z0-9_-]+")
MULTIPLIER_NAME = re.compile(r"lambda_[0-9]+")
BUILTIN_PACKAGE = "holocon.systems"


@dataclass(frozen=True)
class _Context:
    """The file being read (its name and text), for positions in messages; none for a tree built from Python."""

    source: str
    text: str = ""
    located: bool = True  # False for holocon.io.build's trees: their nodes have no marks, messages no positions

    @cached_property
    def _line_starts(self) -> list[int]:
        # Positions are asked for every key, shape and entry: a search, not a count from the start of
        # the text each time (quadratic in a file of many shapes).
        return [0, *(match.end() for match in re.finditer("\n", self.text))]

    def place(self, index: int) -> SourcePosition:
        """The 1-based line and column of a character index into the text."""
        index = max(0, min(index, len(self.text)))
        line = bisect.bisect_right(self._line_starts, index)
        column = index - self._line_starts[line - 1] + 1
        return SourcePosition(self.source, line, column)

    def start(self) -> SourcePosition | None:
        """The top of the file, for what is missing from it."""
        return SourcePosition(self.source, 1, 1) if self.located else None

    def at(self, node: yaml.Node, offset: int = 0) -> SourcePosition | None:
        """Where character `offset` of a scalar's value stands in the file (plain, quoted or block)."""
        mark = node.start_mark
        if mark is None:
            return None
        if not self.text or not isinstance(node, yaml.ScalarNode):
            return SourcePosition(self.source, mark.line + 1, mark.column + 1)
        index = _value_index(node, self.text, offset)
        return self.place(index)

    def error(self, node: yaml.Node, message: str, hint: str | None = None, offset: int = 0) -> SystemFileError:
        return SystemFileError(message, self.at(node, offset), hint)


def _value_index(node: yaml.ScalarNode, text: str, offset: int) -> int:
    """The index in `text` of character `offset` of the node's value.

    The value is aligned with the raw text between the node's marks: equal characters match, a
    folded line break (value space, raw newline and indentation) matches a run of raw white space,
    and raw characters the value does not have (quotes, escapes, indentation) are skipped.
    """
    start, end = node.start_mark.index, node.end_mark.index
    style = getattr(node, "style", None)
    if style in ("'", '"'):
        start += 1
    elif style in ("|", ">"):
        newline = text.find("\n", start, end)
        start = newline + 1 if newline >= 0 else start
    value, raw = node.value, text[start:end]
    where: list[int] = []  # raw index of each value character, as far as needed
    j = 0
    while len(where) <= offset and len(where) < len(value) and j < len(raw):
        char = value[len(where)]
        if raw[j] == char:
            where.append(j)
            j += 1
        elif char in " \n" and raw[j] in " \t\r\n":
            where.append(j)
            while j < len(raw) and raw[j] in " \t\r\n":
                j += 1
        else:
            j += 1
    if offset < len(where):
        return start + where[offset]
    if where and len(where) == len(value):  # just after the value's last character
        return start + where[-1] + 1
    return node.start_mark.index  # alignment lost (escape sequences): the start of the value


# --- YAML nodes ------------------------------------------------------------------------------------


def _decode(data: bytes, source: str) -> str:
    if len(data) > MAX_FILE_BYTES:
        raise SystemFileError(
            f"the file is larger than {MAX_FILE_BYTES // 1024} KiB (limit {MAX_FILE_BYTES} bytes)",
            SourcePosition(source, 1, 1),
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        before = data[: error.start].decode("utf-8")  # valid up to the error
        line = before.count("\n") + 1
        column = len(before) - (before.rfind("\n") + 1) + 1
        raise SystemFileError(
            f"the file is not valid UTF-8 (byte 0x{data[error.start]:02x})",
            SourcePosition(source, line, column),
            "save the file as UTF-8",
        ) from None
    return text.removeprefix("\ufeff")


class _GuardedLoader(yaml.SafeLoader):
    """PyYAML's safe composer, refusing anchors, aliases and deep nesting as each node begins.

    The composer is recursive and PyYAML's scanner spends time in proportion to the open flow
    collections on every token, so the depth is checked before a node is composed: 100,000 '['
    stop at the first one past the limit, in milliseconds, instead of a minute or a RecursionError.
    """

    def __init__(self, text: str, context: _Context) -> None:
        super().__init__(text)
        self.context = context
        self.depth = 0
        self.paths: list[tuple[str, ...]] = [()]  # the key path of each open collection, the innermost last

    def fetch_flow_collection_start(self, TokenClass: type) -> None:
        # The scanner looks ahead up to 1024 characters for each open '[' or '{' before the composer
        # sees it: a flow nest past the limit is refused here, where the scanner's work is still small.
        if self.flow_level >= MAX_YAML_DEPTH:
            self._too_deep(self.index)
        super().fetch_flow_collection_start(TokenClass)

    def _too_deep(self, index: int) -> None:
        raise SystemFileError(
            f"the YAML is nested more than {MAX_YAML_DEPTH} levels deep (limit {MAX_YAML_DEPTH})",
            self.context.place(index),
            "lists and mappings in a system file are at most 5 levels deep",
        )

    def compose_node(self, parent: yaml.Node | None, index: object) -> yaml.Node | None:
        event = self.peek_event()
        # An alias is refused before the composer could expand it ("billion laughs").
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
            raise SystemFileError(
                "YAML anchors and aliases (&name, *name) are not allowed",
                self.context.place(event.start_mark.index),
                "write the value out in full",
            )
        if parent is not None and not isinstance(index, yaml.Node):  # an item or a key: one entry more
            entries = index if isinstance(index, int) else len(parent.value)
            limit, what = _entry_limit(self.paths[-1])
            if entries >= limit:
                raise SystemFileError(
                    f"more than {limit} {what} (limit {limit})", self.context.place(event.start_mark.index),
                    "a system file is meant for a human to read: split the model, or simplify it",
                )
        if not isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            return super().compose_node(parent, index)
        if self.depth >= MAX_YAML_DEPTH:
            self._too_deep(event.start_mark.index)
        key = index.value if isinstance(index, yaml.ScalarNode) else "[]" if isinstance(index, int) else "?"
        self.depth += 1
        self.paths.append((*self.paths[-1], key) if parent is not None else ())
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1
            self.paths.pop()


def _entry_limit(path: tuple[str, ...]) -> tuple[int, str]:
    """The most entries the list or mapping at `path` (its keys from the top) may have, and what they are."""
    if path in ENTRY_LIMITS:
        return ENTRY_LIMITS[path]
    if len(path) == 4 and path[:3] == ("draw", "shapes", "[]") and path[3] in DRAW_SHAPES:
        return MAX_SHAPE_POINTS, f"points in a {path[3]} of 'draw'"
    return MAX_ENTRIES, "entries in a list or mapping"


def _indentation(line: str) -> int:
    """The number of leading spaces and tabs of a line."""
    return len(line) - len(line.lstrip(" \t"))


def _yaml_hint(text: str, index: int, problem: str) -> str | None:
    """What a newcomer likely did for PyYAML's commonest complaints about layout: a tab, or a line indented off."""
    lines = text[:index].split("\n")
    here = lines[-1] + text[index:].split("\n", 1)[0]
    above = next((line for line in reversed(lines[:-1]) if line.strip() and not line.lstrip().startswith("#")), None)
    if "'\\t'" in problem:  # PyYAML quotes the character it found
        return "indent with spaces, not tabs (YAML does not allow tabs in indentation)"
    if above is None:
        return None
    if problem.startswith("mapping values are not allowed"):
        if _indentation(here) > _indentation(above) and not above.rstrip().endswith(":"):
            # PyYAML reads the deeper line as the continuation of the value above, then finds a key in it
            return "this line is indented deeper than the line above it, whose key already has a value: indent it like that key"
        return "a value that holds ': ' must be quoted, or each key goes on its own line"
    if problem.startswith("expected <block end>") and _indentation(here) < _indentation(above):
        return "this line's indentation matches no key above it: indent the keys of one mapping equally"
    return None


def _compose(text: str, context: _Context) -> yaml.Node:
    loader: _GuardedLoader | None = None
    try:
        loader = _GuardedLoader(text, context)  # the reader refuses control characters here
        node = loader.get_single_node()
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        position = context.place(mark.index) if mark else SourcePosition(context.source, 1, 1)
        hint = _yaml_hint(text, mark.index, error.problem or "") if mark else None
        raise SystemFileError(f"invalid YAML: {error.problem or error.context}", position, hint) from None
    except yaml.reader.ReaderError as error:
        raise SystemFileError(
            f"invalid character {chr(error.character)!r} (U+{error.character:04X}) in the file"
            if isinstance(error.character, int) else f"invalid YAML: {error.reason}",
            context.place(error.position), "remove the control character",
        ) from None
    except yaml.YAMLError as error:
        raise SystemFileError(f"invalid YAML: {error}", SourcePosition(context.source, 1, 1)) from None
    finally:
        if loader is not None:
            loader.dispose()
    if node is None:
        raise SystemFileError("the file is empty", SourcePosition(context.source, 1, 1), "a system file is a YAML mapping; see the example in the README")
    _check_tree(node, context)
    if not isinstance(node, yaml.MappingNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else "a single value"
        raise context.error(node, f"the top level of a system file must be a mapping of keys, not {kind}", "start with lines such as 'name: my-system'")
    return node


def _check_tree(node: yaml.Node, context: _Context) -> None:
    """Refuse custom tags (!!python/..., !foo, merge keys) and duplicate keys at every level."""
    stack = [node]
    while stack:
        current = stack.pop()
        if current.tag not in STANDARD_TAGS:
            tag = current.tag.replace("tag:yaml.org,2002:", "!!")
            what = "YAML merge keys (<<) are" if tag == "!!merge" else f"the YAML tag '{tag}' is"
            index = current.start_mark.index
            line_start = context.text.rfind("\n", 0, index) + 1
            bang = context.text.rfind("!", line_start, index + 1)  # a scalar's mark is after its tag
            place = context.place(bang) if bang >= 0 and tag != "!!merge" else context.at(current)
            raise SystemFileError(f"{what} not allowed", place, "system files use plain YAML: remove the tag")
        if isinstance(current, yaml.MappingNode):
            seen: dict[str, yaml.Node] = {}
            for key_node, _ in current.value:
                if isinstance(key_node, yaml.ScalarNode):
                    first = seen.setdefault(key_node.value, key_node)
                    if first is not key_node:
                        raise _duplicate(key_node, first, context)
            stack.extend(part for pair in current.value for part in pair)
        elif isinstance(current, yaml.SequenceNode):
            stack.extend(current.value)


def _duplicate(key_node: yaml.Node, first: yaml.Node, context: _Context, shown: str | None = None) -> SystemFileError:
    one, two = context.at(first), context.at(key_node)
    if one is None or two is None:
        return SystemFileError(f"duplicate key '{shown or key_node.value}'", two, "keep one of them")
    where = (
        f"first at line {one.line}, column {one.column}; again at column {two.column}"
        if one.line == two.line else f"first at line {one.line}, again at line {two.line}"
    )
    return SystemFileError(f"duplicate key '{shown or key_node.value}' ({where})", two, "keep one of them")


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
            raise _duplicate(key_node, seen[key], context)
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


def _refuse_length(text: str, limit: int, node: yaml.Node, context: _Context, what: str) -> None:
    """Refuse a text value longer than `limit` characters, at its first character past the limit."""
    if len(text) > limit:
        raise context.error(node, f"{what} is longer than {limit} characters (limit {limit})", "shorten it", offset=limit)


# --- expressions -----------------------------------------------------------------------------------

def _written_out(expr: sympy.Expr) -> tuple[int, int]:
    """Nodes and depth of an expression as written out (a shared subexpression counts each time it occurs).

    Iterative and memoised over the shared subexpressions: a definition used twice in each of 40
    definitions is 2**40 nodes written out, measured in 40 steps, never by walking them.
    """
    sizes: dict[sympy.Basic, tuple[int, int]] = {}
    stack: list[tuple[sympy.Basic, bool]] = [(expr, False)]
    while stack:
        node, ready = stack.pop()
        if node in sizes:
            continue
        if ready or not node.args:
            parts = [sizes[arg] for arg in node.args]
            sizes[node] = (1 + sum(n for n, _ in parts), 1 + max((d for _, d in parts), default=0))
        else:
            stack.append((node, True))
            stack.extend((arg, False) for arg in node.args if arg not in sizes)
    return sizes[expr]




def _expression(node: yaml.Node, namespace: Namespace, context: _Context, what: str) -> sympy.Expr:
    text = _scalar(node, context, what)
    if _is_null(node) or not text.strip():
        raise context.error(node, f"{what} is empty", "write an expression")
    return _parse_at(text, node, namespace, context, what)


def _parse_at(text: str, node: yaml.Node, namespace: Namespace, context: _Context, what: str, offset: int = 0) -> sympy.Expr:
    """Parse an expression taken from `node` (from character `offset` of its value), errors at their column."""
    if offset == 0 and text == getattr(node, "value", None):
        _refuse_yaml_accidents(text, node, namespace, context, what)
    try:
        return parse_expression(text, namespace)
    except ExpressionError as error:
        raise context.error(node, f"in {what}: {error.message}", error.hint, offset + error.offset) from None


def _refuse_yaml_accidents(text: str, node: yaml.Node, namespace: Namespace, context: _Context, what: str) -> None:
    """Whole scalars YAML 1.1 reads as something else (no -> False, 1:30 -> 90) are errors, said plainly."""
    word = text.strip()
    column = len(text) - len(text.lstrip())
    if not context.located:
        return  # a value from Python was never YAML: its strings mean what they say
    if not isinstance(node, yaml.ScalarNode) or node.style in ("'", '"') or word in namespace.names:
        return  # quoted text, or a name such as a coordinate 'y': the expression parser speaks for itself
    if word.lower() in YAML_BOOLEANS:
        raise context.error(
            node, f"in {what}: '{word}' is not a number or an expression",
            "YAML 1.1 reads it as a boolean; holocon does not: write 0 or 1, or quote the name", column,
        )
    if SEXAGESIMAL.fullmatch(word):
        raise context.error(
            node, f"in {what}: '{word}' is not a number",
            "YAML 1.1 reads it as a base-60 number; holocon does not: write the value as a decimal number", column,
        )
    if word.lower().lstrip("+-") in (".inf", ".nan"):
        raise context.error(node, f"in {what}: '{word}' is not a finite number", "give a finite value", column)


def _constant(node: yaml.Node, context: _Context, what: str, namespace: Namespace | None = None) -> sympy.Expr:
    """A number or constant expression (pi/6, 1e-3), optionally using parameters."""
    try:
        value = _expression(node, namespace or Namespace({}), context, what)
    except SystemFileError as error:
        if namespace is not None or "unknown name" not in error.message:
            raise
        # no name can be declared for a constant (a parameter named t is refused): say what the value may hold
        hint = f"{what} must be a number or a constant expression such as pi/6, without names"
        if "'t'" in error.message:
            hint += "; what changes in time belongs in the Lagrangian or the forces"
        raise SystemFileError(error.message, error.position, hint) from None
    if not value.is_number and namespace is None:
        raise context.error(node, f"{what} must be a number or a constant expression such as pi/6")
    if value.is_number:
        try:
            number = complex(value.evalf(30))
        except (TypeError, ValueError, OverflowError):
            raise context.error(node, f"{what} is not a real number") from None
        if number.imag != 0 or value.is_real is False:
            raise context.error(node, f"{what} is not a real number")
        if not math.isfinite(number.real):
            raise context.error(node, f"{what} is too large: it is not a finite floating-point number")
    return value


# --- the system ------------------------------------------------------------------------------------


class _Reader:
    """Reads the top-level mapping key by key, building the namespace as it goes."""

    def __init__(self, root: yaml.MappingNode, context: _Context) -> None:
        self.context = context
        self.values: dict[str, yaml.Node] = {}
        self.positions: dict[str, SourcePosition | None] = {"": context.start()}
        for key, key_node, value_node in _items(root, context, "the system"):
            if key not in KEYS:
                raise context.error(
                    key_node, f"unknown key '{key}'", did_you_mean(key, KEYS) or "known keys: " + ", ".join(KEYS)
                )
            self.values[key] = value_node
            self.positions[key] = context.at(key_node)
        self.names: dict[str, sympy.Expr] = {}
        self.kinds: dict[str, str] = {}
        self.declared: dict[str, SourcePosition | None] = {}
        self.velocities: dict[str, sympy.Expr] = {}  # the coordinates' dot(q)
        self.accelerations: dict[str, sympy.Expr] = {}  # the coordinates' ddot(q)
        self.rates: _Rates | None = None  # the definitions' dot() and ddot(), set by _read_definitions
        self.units: dict[str, Unit] = {}  # name -> its declared unit (`unit:` of a parameter, the `units:` mapping)
        self.unit_nodes: dict[str, yaml.Node] = {}  # name -> the node that declared its unit
        self.mu_unit: tuple[Unit, yaml.Node] | None = None  # the unit `mu: {value, unit}` was given in
        self.expressions: dict[str, tuple[yaml.Node, str, int]] = {}  # key -> (node, text, offset) for the unit check

    def node(self, key: str) -> yaml.Node | None:
        return self.values.get(key)

    def require(self, key: str, hint: str) -> yaml.Node:
        if key not in self.values:
            raise SystemFileError(f"missing required key '{key}'", self.context.start(), hint)
        return self.values[key]

    def text(self, key: str, default: str = "") -> str:
        node = self.node(key)
        return default if node is None or _is_null(node) else _scalar(node, self.context, f"'{key}'")

    def namespace(self) -> Namespace:
        if self.rates is None:
            return Namespace(dict(self.names), dict(self.velocities), dict(self.accelerations), dict(self.kinds))
        defined = tuple(self.rates.values)  # those read so far: a definition may not use a later one's rate
        return Namespace(
            dict(self.names), _RateView(self.velocities, self.rates, 1, defined),
            _RateView(self.accelerations, self.rates, 2, defined), dict(self.kinds),
        )

    def declare(self, name: str, node: yaml.Node, kind: str, reserved: set[str]) -> None:
        context = self.context
        problem = _name_problem(name)
        if problem:
            raise context.error(
                node, f"'{name}' is not a valid {kind} name: {problem}",
                "use an ASCII identifier: letters, digits and _, not starting with a digit or _, not a Python keyword",
            )
        role = _reserved_role(name, reserved)
        if role:
            raise context.error(node, f"'{name}' is reserved ({role}) and cannot be a {kind}", "choose another name")
        if name in self.declared:
            first = self.declared[name]
            where = f" at line {first.line}" if first is not None else ""
            raise context.error(node, f"'{name}' is declared twice (first as {self.kinds[name]}{where})", "rename one of them")
        self.declared[name] = context.at(node)
        self.kinds[name] = {"coordinate": "a coordinate", "parameter": "a parameter", "definition": "a definition"}[kind]


def _name_problem(name: str) -> str | None:
    """Why `name` is not a valid name, or None."""
    if is_valid_name(name):
        return None
    if not name:
        return "it is empty"
    if not name.isascii():
        # Python itself would accept many of these and fold some (NFKC: U+FB01 'fi') into ASCII names.
        char = next(c for c in name if not c.isascii())
        return f"non-ASCII character {char!r} (U+{ord(char):04X})"
    if keyword.iskeyword(name):
        return "it is a Python keyword"
    if name.startswith("_"):
        return "it starts with '_'"
    if len(name) > MAX_NAME_LENGTH:
        return f"it is longer than {MAX_NAME_LENGTH} characters (limit {MAX_NAME_LENGTH})"
    return "names are letters, digits and _, not starting with a digit"


def _reserved_role(name: str, reserved: set[str]) -> str | None:
    """What a reserved name already means, or None."""
    if name in FUNCTIONS or name in DERIVATIVE_FUNCTIONS:
        return "a function of the expression language"
    if name in CONSTANTS:
        return "a constant of the expression language"
    if name == "mu":
        return "the time parameter mu"
    if MULTIPLIER_NAME.fullmatch(name):
        return "the name of a Lagrange multiplier"
    if name in reserved:
        return "the time variable"
    return None


def load_system_text(text: str | bytes, source: str = "<string>") -> System:
    """Parse and validate the text of a system file."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    decoded = _decode(data, source)
    context = _Context(source, decoded)
    return _build_system(_Reader(_compose(decoded, context), context), decoded)


def validate_tree(root: yaml.Node, source: str) -> System:
    """The loader's validation, with its messages, on a tree built without a file (holocon.io.build); no positions.

    YAML reading ends with a tree of nodes (text, lists and mappings; marks give positions). Everything after
    that is this validation, which a tree from Python arguments (yaml's node classes as plain records, no
    marks) goes through unchanged: the same checks, the same messages, without file:line:column.
    """
    context = _Context(source, located=False)
    _check_entries(root, context)
    return _build_system(_Reader(root, context), "")


def _check_entries(root: yaml.Node, context: _Context) -> None:
    """The entry limits _GuardedLoader applies while it composes a file, for a tree that was never composed."""
    stack: list[tuple[yaml.Node, tuple[str, ...]]] = [(root, ())]
    while stack:
        node, path = stack.pop()
        if isinstance(node, yaml.SequenceNode):
            children = [(child, (*path, "[]")) for child in node.value]
        elif isinstance(node, yaml.MappingNode):
            children = [(value, (*path, getattr(key, "value", "?"))) for key, value in node.value]
        else:
            continue
        limit, what = _entry_limit(path)
        if len(children) > limit:
            raise SystemFileError(
                f"more than {limit} {what} (limit {limit})", context.start(),
                "a system file is meant for a human to read: split the model, or simplify it",
            )
        stack.extend(children)


def load_system(path: str | Path) -> System:
    """Read and validate a system file (a path, or the name of a built-in system)."""
    resolved = resolve_system_path(path)
    try:
        with Path(resolved).open("rb") as stream:
            data = stream.read(MAX_FILE_BYTES + 1)  # never more: a huge file is refused, not read whole
    except OSError as error:
        raise SystemFileError(f"cannot read the file: {error.strerror}", None) from None
    return load_system_text(data, str(path))


def as_system(system_or_name: System | str | Path) -> System:
    """A System as given, or the system a path or built-in name holds (derive and solve accept either)."""
    return system_or_name if isinstance(system_or_name, System) else load_system(system_or_name)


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
    _refuse_length(name, MAX_SYSTEM_NAME_LENGTH, name_node, context, "'name'")
    if not SYSTEM_NAME.fullmatch(name):
        raise context.error(name_node, f"{one_line(repr(name))} is not a valid system name", "use letters, digits, - and _")

    for key, limit in (("title", MAX_TITLE_LENGTH), ("description", MAX_DESCRIPTION_LENGTH)):
        # Checked before anything else is read: these texts go to every report, plot and export.
        _refuse_length(reader.text(key), limit, reader.values.get(key, name_node), context, f"'{key}'")
    time_name = reader.text("time", "t").strip()
    time_node = reader.node("time")
    reserved = {"mu", *DERIVATIVE_FUNCTIONS, *FUNCTIONS, *CONSTANTS}
    if time_node is not None:
        why = _name_problem(time_name) or _reserved_role(time_name, reserved)
        if why:
            raise context.error(time_node, f"'{time_name}' cannot be the time variable: {why}", "use an identifier such as t or tau")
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
    derivative = lambda expr: total_derivative(expr, time, coordinates, velocities, accelerations)
    definitions = _read_definitions(reader, reserved, derivative)

    parameters = _read_units(reader, time_name, coordinates, parameters, definitions)
    mu_value = _read_mu(reader, time_name)

    kinetic, potential, lagrangian0 = _read_energy(reader, accelerations)
    constraints = _read_constraints(reader, coordinates, velocities, accelerations)
    forces = _read_forces(reader, coordinates, accelerations)
    independent = _read_independent(reader, coordinates, len(constraints))
    initial = _read_initial(reader, coordinates, parameters)
    drawing = _read_drawing(reader, velocities)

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
        positions=frozen_mapping({key: place for key, place in reader.positions.items() if place is not None}),
        text=text,
        drawing=drawing,
        **_unit_fields(reader, time_name, coordinates, parameters, definitions),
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
                    _refuse_length(description, MAX_PARAMETER_DESCRIPTION_LENGTH, field_value, context, f"the description of parameter '{name}'")
                elif field_name == "unit":
                    reader.units[name] = _unit(field_value, context, f"the unit of parameter '{name}'")
                    reader.unit_nodes[name] = field_value
                    reader.positions[f"units.{name}"] = context.at(field_value)
                else:
                    raise context.error(
                        field_key, f"unknown key '{field_name}' in parameter '{name}'",
                        did_you_mean(field_name, ["value", "description", "unit"]) or "a parameter has 'value', 'unit' and 'description'",
                    )
        elif _is_null(value_node):
            value_expr = None
        value = None
        if value_expr is not None:
            value = float(_constant(value_expr, context, f"the value of parameter '{name}'"))
        symbol = sympy.Symbol(name, real=True)
        reader.names[name] = symbol
        parameters.append(Parameter(name, symbol, value, description, reader.units[name].text if name in reader.units else ""))
    return tuple(parameters)


def _unit(node: yaml.Node, context: _Context, what: str) -> Unit:
    """A unit written in the file (kg, m/s^2, 1), errors at their column."""
    text = _scalar(node, context, what)
    if _is_null(node) or not text.strip():
        raise context.error(node, f"{what} is empty", "write a unit such as kg or m/s^2, or 1 for none")
    try:
        return parse_unit(text)
    except ExpressionError as error:
        raise context.error(node, f"in {what}: {error.message}", error.hint, error.offset) from None


def _read_units(
    reader: _Reader, time_name: str, coordinates: tuple[sympy.Symbol, ...], parameters: tuple[Parameter, ...],
    definitions: tuple[tuple[str, sympy.Expr], ...],
) -> tuple[Parameter, ...]:
    """The top-level `units:` mapping (time, coordinates, definitions, parameters); the parameters with their units."""
    context = reader.context
    node = reader.node("units")
    if node is None or _is_null(node):
        return parameters
    allowed = [time_name, *(q.name for q in coordinates), *(p.name for p in parameters), *(name for name, _ in definitions)]
    for name, key_node, value_node in _items(node, context, "'units'"):
        name = name.strip()
        if name not in allowed:
            if name == "mu":
                raise context.error(key_node, "'units' names 'mu', whose unit is given with its value", "write for example 'mu: {value: 0.1, unit: 1/s}'")
            raise context.error(
                key_node, f"'units' names '{name}', which is not the time, a coordinate, a parameter or a definition",
                derivative_hint(name, [q.name for q in coordinates], []) or did_you_mean(name, allowed),
            )
        if name in reader.units:
            first = context.at(reader.unit_nodes[name])
            where = f" (first at line {first.line})" if first is not None else ""
            raise context.error(key_node, f"'{name}' is given a unit twice{where}", "keep one of them")
        reader.units[name] = _unit(value_node, context, f"the unit of '{name}'")
        reader.unit_nodes[name] = value_node
        reader.positions[f"units.{name}"] = context.at(value_node)
    return tuple(
        replace(parameter, unit=reader.units[parameter.name].text) if parameter.name in reader.units and not parameter.unit else parameter
        for parameter in parameters
    )


def _read_mu(reader: _Reader, time_name: str) -> float:
    """mu's value, a number or {value, unit} (a unit of 1/time, converted to 1/[t])."""
    context = reader.context
    node = reader.node("mu")
    if node is None:
        return 0.0
    if not isinstance(node, yaml.MappingNode):
        return float(_constant(node, context, "'mu'"))
    value_node = unit_node = None
    for key, key_node, field in _items(node, context, "'mu'"):
        if key == "value":
            value_node = field
        elif key == "unit":
            unit_node = field
        else:
            raise context.error(key_node, f"unknown key '{key}' in 'mu'", did_you_mean(key, ["value", "unit"]) or "'mu' has 'value' and 'unit'")
    if value_node is None:
        raise context.error(node, "'mu' has no 'value'", "write for example 'mu: {value: 0.1, unit: 1/s}'")
    value = float(_constant(value_node, context, "'mu'"))
    if unit_node is None:
        return value
    unit = _unit(unit_node, context, "the unit of 'mu'")
    time_unit = reader.units.get(time_name) or parse_unit("s")
    expected = time_unit ** -1
    if unit.dimension != expected.dimension:
        from holocon.io.units import dimension_name

        raise context.error(
            unit_node, f"the unit of 'mu' is {unit.text}, of dimension {dimension_name(unit)}; mu has dimension 1/time ({expected.text})",
            "mu is a rate: give it in 1/s, 1/min, Hz, ...",
        )
    reader.mu_unit = (unit, unit_node)
    return value * (unit / expected).scale


def _unit_fields(
    reader: _Reader, time_name: str, coordinates: tuple[sympy.Symbol, ...], parameters: tuple[Parameter, ...],
    definitions: tuple[tuple[str, sympy.Expr], ...],
) -> dict[str, object]:
    """System.units and System.warnings: none at all when the file gives no unit; else checked (holocon.io.dimensions)."""
    if not reader.units and reader.mu_unit is None:
        return {}
    from holocon.io.dimensions import check_units

    return check_units(reader, time_name, coordinates, parameters, definitions)


class _Rates:
    """The definitions' rates dot(d) and ddot(d), each differentiated when an expression first uses it.

    Most are never used (a rotating frame's u, v, the crank pin's xp, yp inside other definitions): sympy.diff of
    each definition, twice, was most of loading a file with definitions.
    """

    def __init__(self, derivative: Callable[[sympy.Expr], sympy.Expr]) -> None:
        self.derivative = derivative
        self.values: dict[str, sympy.Expr] = {}  # name -> the definition's expression, in reading order
        self.known: dict[tuple[str, int], sympy.Expr] = {}  # (name, order) -> its rate, once computed

    def rate(self, name: str, order: int) -> sympy.Expr:
        """d/dt (order 1) or d^2/dt^2 (order 2) of one definition along the motion."""
        key = (name, order)
        if key not in self.known:
            inner = self.values[name] if order == 1 else self.rate(name, order - 1)
            self.known[key] = self.derivative(inner)
        return self.known[key]


class _RateView(Mapping[str, sympy.Expr]):
    """A namespace's dot() (order 1) or ddot() (order 2) table: the coordinates' symbols, then the definitions' rates."""

    def __init__(self, coordinates: Mapping[str, sympy.Expr], rates: _Rates, order: int, defined: tuple[str, ...]) -> None:
        self.coordinates, self.rates, self.order = dict(coordinates), rates, order
        self.defined = frozenset(defined)
        self.names = (*self.coordinates, *(name for name in defined if name not in self.coordinates))

    def __getitem__(self, name: str) -> sympy.Expr:
        if name in self.coordinates:
            return self.coordinates[name]
        if name in self.defined:
            return self.rates.rate(name, self.order)
        raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self.coordinates or name in self.defined


def _read_definitions(
    reader: _Reader, reserved: set[str], derivative: Callable[[sympy.Expr], sympy.Expr]
) -> tuple[tuple[str, sympy.Expr], ...]:
    context = reader.context
    node = reader.node("definitions")
    if node is None or _is_null(node):
        return ()
    reader.rates = _Rates(derivative)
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
        # Measured before it is differentiated below. With these limits, every expression that uses
        # definitions stays within MAX_DEPTH + MAX_DEFINITION_DEPTH levels, far from Python's recursion limit.
        nodes, depth = _written_out(value)
        if nodes > MAX_DEFINITION_NODES or depth > MAX_DEFINITION_DEPTH:
            size = (
                f"more than {MAX_DEFINITION_NODES} nodes (limit {MAX_DEFINITION_NODES})" if nodes > MAX_DEFINITION_NODES
                else f"nested more than {MAX_DEFINITION_DEPTH} levels deep (limit {MAX_DEFINITION_DEPTH})"
            )
            raise context.error(
                value_node, f"definition '{name}', with the definitions it uses written out, is {size}",
                "definitions are substituted where they are used: build it from fewer or smaller ones",
            )
        reader.names[name] = value
        reader.rates.values[name] = value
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
            "missing required key 'kinetic' (or 'lagrangian')", context.start(),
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


def _split_equation(text: str, node: yaml.Node, context: _Context, what: str = "the constraint") -> tuple[str, str | None, int]:
    try:
        return split_equation(text, what)
    except ExpressionError as error:  # inequalities, '==' and a second '=', at their column
        raise context.error(node, error.message, error.hint, error.offset) from None


def _read_constraints(
    reader: _Reader, coordinates: tuple[sympy.Symbol, ...], velocities: tuple[sympy.Symbol, ...], accelerations: tuple[sympy.Symbol, ...]
) -> tuple[sympy.Expr, ...]:
    context = reader.context
    node = reader.node("constraints")
    if node is None or _is_null(node):
        return ()
    namespace = reader.namespace()
    constraints = []
    entries = _sequence(node, context, "'constraints'")
    n, m = len(coordinates), len(entries)
    if m > n:
        # At most n constraints can be independent. n independent ones (m == n) are refused by the
        # derivation, which first names any redundant or contradictory one. Counted before any is read.
        raise context.error(
            entries[n], f"{m} constraints for {counted(n, 'coordinate')}: more constraints than coordinates",
            f"at most {counted(n - 1, 'independent constraint')} can leave some motion; remove the redundant or contradictory ones",
        )
    for index, entry in enumerate(entries):
        what = f"constraint {index + 1}"
        reader.positions[f"constraints.{index}"] = context.at(entry)
        if isinstance(entry, yaml.MappingNode):
            raise context.error(entry, f"{what} is a mapping (key: value), not an equation", "write it as '- lhs = rhs' (with '=', not ':')")
        text = _scalar(entry, context, what)
        if _is_null(entry) or not text.strip():
            raise context.error(entry, f"{what} is empty")
        lhs_text, rhs_text, rhs_offset = _split_equation(text, entry, context, what)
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
            raise context.error(key_node, f"'forces' names '{name}', which is not a coordinate", did_you_mean(name, list(forces)))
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
            raise context.error(entry, f"'{name}' in 'independent' is not a coordinate", did_you_mean(name, list(by_name)))
        if by_name[name] in chosen:
            raise context.error(entry, f"'{name}' is listed twice in 'independent'")
        chosen.append(by_name[name])
    expected = len(coordinates) - constraint_count
    if len(chosen) != expected:
        raise context.error(
            node, f"'independent' lists {counted(len(chosen), 'coordinate')}; {counted(len(coordinates), 'coordinate')} with"
            f" {counted(constraint_count, 'constraint')} leave {expected}",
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
    initial: dict[str, sympy.Expr] = {}
    seen: dict[str, yaml.Node] = {}
    for key, key_node, value_node in _items(node, context, "'initial'"):
        normalized = key.replace(" ", "")
        if normalized in initial:
            raise _duplicate(key_node, seen[normalized], context, normalized)
        seen[normalized] = key_node
        if normalized not in allowed:
            raise context.error(
                key_node, f"'initial' names '{key}', which is not a coordinate or its velocity",
                derivative_hint(normalized, [q.name for q in coordinates], [])
                or did_you_mean(normalized, allowed) or "use 'q' or 'dot(q)'",
            )
        reader.positions[f"initial.{normalized}"] = context.at(key_node)
        initial[normalized] = _constant(value_node, context, f"the initial value of '{key}'", namespace)
    return initial



# --- draw: --------------------------------------------------------------------------------------------

DRAW_KEYS = ("points", "shapes", "view")
VIEW_KEYS = ("follow", "width", "height")
# shape kind -> (fewest points, most points or None for no limit, what it is for the messages)
DRAW_SHAPES: dict[str, tuple[int, int | None, str]] = {
    "rod": (2, 2, "a rod joins 2 points"),
    "spring": (2, 2, "a spring joins 2 points"),
    "line": (2, 2, "a line (ground, incline or wire, drawn across the whole view) passes through 2 points"),
    "string": (2, None, "a string runs through 2 or more points"),
    "path": (2, None, "a path (a fixed outline: wall, cone, rail) runs through 2 or more points"),
    "mass": (1, None, "a mass is drawn at 1 or more points"),
    "trace": (1, None, "a trace follows the path of 1 or more points"),
    "circle": (1, 1, "a circle (a disk, filled) is drawn around 1 centre point"),
    "ring": (1, 1, "a ring (a hoop, not filled) is drawn around 1 centre point"),
    "rectangle": (1, 1, "a rectangle (a block) is drawn around 1 centre point"),
    "curve": (2, 2, "a curve is [x, y], 2 expressions of its parameter s"),
}
CIRCLE_KEYS = ("radius", "angle")
# the keys a shape takes beside its kind, by kind (the other kinds take none)
SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "circle": CIRCLE_KEYS, "ring": CIRCLE_KEYS, "rectangle": ("width", "height", "angle"), "curve": ("s", "samples"),
}
CURVE_PARAMETER = "s"  # the name of a curve's parameter in its expressions
CURVE_SAMPLES = 100  # points drawn along a curve unless its 'samples' says otherwise
MAX_CURVE_SAMPLES = 1000


def _read_drawing(reader: _Reader, velocities: tuple[sympy.Symbol, ...]) -> Drawing | None:
    """The optional `draw:` key: points as expressions of coordinates, parameters and time, and shapes through them."""
    context = reader.context
    node = reader.node("draw")
    if node is None or _is_null(node):
        return None
    namespace = reader.namespace()

    def expression(value_node: yaml.Node, what: str) -> sympy.Expr:
        value = _expression(value_node, namespace, context, what)
        if value.has(*velocities):
            raise context.error(value_node, f"{what} contains a velocity", "a drawing is made of positions: coordinates, parameters and time")
        return value

    parts: dict[str, tuple[yaml.Node, yaml.Node]] = {}
    for key, key_node, value_node in _items(node, context, "'draw'"):
        if key not in DRAW_KEYS:
            raise context.error(key_node, f"unknown key '{key}' in 'draw'", did_you_mean(key, DRAW_KEYS) or "'draw' has 'points', 'shapes' and 'view'")
        parts[key] = (key_node, value_node)
        reader.positions[f"draw.{key}"] = context.at(key_node)
    if "points" not in parts:
        raise context.error(node, "'draw' has no 'points'", "name the points to draw, for example 'points: {pivot: [0, 0], bob: [x, y]}'")

    points = []
    for name, key_node, value_node in _items(parts["points"][1], context, "'points' of 'draw'"):
        problem = _name_problem(name)
        if problem:
            raise context.error(key_node, f"'{name}' is not a valid point name: {problem}", "use an ASCII identifier such as bob or pivot")
        what = f"point '{name}'"
        if not isinstance(value_node, yaml.SequenceNode) or len(value_node.value) != 2:
            got = f"a list of {len(value_node.value)}" if isinstance(value_node, yaml.SequenceNode) else "a single value" if isinstance(value_node, yaml.ScalarNode) else "a mapping"
            raise context.error(value_node, f"{what} must be [x, y] (2 expressions), not {got}", "project a point in space onto the drawing's plane, for example [x, z]")
        x_node, y_node = value_node.value
        points.append((name, expression(x_node, f"the x of {what}"), expression(y_node, f"the y of {what}")))
        reader.positions[f"draw.points.{name}"] = context.at(key_node)
    names = [name for name, _, _ in points]

    def point(value_node: yaml.Node, what: str) -> str:
        name = _scalar(value_node, context, what).strip()
        if name not in names:
            raise context.error(value_node, f"{what} names '{name}', which is not a point of 'draw'", did_you_mean(name, names) or "points: " + ", ".join(names))
        return name

    shapes = []
    shapes_node = parts.get("shapes", (None, None))[1]
    entries = [] if shapes_node is None or _is_null(shapes_node) else _sequence(shapes_node, context, "'shapes' of 'draw'")
    drawn = 0  # points named by the shapes so far
    for index, entry in enumerate(entries):
        if not isinstance(entry, yaml.MappingNode):
            raise context.error(entry, f"shape {index + 1} of 'draw' must be a mapping such as '{{rod: [pivot, bob]}}'", "kinds: " + ", ".join(DRAW_SHAPES))
        items = _items(entry, context, f"shape {index + 1} of 'draw'")
        kinds = [(key, key_node, value_node) for key, key_node, value_node in items if key in DRAW_SHAPES]
        if len(kinds) != 1:
            options = {key for keys in SHAPE_KEYS.values() for key in keys}
            unknown = next((key_node for key, key_node, _ in items if key not in DRAW_SHAPES and key not in options), None)
            if unknown is not None:
                raise context.error(unknown, f"unknown shape '{unknown.value}' in 'draw'", did_you_mean(unknown.value, list(DRAW_SHAPES)) or "kinds: " + ", ".join(DRAW_SHAPES))
            message = f"shape {index + 1} of 'draw' has " + ("no kind" if not kinds else f"{len(kinds)} kinds ({', '.join(k for k, _, _ in kinds)})")
            raise context.error(entry, message, "give exactly one of " + ", ".join(DRAW_SHAPES))
        kind, kind_node, value_node = kinds[0]
        fewest, most, meaning = DRAW_SHAPES[kind]
        options = {key: (key_node, value) for key, key_node, value in items if key != kind}
        allowed = SHAPE_KEYS.get(kind, ())
        for key, (key_node, _) in options.items():
            if key not in allowed:
                listed = ", ".join(f"'{name}'" for name in allowed[:-1]) + f" and '{allowed[-1]}'" if allowed else ""
                hint = did_you_mean(key, list(allowed)) or (f"a {kind} has {listed}" if allowed else f"a {kind} takes no other keys")
                raise context.error(key_node, f"unknown key '{key}' in a {kind} of 'draw'", hint)
        if kind == "curve":
            reader.positions[f"draw.shapes.{index}"] = context.at(entry)
            shapes.append(_read_curve(reader, value_node, kind_node, options, expression))
            continue
        members = [value_node] if isinstance(value_node, yaml.ScalarNode) and not _is_null(value_node) else _sequence(value_node, context, f"the points of a {kind}")
        if drawn + len(members) > MAX_DRAWN_POINTS:
            raise context.error(
                members[MAX_DRAWN_POINTS - drawn], f"the shapes of 'draw' name more than {MAX_DRAWN_POINTS} points together (limit {MAX_DRAWN_POINTS})",
                "each named point is drawn on every frame: draw fewer shapes, or shapes through fewer points",
            )
        drawn += len(members)
        if len(members) < fewest or (most is not None and len(members) > most):
            raise context.error(value_node, f"a {kind} of 'draw' names {len(members)} point{'s' if len(members) != 1 else ''}: {meaning}", f"for example {_shape_example(kind)}")
        members_names = tuple(point(member, f"a {kind} of 'draw'") for member in members)
        sizes: dict[str, sympy.Expr] = {}
        for key in [key for key in allowed if key != "angle"]:  # required: a circle's radius, a rectangle's width and height
            if key not in options:
                raise context.error(kind_node, f"a {kind} of 'draw' needs a '{key}'", f"for example {_shape_example(kind)}")
            sizes[key] = expression(options[key][1], f"the {key} of a {kind}")
        angle = expression(options["angle"][1], f"the angle of a {kind}") if "angle" in options else None
        reader.positions[f"draw.shapes.{index}"] = context.at(entry)
        shapes.append(Shape(kind, members_names, sizes.get("radius"), angle, width=sizes.get("width"), height=sizes.get("height")))

    follow = width = height = None
    view_node = parts.get("view", (None, None))[1]
    if view_node is not None and not _is_null(view_node):
        view = {key: (key_node, value) for key, key_node, value in _items(view_node, context, "'view' of 'draw'")}
        for key, (key_node, _) in view.items():
            if key not in VIEW_KEYS:
                raise context.error(key_node, f"unknown key '{key}' in 'view' of 'draw'", did_you_mean(key, VIEW_KEYS) or "'view' has 'follow', 'width' and 'height'")
        if "follow" in view:
            follow = point(view["follow"][1], "'follow' of 'view'")
            if "width" not in view:
                raise context.error(view["follow"][0], "a view that follows a point needs a 'width'", "for example 'view: {follow: centre, width: 4}'")
        for key in ("width", "height"):
            if key in view:
                value = expression(view[key][1], f"the {key} of 'view'")
                if value.free_symbols - {reader.names[name] for name, kind in reader.kinds.items() if kind == "a parameter"}:
                    raise context.error(view[key][1], f"the {key} of 'view' must be a constant (numbers and parameters)", "the view keeps its size during the motion")
                width, height = (value, height) if key == "width" else (width, value)
    return Drawing(tuple(points), tuple(shapes), follow, width, height)


def _read_curve(
    reader: _Reader, value_node: yaml.Node, kind_node: yaml.Node, options: dict[str, tuple[yaml.Node, yaml.Node]],
    expression: Callable[[yaml.Node, str], sympy.Expr],
) -> Shape:
    """A curve of 'draw': [x, y] as expressions of its parameter s (and of everything a point may use), s over a range."""
    context = reader.context
    example = f"for example {_shape_example('curve')}"
    if not isinstance(value_node, yaml.SequenceNode) or len(value_node.value) != 2:
        got = f"a list of {len(value_node.value)}" if isinstance(value_node, yaml.SequenceNode) else "a single value" if isinstance(value_node, yaml.ScalarNode) else "a mapping"
        raise context.error(value_node, f"a curve of 'draw' must be [x, y] (2 expressions of s), not {got}", example)
    if "s" not in options:
        raise context.error(kind_node, "a curve of 'draw' needs 's', the range of its parameter", example)
    key_node, range_node = options["s"]
    if CURVE_PARAMETER in reader.names:
        raise context.error(
            key_node, f"a curve's parameter is '{CURVE_PARAMETER}', which is also {reader.kinds.get(CURVE_PARAMETER, 'a name')} of the system",
            f"rename the system's '{CURVE_PARAMETER}': in a curve's expressions '{CURVE_PARAMETER}' is the curve's parameter",
        )
    if not isinstance(range_node, yaml.SequenceNode) or len(range_node.value) != 2:
        got = f"a list of {len(range_node.value)}" if isinstance(range_node, yaml.SequenceNode) else "a single value" if isinstance(range_node, yaml.ScalarNode) else "a mapping"
        raise context.error(range_node, f"the range 's' of a curve must be [from, to] (2 expressions), not {got}", example)
    start, stop = (expression(node, f"the {end} of the range of a curve") for node, end in zip(range_node.value, ("start", "end")))
    along = sympy.Symbol(CURVE_PARAMETER, real=True)
    namespace = reader.namespace()
    inner = Namespace({**namespace.names, CURVE_PARAMETER: along}, namespace.velocities, namespace.accelerations,
                      {**namespace.kinds, CURVE_PARAMETER: "the curve's parameter"})
    x, y = (_expression(node, inner, context, f"the {axis} of a curve") for node, axis in zip(value_node.value, "xy"))
    velocities = set(namespace.velocities.values())
    for node, part, axis in zip(value_node.value, (x, y), "xy"):
        if part.has(*velocities):
            raise context.error(node, f"the {axis} of a curve contains a velocity", "a drawing is made of positions: coordinates, parameters and time")
    samples = CURVE_SAMPLES
    if "samples" in options:
        samples_node = options["samples"][1]
        text = _scalar(samples_node, context, "the samples of a curve").strip()
        if not text.isdigit() or not 2 <= int(text) <= MAX_CURVE_SAMPLES:
            raise context.error(
                samples_node, f"the samples of a curve must be a whole number from 2 to {MAX_CURVE_SAMPLES}, not '{text}'",
                f"the points drawn along the curve (default {CURVE_SAMPLES})",
            )
        samples = int(text)
    return Shape("curve", (), curve=(x, y), along=along, span=(start, stop), samples=samples)


def _shape_example(kind: str) -> str:
    return {
        "rod": "'- rod: [pivot, bob]'", "spring": "'- spring: [wall, block]'", "line": "'- line: [top, foot]'",
        "string": "'- string: [left, pulley, right]'", "path": "'- path: [rim_left, vertex, rim_right]'", "mass": "'- mass: bob' or '- mass: [bob1, bob2]'",
        "trace": "'- trace: bob'", "circle": "'- {circle: centre, radius: R, angle: -theta}'",
        "ring": "'- {ring: centre, radius: R, angle: -theta}'",
        "rectangle": "'- {rectangle: block, width: 2*a, height: a, angle: theta}'",
        "curve": "'- {curve: [a*cos(s), b*sin(s)], s: [0, 2*pi]}'",
    }[kind]
