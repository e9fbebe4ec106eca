"""Limits on every size a system file can ask for: just under is accepted, just over is refused at its place.

Each limit of docs/system-format.md ("Limits") is tried both ways through the loader (message and
FILE:LINE:COL); the worst cases of issue 22 go through a real `python -m holocon` process with a timeout.
"""

from __future__ import annotations

import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers import REPO, run_holocon, slow_cases

from holocon.errors import SystemFileError
from holocon.io import load
from holocon.io.load import load_system, load_system_text

PENDULUM = (REPO / "systems" / "pendulum.yaml").read_text().split("draw:")[0]  # without its drawing
DRAW = "draw:\n  points: {p: [0, 0], b: [x, y]}\n  shapes:\n"


def _refusal(text: str) -> SystemFileError:
    with pytest.raises(SystemFileError) as caught:
        load_system_text(text, "limits.yaml")
    return caught.value


def _line_of(text: str, marker: str) -> int:
    """The 1-based line on which `marker` first stands."""
    return text[: text.index(marker)].count("\n") + 1


@dataclass(frozen=True)
class Limit:
    """A system file at a limit (`make(value)`), where the first entry past it stands, and the message."""

    name: str
    value: int
    make: object  # Callable[[int], str]
    message: str
    place: object  # Callable[[str], tuple[int, int]]: line and column of the refusal in the file over the limit
    under: str | None = None  # for a limit no valid file reaches: the later error the file at the limit gets instead


def _with_key(key: str, value: str) -> str:
    return PENDULUM.replace("name: pendulum-cartesian\n", f"name: pendulum-cartesian\n{key}: {value}\n").replace(
        "title: Simple pendulum in Cartesian coordinates\n", "" if key == "title" else "title: Simple pendulum in Cartesian coordinates\n"
    )


def _without_description(text: str) -> str:
    head, rest = text.split("description: >\n")
    return head + rest.split("coordinates:")[0].split("\n", 4)[-1] + "coordinates:" + rest.split("coordinates:", 1)[1]


BROKEN_TAIL = "broken: [\n"  # invalid YAML at the end of a file: reported only by a reader that gets there


def test_the_broken_tail_is_reported_when_it_is_reached() -> None:
    """The control for the tests below that end their files in BROKEN_TAIL: read to the end, it is an error."""
    error = _refusal(_shapes(3) + BROKEN_TAIL)
    assert error.message.startswith("invalid YAML: ")
    assert error.position.line == len((_shapes(3) + BROKEN_TAIL).splitlines()) + 1


def _shapes(n: int) -> str:
    return PENDULUM + DRAW + "  - rod: [p, b]\n" * n


def _points(n: int) -> str:
    points = ", ".join(f"p{i}: [0, {i}]" for i in range(n - 1))
    return PENDULUM + "draw:\n  points: {" + points + ", b: [x, y]}\n  shapes: [{mass: b}]\n"


