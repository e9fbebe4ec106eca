"""The loader through the library API: what a valid file becomes, and where each error points."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy
from conftest import PENDULUM_TEXT, SYSTEM_FILES, SYSTEM_IDS

from holocon.errors import SystemFileError
from holocon.io.load import MAX_FILE_BYTES, builtin_systems, load_system, load_system_text

BASE = PENDULUM_TEXT


def error_of(text: str | bytes) -> SystemFileError:
    with pytest.raises(SystemFileError) as caught:
        load_system_text(text, "f.yaml")
    return caught.value


def where(text: str | bytes) -> tuple[int, int, str]:
    error = error_of(text)
    assert error.position is not None and error.position.file == "f.yaml"
    return error.position.line, error.position.column, error.message


@pytest.mark.parametrize("path", SYSTEM_FILES, ids=SYSTEM_IDS)
def test_shipped_systems_load(path: Path) -> None:
    system = load_system(path)
    assert system.coordinates and system.lagrangian0 != 0
    assert len(system.constraints) < len(system.coordinates)


def test_builtin_names_resolve() -> None:
    assert "disk" in builtin_systems()
    assert load_system("disk").name == "disk-on-incline"


def test_a_valid_file_becomes_a_system() -> None:
    system = load_system_text(BASE + "initial:\n  x: 1e-3\n  dot( y ): 2.5E+2\n", "f.yaml")
    x, y = system.coordinates
    assert [p.value for p in system.parameters] == [1.0, 9.81]
    assert system.constraints == (x**2 + y**2 - 1,)
    assert dict(system.initial) == {"x": sympy.Rational(1, 1000), "dot(y)": sympy.Integer(250)}
    assert str(system.position("constraints.0")) == "f.yaml:9:5"
    assert str(system.position("parameters.g")) == "f.yaml:5:3"


@pytest.mark.parametrize(
    ("value", "expected"),
    [("1e-3", 0.001), ("2.5E+2", 250.0), ("'1e-3'", 0.001), ("pi/6", 0.5235987755982988), ("-2", -2.0), ("7", 7.0)],
)
def test_numbers_are_read_as_people_mean_them(value: str, expected: float) -> None:
    """PyYAML alone reads 1e-3 as a string; here it is a number."""
    system = load_system_text(BASE.replace("  m: 1.0", f"  m: {value}"), "f.yaml")
    assert system.parameters[0].value == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("no", "'no' is not a number or an expression"),
        ("yes", "'yes' is not a number or an expression"),
        ("off", "'off' is not a number or an expression"),
        ("1:30", "'1:30' is not a number"),
        ("012", "numbers cannot have leading zeros"),
        ("0o17", "'0o17' is not a decimal number"),
        ("1e999", "out of range"),
        (".nan", "'.nan' is not a finite number"),
        ("exp(1000)", "not a finite floating-point number"),
        ("acos(2)", "is not a real number"),
        ("x", "unknown name 'x'"),
    ],
)
def test_yaml_accidents_and_bad_numbers_are_errors(value: str, message: str) -> None:
    line, column, text = where(BASE.replace("  m: 1.0", f"  m: {value}"))
    assert (line, column) == (4, 6)
    assert message in text


def test_y_and_n_stay_names() -> None:
    """YAML 1.1 would read the coordinate names y and n as booleans."""
    system = load_system_text(BASE.replace("[x, y]", "[n, y]").replace("dot(x)", "dot(n)").replace("x**2", "n**2"), "f.yaml")
    assert [q.name for q in system.coordinates] == ["n", "y"]
    assert load_system_text(BASE.replace("potential: m*g*y", "potential: y"), "f.yaml").potential.name == "y"


@pytest.mark.parametrize(
    ("line_text", "line", "column"),
    [
        ("potential: m*g*yy", 7, 16),
        ("potential:    m*g*yy", 7, 19),
        ("potential: 'm*g*yy'", 7, 17),
        ("potential: \"m*g*yy\"", 7, 17),
        ("potential: '''x'' # yy'", 7, 19),  # '' is one quote in the value: still the right column
        ("potential: |\n  m*g*y +\n    yy", 9, 5),
        ("potential: >-\n  m*g*y\n  + yy", 9, 5),
        ("potential: m*g*y\n  + yy", 8, 5),  # a plain scalar folded over two lines
    ],
)
def test_expression_errors_point_at_the_token(line_text: str, line: int, column: int) -> None:
    got_line, got_column, message = where(BASE.replace("potential: m*g*y", line_text))
    assert (got_line, got_column) == (line, column), message


def test_positions_in_a_constraint_with_two_sides() -> None:
    assert where(BASE.replace("x**2 + y**2 = 1", "x**2 + y**2 = ell**2"))[:2] == (9, 19)
    assert where(BASE.replace("x**2 + y**2 = 1", "xx**2 + y**2 = 1"))[:2] == (9, 5)
    assert "at most one '='" in where(BASE.replace("x**2 + y**2 = 1", "x = y = 1"))[2]


def test_constraint_without_a_coordinate() -> None:
    assert "involves no coordinate" in where(BASE.replace("x**2 + y**2 = 1", "t = 1"))[2]


def test_definitions_in_order_with_derivatives() -> None:
    system = load_system_text(
        BASE.replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: m*dot(r2)/2")
        + "definitions:\n  r2: x**2 + y**2\n  s: 2*r2\n",
        "f.yaml",
    )
    x, y = system.coordinates
    xd, yd = system.velocities
    assert system.kinetic == m_symbol(system) * (2 * x * xd + 2 * y * yd) / 2
    assert sympy.expand(dict(system.definitions)["s"] - 2 * (x**2 + y**2)) == 0


def m_symbol(system) -> sympy.Symbol:
    return system.parameters[0].symbol


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("coordinates: [x, y]", "coordinates: x"), "'coordinates' must be a list"),
        (("coordinates: [x, y]", "coordinates: []"), "'coordinates' is empty"),
        (("coordinates: [x, y]", "coordinates: [x, x]"), "'x' is declared twice"),
        (("name: bob", "name: bob smith"), "'bob smith' is not a valid system name"),
        (("name: bob", "name: bob\nformat: 2"), "unsupported format '2'"),
        (("name: bob", "name: bob\ntime: mu"), "'mu' cannot be the time variable: the time parameter mu"),
        (("name: bob", "name: bob\ntime: lambda"), "'lambda' cannot be the time variable: it is a Python keyword"),
        (("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: m*ddot(x)"), "'kinetic' contains an acceleration"),
        (("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: ~"), "'kinetic' is empty"),
        (("potential: m*g*y", "potential: m*g*y\nlagrangian: dot(x)**2"), "either 'kinetic'"),
        (("  g: 9.81", "  g: 9.81\n  " + "a" * 65 + ": 1"), "longer than 64 characters (limit 64)"),
        (("  g: 9.81", "  g: 9.81\n  _g: 1"), "it starts with '_'"),
    ],
)
def test_schema_errors(change: tuple[str, str], message: str) -> None:
    assert change[0] in BASE
    assert message in where(BASE.replace(*change))[2]


def test_forces_initial_and_independent_name_real_coordinates() -> None:
    assert "'forces' names 'z', which is not a coordinate" in where(BASE + "forces:\n  z: 1\n")[2]
    assert "'initial' names 'dot(z)'" in where(BASE + "initial:\n  dot(z): 1\n")[2]
    assert "'xx' in 'independent' is not a coordinate" in where(BASE + "independent: [xx]\n")[2]
    assert "'independent' lists 2 coordinates" in where(BASE + "independent: [x, y]\n")[2]


def test_file_size_limit_through_a_real_file(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_bytes(BASE.encode() + b"#" * MAX_FILE_BYTES)
    with pytest.raises(SystemFileError) as caught:
        load_system(path)
    assert f"limit {MAX_FILE_BYTES} bytes" in caught.value.message
    assert str(caught.value.position) == f"{path}:1:1"


def test_byte_order_mark_is_accepted() -> None:
    assert load_system_text("\ufeff" + BASE, "f.yaml").name == "bob"


def test_multiple_documents_are_refused() -> None:
    line, _, message = where(BASE + "---\nname: other\n")
    assert "invalid YAML" in message and line == 10


def test_errors_format_with_position_and_hint() -> None:
    error = error_of(BASE.replace("potential: m*g*y", "potential: m*gg*y"))
    assert error.format() == "f.yaml:7:14: error: in 'potential': unknown name 'gg'\n  hint: did you mean 'g'? Or declare 'gg' under parameters, coordinates or definitions."
    assert error.exit_code == 1


# --- draw: (the optional drawing for `solve --animate`) ------------------------------------------------

DRAW = "draw:\n  points: {pivot: [0, 0], bob: [x, y]}\n  shapes:\n    - rod: [pivot, bob]\n"


def test_a_drawing_becomes_points_and_shapes() -> None:
    system = load_system_text(
        BASE + DRAW + "    - {circle: bob, radius: m/10, angle: t}\n    - mass: bob\n  view: {follow: bob, width: 3}\n", "f.yaml"
    )
    x, y = system.coordinates
    drawing = system.drawing
    assert drawing is not None
    assert drawing.points == (("pivot", 0, 0), ("bob", x, y))
    assert [(shape.kind, shape.points) for shape in drawing.shapes] == [("rod", ("pivot", "bob")), ("circle", ("bob",)), ("mass", ("bob",))]
    assert drawing.shapes[1].radius == sympy.Symbol("m", real=True) / 10 and drawing.shapes[1].angle == system.time
    assert (drawing.follow, drawing.width, drawing.height) == ("bob", 3, None)
    assert str(system.position("draw.points.bob")) == "f.yaml:11:27"
    assert load_system_text(BASE, "f.yaml").drawing is None


def test_a_drawing_uses_definitions_in_coordinates() -> None:
    text = BASE + "definitions:\n  u: 2*x\n" + DRAW.replace("bob: [x, y]", "bob: [u, y]")
    system = load_system_text(text, "f.yaml")
    assert system.drawing.points[1][1] == 2 * system.coordinates[0]


@pytest.mark.parametrize(
    ("draw", "line", "column", "message", "hint"),
    [
        ("draw:\n  pionts: {}\n", 11, 3, "unknown key 'pionts' in 'draw'", "did you mean 'points'"),
        ("draw:\n  shapes: []\n", 11, 3, "'draw' has no 'points'", "points:"),
        ("draw: [1, 2]\n", 10, 7, "'draw' must be a mapping", None),
        (DRAW.replace("[x, y]", "[x, y, 0]"), 11, 32, "point 'bob' must be [x, y] (2 expressions), not a list of 3", "project"),
        (DRAW.replace("[x, y]", "x"), 11, 32, "point 'bob' must be [x, y] (2 expressions), not a single value", None),
        (DRAW.replace("[x, y]", "[x, z]"), 11, 36, "in the y of point 'bob': unknown name 'z'", None),
        (DRAW.replace("[x, y]", "[x, 2*dot(y)]"), 11, 36, "the y of point 'bob' contains a velocity", "positions"),
        (DRAW.replace("[x, y]", "[x, __import__('os')]"), 11, 36, "in the y of point 'bob'", None),
        (DRAW.replace("rod: [pivot, bob]", "rod: [pivot, bobb]"), 13, 20, "a rod of 'draw' names 'bobb', which is not a point of 'draw'", "did you mean 'bob'"),
        (DRAW.replace("rod: [pivot, bob]", "rod: [pivot, bob, pivot]"), 13, 12, "a rod of 'draw' names 3 points: a rod joins 2 points", "rod: [pivot, bob]"),
        (DRAW.replace("rod: [pivot, bob]", "rod: pivot"), 13, 12, "a rod of 'draw' names 1 point: a rod joins 2 points", None),
        (DRAW.replace("rod: [pivot, bob]", "rdo: [pivot, bob]"), 13, 7, "unknown shape 'rdo' in 'draw'", "did you mean 'rod'"),
        (DRAW.replace("rod: [pivot, bob]", "{rod: [pivot, bob], spring: [pivot, bob]}"), 13, 7, "2 kinds (rod, spring)", "exactly one"),
        (DRAW.replace("rod: [pivot, bob]", "rod"), 13, 7, "shape 1 of 'draw' must be a mapping", "kinds: rod"),
        (DRAW.replace("rod: [pivot, bob]", "{rod: [pivot, bob], radius: 1}"), 13, 27, "unknown key 'radius' in a rod of 'draw'", "takes no other keys"),
        (DRAW.replace("rod: [pivot, bob]", "{circle: bob}"), 13, 8, "a circle of 'draw' needs a 'radius'", "radius: R"),
        (DRAW.replace("rod: [pivot, bob]", "{ring: bob, radius: 1, angel: t}"), 13, 30, "unknown key 'angel' in a ring", "did you mean 'angle'"),
        (DRAW.replace("rod: [pivot, bob]", "{circle: bob, radius: q}"), 13, 29, "in the radius of a circle: unknown name 'q'", None),
        (DRAW + "  view: {follow: bob}\n", 14, 10, "a view that follows a point needs a 'width'", "width: 4"),
        (DRAW + "  view: {follow: bob, width: x}\n", 14, 30, "the width of 'view' must be a constant", None),
        (DRAW + "  view: {folow: bob}\n", 14, 10, "unknown key 'folow' in 'view'", "did you mean 'follow'"),
        (DRAW + "  view: {follow: pivto, width: 2}\n", 14, 18, "'follow' of 'view' names 'pivto'", "did you mean 'pivot'"),
        (DRAW.replace("pivot: [0, 0]", "_p: [0, 0]"), 11, 12, "'_p' is not a valid point name", None),
    ],
)
def test_draw_errors_point_at_the_token(draw: str, line: int, column: int, message: str, hint: str | None) -> None:
    error = error_of(BASE + draw)
    assert (error.position.line, error.position.column) == (line, column), error.format()
    assert message in error.message, error.format()
    if hint is not None:
        assert hint in (error.hint or ""), error.format()


DRAW_PIECES = (
    "draw:", "draw: null", "draw: 3", "  points:", "  points: null", "  points: {a: [1, 2], a: [3, 4]}", "    a: [x, y]", "    b: [0, 0]",
    "    c: x", "    d: [[1], 2]", "    e: {x: 1}", "    f: []", "  shapes:", "  shapes: null", "  shapes: {rod: [a, b]}", "    - rod: [a, b]",
    "    - {circle: a}", "    - {circle: a, radius: [1]}", "    - {ring: [a, b], radius: 1}", "    - mass: null", "    - mass: ''",
    "    - trace: {a: 1}", "    - [rod, a]", "    - null", "    - {rod: [a, b], spring: [a, b]}", "    - {}", "    - path: [a]",
    "    - {circle: a, radius: 1, angle: dot(x)}", "  view:", "  view: {follow: a}", "  view: {follow: [a], width: 1}",
    "  view: {width: x}", "  view: [1]",
)  # fmt: skip


@pytest.mark.slow
def test_scrambled_drawings_give_a_system_or_a_positioned_error() -> None:
    """Random stacks of draw: lines, valid or not: never anything but a System or a SystemFileError with a position."""
    import random

    rng = random.Random(15)
    outcomes = set()
    for _ in range(400):
        start = ["draw:", "  points:", "    a: [x, y]", "    b: [0, 0]", "  shapes:"] if rng.random() < 0.5 else []
        text = BASE + "\n".join(start + [rng.choice(DRAW_PIECES) for _ in range(rng.randint(1, 8))]) + "\n"
        try:
            outcomes.add(type(load_system_text(text, "f.yaml").drawing).__name__)
        except SystemFileError as error:
            assert error.position is not None and error.position.line >= 10, error.format()
            outcomes.add("error")
    assert outcomes >= {"error", "Drawing"}