def _path(n: int) -> str:
    return PENDULUM + DRAW + "  - path: [" + ", ".join(["p", "b"] * (n // 2) + ["p"] * (n % 2)) + "]\n"


def _drawn(n: int) -> str:
    """Shapes naming n points together: 5 paths of 200 points and one with the rest."""
    lines = ["  - path: [" + ", ".join(["p"] * 200) + "]\n"] * (n // 200)
    if n % 200:
        lines.append("  - path: [" + ", ".join(["p"] * (n % 200 + 1)) + "]\n")
    return PENDULUM + DRAW + "".join(lines)


def _coordinates(n: int) -> str:
    names = ", ".join(f"q{i}" for i in range(n - 2))
    return PENDULUM.replace("coordinates: [x, y]", f"coordinates: [x, y, {names}]")


def _parameters(n: int) -> str:
    extra = "".join(f"  k{i}: 1\n" for i in range(n - 3))
    return PENDULUM.replace("mu: 0.1\n", extra + "mu: 0.1\n")


def _definitions(n: int) -> str:
    return PENDULUM.replace("mu: 0.1\n", "mu: 0.1\ndefinitions:\n" + "".join(f"  d{i}: {i}*x\n" for i in range(n)))


def _nested(levels: int) -> str:
    """`levels` lists and mappings nested in all: the top-level mapping and levels - 1 lists."""
    return PENDULUM.replace("mu: 0.1\n", "mu: 0.1\nextra: " + "[" * (levels - 1) + "]" * (levels - 1) + "\n")


def _chained(depth: int) -> str:
    """A definition nested `depth` levels deep once the ones it uses are written out."""
    lines = ["  d1: sin(y)\n"] + [f"  d{k}: sin(d{k - 1})\n" for k in range(2, depth)]
    return _without_units(PENDULUM).replace("mu: 0.1\n", "mu: 0.1\ndefinitions:\n" + "".join(lines))


def _without_units(text: str) -> str:
    """The file without its units: only a size limit is under test where these are used (sin(y) of a length)."""
    return re.sub(r"(?m)unit: [^,}]+, |^units: .*\n", "", text)


def _doubled(steps: int) -> str:
    """A definition that doubles its written-out size at each step."""
    lines = ["  d0: x*y\n"] + [f"  d{k}: d{k - 1}*(d{k - 1} + y)\n" for k in range(1, steps + 1)]
    return _without_units(PENDULUM).replace("mu: 0.1\n", "mu: 0.1\ndefinitions:\n" + "".join(lines))


def _parameter_description(n: int) -> str:
    return PENDULUM.replace("{value: 1.0, unit: kg, description: mass of the bob}", "{value: 1.0, unit: kg, description: " + "m" * n + "}")


def _col_after(marker: str, skip: int = 0):
    def place(text: str) -> tuple[int, int]:
        line = _line_of(text, marker)
        start = text.rfind("\n", 0, text.index(marker)) + 1
        return line, text.index(marker) - start + len(marker) + skip + 1
    return place


def _nth_line(marker: str, n: int, column: int):
    def place(text: str) -> tuple[int, int]:
        return _line_of(text, marker) + n, column
    return place


LIMITS = [
    Limit("title length", load.MAX_TITLE_LENGTH, lambda n: _with_key("title", "T" * n), "'title' is longer than 200 characters (limit 200)", _col_after("title: ", 200)),
    Limit("description length", load.MAX_DESCRIPTION_LENGTH, lambda n: _without_description(PENDULUM).replace("name: pendulum-cartesian\n", "name: pendulum-cartesian\ndescription: " + "D" * n + "\n"),
          "'description' is longer than 5000 characters (limit 5000)", _col_after("description: ", 5000)),
    Limit("parameter description length", load.MAX_PARAMETER_DESCRIPTION_LENGTH, _parameter_description,
          "the description of parameter 'm' is longer than 500 characters (limit 500)", _col_after("{value: 1.0, unit: kg, description: ", 500)),
    Limit("system name length", load.MAX_SYSTEM_NAME_LENGTH, lambda n: PENDULUM.replace("name: pendulum-cartesian", "name: " + "n" * n),
          "'name' is longer than 64 characters (limit 64)", _col_after("name: ", 64)),
    Limit("YAML nesting", load.MAX_YAML_DEPTH, _nested, "the YAML is nested more than 20 levels deep (limit 20)", _col_after("extra: ", 19),
          "unknown key 'extra'"),
    Limit("coordinates", load.MAX_COORDINATES, _coordinates, "more than 500 coordinates (limit 500)", _col_after("coordinates: [x, y, " + ", ".join(f"q{i}" for i in range(498)) + ", ")),
    Limit("parameters", load.MAX_PARAMETERS, _parameters, "more than 1000 parameters (limit 1000)", _nth_line("  k0: 1", 997, 3)),
    Limit("definitions", load.MAX_DEFINITIONS, _definitions, "more than 500 definitions (limit 500)", _nth_line("  d0: 0*x", 500, 3)),
    Limit("draw points", load.MAX_DRAW_POINTS, _points, "more than 200 points in 'draw' (limit 200)", _col_after(", ".join(f"p{i}: [0, {i}]" for i in range(200)) + ", ")),
    Limit("draw shapes", load.MAX_DRAW_SHAPES, _shapes, "more than 200 shapes in 'draw' (limit 200)", _nth_line("  - rod: [p, b]", 200, 5)),
    Limit("points of one shape", load.MAX_SHAPE_POINTS, _path, "more than 200 points in a path of 'draw' (limit 200)", _col_after("  - path: [" + "p, b, " * 100)),
    Limit("points of all shapes", load.MAX_DRAWN_POINTS, _drawn, "the shapes of 'draw' name more than 1000 points together (limit 1000)", _nth_line("  - path: [", 5, 12)),
    Limit("written-out depth of a definition", load.MAX_DEFINITION_DEPTH, _chained,
          "definition 'd30', with the definitions it uses written out, is nested more than 30 levels deep (limit 30)", _col_after("  d30: ")),
]


SLOW_LIMITS = {"written-out depth of a definition"}  # writing out 30 levels of definitions takes seconds


@pytest.mark.parametrize("limit", slow_cases(LIMITS, SLOW_LIMITS, key=lambda limit: limit.name), ids=lambda limit: limit.name)
def test_just_under_each_limit_is_accepted(limit: Limit) -> None:
    """At the limit itself the file loads (or, for nesting, gets past the limit to the next check)."""
    if limit.under is None:
        assert load_system_text(limit.make(limit.value), "limits.yaml").name
    else:
        assert _refusal(limit.make(limit.value)).message == limit.under


@pytest.mark.parametrize("limit", slow_cases(LIMITS, SLOW_LIMITS, key=lambda limit: limit.name), ids=lambda limit: limit.name)
def test_just_over_each_limit_is_refused_at_its_place(limit: Limit) -> None:
    """One past the limit: the exact message, at the first character or entry past it."""
    text = limit.make(limit.value + 1)
    error = _refusal(text)
    assert error.message == limit.message
    assert (error.position.file, error.position.line, error.position.column) == ("limits.yaml", *limit.place(text))


@pytest.mark.slow
def test_written_out_size_of_a_definition_is_bounded() -> None:
    """d_k = d_(k-1)*(d_(k-1) + y) doubles (d6 is 318 nodes, d7 638): d7 is refused before it is differentiated."""
    accepted = load_system_text(_doubled(6), "limits.yaml")
    assert load._written_out(accepted.definitions[-1][1])[0] == 318
    start = time.monotonic()
    error = _refusal(_doubled(40))
    # d0 to d6 are differentiated; 2**40 nodes are never built (they would take hours): the bound is generous,
    # as a loaded CI machine took 21 s here
    assert time.monotonic() - start < 120
    assert error.message == "definition 'd7', with the definitions it uses written out, is more than 500 nodes (limit 500)"
    assert (error.position.line, error.position.column) == (_line_of(_doubled(40), "  d7:"), 7)


def test_constraints_are_counted_before_any_is_read() -> None:
    """More constraints than coordinates is refused at the first one too many, even when a later one is broken."""
    text = PENDULUM.replace("  - x**2 + y**2 = l**2\n", "  - x**2 + y**2 = l**2\n  - x = 1\n  - y = 1\n  - )(\n")
    error = _refusal(text)
    assert error.message == "4 constraints for 2 coordinates: more constraints than coordinates"
    assert error.position.line == _line_of(text, "  - y = 1")


def test_any_other_list_is_bounded_while_composing() -> None:
    """A list no key reads (or one far past its key's own limit) stops at its 1001st entry."""
    text = PENDULUM.replace("mu: 0.1\n", "mu: 0.1\nextra: [" + ", ".join("1" * 3 for _ in range(5000)) + "]\n")
    error = _refusal(text)
    assert error.message == "more than 1000 entries in a list or mapping (limit 1000)"
    assert (error.position.line, error.position.column) == (_line_of(text, "extra:"), 9 + 5 * 1000)


def _run(*args: str, cwd: Path, timeout: float = 20) -> subprocess.CompletedProcess:
    return run_holocon(*args, cwd=cwd, text=True, timeout=timeout)


@pytest.mark.slow
def test_100000_levels_of_nesting_are_refused_quickly(tmp_path: Path) -> None:
    """The issue's case: `check` used to take over a minute; now the scanner stops at level 21.

    The file ends in broken YAML: a reader that went on past level 21 would report that instead, so the refusal
    shows that nothing after the 21st bracket was read (a deterministic stand-in for "quickly").
    """
    path = tmp_path / "deep.yaml"
    path.write_text(PENDULUM + "extra: " + "[" * 100_000 + "]" * 100_000 + "\n" + BROKEN_TAIL)
    with pytest.raises(SystemFileError, match=r"nested more than 20 levels deep \(limit 20\)"):
        load_system(path)
    result = _run("check", str(path), cwd=tmp_path)
    assert result.returncode == 1
    assert result.stdout == ""
    line = _line_of(path.read_text(), "extra:")
    assert result.stderr.startswith(f"{path}:{line}:28: error: the YAML is nested more than 20 levels deep (limit 20)\n")
    assert "Traceback" not in result.stderr


@pytest.mark.slow
@pytest.mark.parametrize("style", ["flow", "block"])
def test_1500_levels_with_animate_are_refused_without_traceback(tmp_path: Path, style: str) -> None:
    """The issue's RecursionError case, in flow and in block style; nothing is written."""
    path = tmp_path / "deep.yaml"
    nest = "[" * 1500 + "]" * 1500 if style == "flow" else "\n" + "- " * 1500 + "x"
    path.write_text(PENDULUM + DRAW + "  - rod: [p, b]\nextra: " + nest + "\n")
    result = _run("solve", str(path), "--animate", "out.gif", cwd=tmp_path)
    assert result.returncode == 1, result.stderr
    assert "nested more than 20 levels deep (limit 20)" in result.stderr
    assert f"{path}:" in result.stderr.splitlines()[0]
    assert "Traceback" not in result.stderr and "RecursionError" not in result.stderr
    assert not (tmp_path / "out.gif").exists()


@pytest.mark.slow
def test_14000_shapes_are_refused_quickly(tmp_path: Path) -> None:
    """The issue's case (minutes before): refused at shape 201, while the YAML is still being read."""
    path = tmp_path / "shapes.yaml"
    path.write_text(_shapes(14_000) + BROKEN_TAIL)  # as above: the broken end is never reached
    with pytest.raises(SystemFileError) as caught:
        load_system(path)
    assert caught.value.message == "more than 200 shapes in 'draw' (limit 200)"
    assert (caught.value.position.line, caught.value.position.column) == (_line_of(path.read_text(), "  - rod:") + 200, 5)
    result = _run("check", str(path), cwd=tmp_path)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "more than 200 shapes in 'draw' (limit 200)" in result.stderr


@pytest.mark.slow
def test_240_kb_title_is_refused_by_its_own_limit(tmp_path: Path) -> None:
    """A 240 KB title fits the file limit (256 KiB) and is refused by name, not by pdflatex."""
    path = tmp_path / "title.yaml"
    path.write_text(_with_key("title", "x" * 240_000))
    assert path.stat().st_size < load.MAX_FILE_BYTES
    result = _run("check", str(path), cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.startswith(f"{path}:2:208: error: 'title' is longer than 200 characters (limit 200)\n")


SHIPPED = sorted((REPO / "systems").glob("*.yaml")) + sorted((REPO / "docs" / "examples").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda path: path.name)
def test_every_shipped_system_is_far_under_every_limit(path: Path) -> None:
    """Each shipped system and docs example loads and uses at most half of each count and length limit."""
    system = load_system(path)
    assert len(system.title) <= load.MAX_TITLE_LENGTH // 2
    assert len(system.description) <= load.MAX_DESCRIPTION_LENGTH // 2
    assert len(system.name) <= load.MAX_SYSTEM_NAME_LENGTH // 2
    assert all(len(p.description) <= load.MAX_PARAMETER_DESCRIPTION_LENGTH // 2 for p in system.parameters)
    assert len(system.coordinates) <= load.MAX_COORDINATES // 2
    assert len(system.parameters) <= load.MAX_PARAMETERS // 2
    assert len(system.definitions) <= load.MAX_DEFINITIONS // 2
    for _, value in system.definitions:
        nodes, depth = load._written_out(value)
        assert nodes <= load.MAX_DEFINITION_NODES // 2 and depth <= load.MAX_DEFINITION_DEPTH // 2
    if system.drawing is not None:
        assert len(system.drawing.points) <= load.MAX_DRAW_POINTS // 2
        assert len(system.drawing.shapes) <= load.MAX_DRAW_SHAPES // 2
        assert sum(len(shape.points) for shape in system.drawing.shapes) <= load.MAX_DRAWN_POINTS // 2
    # Nesting: the deepest list or mapping, counted on the composed YAML.
    import yaml

    def depth(node: yaml.Node) -> int:
        children = [part for pair in node.value for part in pair] if isinstance(node, yaml.MappingNode) else node.value if isinstance(node, yaml.SequenceNode) else None
        return 0 if children is None else 1 + max((depth(child) for child in children), default=0)

    assert depth(yaml.compose(path.read_text(), Loader=yaml.SafeLoader)) <= load.MAX_YAML_DEPTH // 2
