"""Hostile and broken system files through the real CLI: message, FILE:LINE:COL and exit status.

Each case is a whole file run with `holocon derive FILE`; the error must be one line
`FILE:LINE:COL: error: ...` (plus hint lines) on stderr, nothing on stdout, exit status 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import PENDULUM_TEXT
from helpers import run_holocon
from holocon.cli import main

GOOD = PENDULUM_TEXT
# Line numbers of GOOD, used by the replacements below: 4 '  m: 1.0', 6 'kinetic: ...', 7 'potential: ...'.


def replace(old: str, new: str) -> str:
    """GOOD with one line changed (asserting the line exists, so a case can never test the wrong file)."""
    assert old in GOOD, old
    return GOOD.replace(old, new)


@dataclass(frozen=True)
class Case:
    """A broken file and what the error must say, and where."""

    name: str
    content: bytes | str
    message: str  # a part of the error message
    line: int
    column: int
    hint: str | None = None  # a part of the hint line


CASES = [
    # --- YAML level -------------------------------------------------------------------------------
    Case("empty file", "", "the file is empty", 1, 1),
    Case("comments only", "# nothing here\n\n", "the file is empty", 1, 1),
    Case("top level is a list", "- x\n- y\n", "top level of a system file must be a mapping", 1, 1),
    Case("top level is a scalar", "just some text\n", "must be a mapping of keys, not a single value", 1, 1),
    Case("invalid UTF-8", GOOD.encode() + "title: caf\u00e9 ".encode() + b"caf\xe9\n", "not valid UTF-8 (byte 0xe9)", 10, 16, "UTF-8"),
    Case("broken YAML", replace("  g: 9.81\n", "  g: [9.81\n"), "invalid YAML", 6, 8),
    Case("duplicate top-level key", GOOD + "kinetic: m*dot(x)**2\n", "duplicate key 'kinetic' (first at line 6, again at line 10)", 10, 1, "keep one"),
    Case("duplicate parameter", replace("  g: 9.81\n", "  g: 9.81\n  g: 3.7\n"), "duplicate key 'g' (first at line 5, again at line 6)", 6, 3),
    Case("duplicate key in a flow mapping", replace("  m: 1.0\n", "  m: {value: 1, value: 2}\n"), "duplicate key 'value' (first at line 4, column 7; again at column 17)", 4, 17),
    Case("duplicate key in a title mapping", GOOD + "title: {a: 1, a: 2}\n", "duplicate key 'a'", 10, 15),
    Case("duplicate initial value", GOOD + "initial:\n  dot(x): 1\n  dot( x ): 2\n", "duplicate key 'dot(x)' (first at line 11, again at line 12)", 12, 3),
    Case("anchor and alias", replace("  m: 1.0\n", "  m: &heavy 1.0\n").replace("  g: 9.81", "  g: *heavy"), "anchors and aliases", 4, 6),
    Case("merge key", GOOD + "initial:\n  <<: {x: 1}\n", "merge keys (<<) are not allowed", 11, 3),
    Case("python tag", replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: !!python/object/apply:os.system ['touch HACKED']"), "YAML tag '!!python/object/apply:os.system' is not allowed", 6, 10),
    Case("custom tag", replace("  m: 1.0", "  m: !kilogram 1.0"), "YAML tag '!kilogram' is not allowed", 4, 6),
    Case("control character", replace("  m: 1.0", "  m: 1.0\x07"), "invalid character '\\x07'", 4, 9),
    # --- scalars as people mean them --------------------------------------------------------------
    Case("'no' as a number", replace("  m: 1.0", "  m: no"), "'no' is not a number or an expression", 4, 6, "YAML 1.1 reads it as a boolean"),
    Case("'1:30' as a number", replace("  m: 1.0", "  m: 1:30"), "'1:30' is not a number", 4, 6, "base-60"),
    Case("'012' as a number", replace("  m: 1.0", "  m: 012"), "numbers cannot have leading zeros", 4, 6, "write 12"),
    Case("hexadecimal number", replace("  m: 1.0", "  m: 0x1F"), "'0x1F' is not a decimal number", 4, 6),
    Case("1e999", replace("  m: 1.0", "  m: 1e999"), "number '1e999' is out of range (limit 100 digits)", 4, 6),
    Case("huge integer", replace("  m: 1.0", "  m: " + "7" * 150), "number has more than 100 digits (limit 100)", 4, 6),
    Case(".inf", replace("  m: 1.0", "  m: .inf"), "'.inf' is not a finite number", 4, 6),
    Case("imaginary parameter", replace("  m: 1.0", "  m: sqrt(-1)"), "the value of parameter 'm' is not a real number", 4, 6),
    # --- schema -----------------------------------------------------------------------------------
    Case("unknown key", GOOD + "kinetik: 1\n", "unknown key 'kinetik'", 10, 1, "did you mean 'kinetic'?"),
    Case("unknown parameter field", replace("  m: 1.0", "  m: {valeu: 1.0}"), "unknown key 'valeu' in parameter 'm'", 4, 7, "did you mean 'value'?"),
    Case("missing coordinates", replace("coordinates: [x, y]\n", ""), "missing required key 'coordinates'", 1, 1),
    Case("missing kinetic energy", replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2\n", ""), "missing required key 'kinetic'", 1, 1),
    Case("parameter value is a list", replace("  m: 1.0", "  m: [1, 2]"), "must be a single value, not a list", 4, 6),
    Case("coordinate is a mapping", replace("[x, y]", "[x, {y: 1}]"), "a coordinate must be a single value, not a mapping", 2, 18),
    Case("coordinate is a number", replace("[x, y]", "[x, 3]"), "'3' is not a valid coordinate name", 2, 18),
    Case("constraint written with ':'", replace("  - x**2 + y**2 = 1", "  - x**2 + y**2: 1"), "constraint 1 is a mapping", 9, 5, "with '=', not ':'"),
    Case("Unicode ligature name", replace("[x, y]", "[x, \ufb01]").replace("dot(y)**2", "dot(x)**2").replace("g*y", "g*x"), "non-ASCII character '\ufb01' (U+FB01)", 2, 18),
    Case("Python keyword as name", replace("  m: 1.0", "  lambda: 1.0"), "'lambda' is not a valid parameter name: it is a Python keyword", 4, 3),
    Case("time variable as coordinate", replace("[x, y]", "[x, t]"), "'t' is reserved (the time variable)", 2, 18),
    Case("mu as parameter", replace("  m: 1.0", "  mu: 1.0"), "'mu' is reserved (the time parameter mu)", 4, 3),
    Case("dot as coordinate", replace("[x, y]", "[x, dot]"), "'dot' is reserved (a function of the expression language)", 2, 18),
    Case("function name as parameter", replace("  g: 9.81", "  sqrt: 9.81"), "'sqrt' is reserved (a function", 5, 3),
    Case("pi as parameter", replace("  m: 1.0", "  pi: 3.14"), "'pi' is reserved (a constant", 4, 3),
    Case("E as coordinate", replace("[x, y]", "[x, E]"), "'E' is reserved (a constant", 2, 18),
    Case("multiplier name as parameter", replace("  m: 1.0", "  lambda_1: 1.0"), "'lambda_1' is reserved (the name of a Lagrange multiplier)", 4, 3),
    Case("name declared twice", replace("  g: 9.81", "  y: 9.81"), "'y' is declared twice (first as a coordinate at line 2)", 5, 3),
    Case("unknown name", replace("potential: m*g*y", "potential: m*gg*y"), "in 'potential': unknown name 'gg'", 7, 14, "did you mean 'g'?"),
    Case("unknown name, single-quoted", replace("potential: m*g*y", "potential: 'm*g*yy'"), "unknown name 'yy'", 7, 17, "did you mean 'y'?"),
    Case("unknown name, double-quoted", replace("potential: m*g*y", 'potential: "m * gee * y"'), "unknown name 'gee'", 7, 17, "did you mean 'g'?"),
    Case("unknown name, folded block", replace("potential: m*g*y", "potential: >\n  m*g*y\n  + m*gg"), "unknown name 'gg'", 9, 7),
    Case("unknown name in a constraint's right side", replace("x**2 + y**2 = 1", "x**2 + y**2 = ell**2"), "in constraint 1: unknown name 'ell'", 9, 19),
    Case("definition uses a later one", GOOD + "definitions:\n  a: b + x\n  b: x\n", "definition 'a' refers to 'b', which is defined later", 11, 6),
    Case("definitions form a cycle", GOOD + "definitions:\n  a: 2*a\n", "definition 'a' refers to itself", 11, 8),
    # --- the expression whitelist -----------------------------------------------------------------
    Case("__import__ as kinetic energy", replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: \"__import__('os').system('touch HACKED')\""), "'__import__': double-underscore names are never allowed", 6, 11),
    Case("attribute access", replace("potential: m*g*y", "potential: m.real*g*y"), "attribute access (a.b) is not allowed", 7, 12),
    Case("subscript", replace("potential: m*g*y", "potential: m*g*y[0]"), "subscripts (a[i]) are not allowed", 7, 16),
    Case("lambda", replace("potential: m*g*y", "potential: '(lambda: y)()'"), "only calls of the listed functions by name", 7, 13),
    Case("comprehension", replace("potential: m*g*y", "potential: '[y for y in m]'"), "comprehensions are not allowed", 7, 13),
    Case("keyword argument", replace("potential: m*g*y", "potential: m*g*sin(x=y)"), "keyword arguments are not allowed (in sin())", 7, 20),
    Case("string literal", replace("potential: m*g*y", "potential: \"m*g*'y'\""), "strings are not allowed", 7, 17),
    Case("starred argument", replace("potential: m*g*y", "potential: m*g*sin(*y)"), "starred arguments (*a) are not allowed", 7, 20),
    Case("walrus", replace("potential: m*g*y", "potential: m*(g := y)"), "the walrus operator := is not allowed", 7, 15),
    Case("unknown function", replace("potential: m*g*y", "potential: m*g*sinn(y)"), "unknown function 'sinn'", 7, 16, "did you mean 'sin'?"),
    Case("comment in a quoted expression", replace("potential: m*g*y", "potential: 'm*g # *y'"), "'#' is not allowed in expressions", 7, 17),
    Case("syntax error", replace("potential: m*g*y", "potential: m*g*"), "syntax error", 7, 16),
    Case("'=' outside a constraint", replace("potential: m*g*y", "potential: m*g = y"), "'=' is not allowed in an expression", 7, 16, "only a constraint"),
    # --- limits -----------------------------------------------------------------------------------
    Case("power tower", replace("potential: m*g*y", "potential: 2**2**2**2**2**2"), "exponent 65536 is larger than 100 (limit 100)", 7, 15),
    Case("9**9**9", replace("potential: m*g*y", "potential: y*9**9**9"), "exponent 387420489 is larger than 100 (limit 100)", 7, 14),
    Case("((9**9)**9)**9", replace("potential: m*g*y", "potential: ((9**9)**9)**9"), "more than 100 digits (limit 100)", 7, 12),
    Case("powers that combine", replace("potential: m*g*y", "potential: (y**90)**90"), "powers combine into exponent 8100, larger than 100 (limit 100)", 7, 12),
    Case("deep nesting", replace("potential: m*g*y", "potential: " + "(" * 80 + "y" + ")" * 80), "nested more than 60 levels deep (limit 60)", 7, 72),
    Case("too many nodes", replace("potential: m*g*y", "potential: " + "+".join("m*y*y*y" for _ in range(800))), "more than 5000 syntax nodes (limit 5000)", 7, 12),
    Case("too long", replace("potential: m*g*y", "potential: " + "y" * 6000), "longer than 5000 characters (limit 5000)", 7, 12),
    Case("file too large", GOOD + "# padding\n" * 30000, "larger than 256 KiB (limit 262144 bytes)", 1, 1),
    Case("undefined value", replace("potential: m*g*y", "potential: m*g*y + log(0)"), "undefined or infinite", 7, 12),
    Case("division by zero", replace("potential: m*g*y", "potential: m*g/(y - y)"), "division by zero", 7, 17),
    # --- physics ----------------------------------------------------------------------------------
    Case("constraint with a velocity", replace("x**2 + y**2 = 1", "x*dot(x) + y*dot(y) = 0"), "constraint 1 contains a velocity, so it is not holonomic", 9, 5),
    Case("constraint with a velocity through a definition", GOOD.replace("constraints:\n  - x**2 + y**2 = 1\n", "definitions:\n  v: dot(x)\nconstraints:\n  - v = 1\n"), "not holonomic", 11, 5),
    Case("more constraints than coordinates", GOOD + "  - x = y\n  - x = 2*y\n", "3 constraints for 2 coordinates: more constraints than coordinates", 11, 5),
    Case("as many constraints as coordinates", GOOD + "  - x = y\n", "2 independent constraints for 2 coordinates: every coordinate is fixed, no motion is left", 10, 5),
    Case("one constraint for one coordinate", "name: bead\ncoordinates: [x]\nparameters:\n  m: 1.0\nkinetic: m*dot(x)**2/2\npotential: 0\nconstraints:\n  - x = 1\n", "1 independent constraint for 1 coordinate: every coordinate is fixed", 8, 5),
    Case("redundant constraint", GOOD.replace("[x, y]", "[x, y, z]").replace("dot(y)**2)", "dot(y)**2 + dot(z)**2)") + "  - 3*x**2 + 3*y**2 = 3\n", "constraint 2 is redundant: it follows from constraint 1", 10, 5),
    Case("contradictory constraints", GOOD.replace("[x, y]", "[x, y, z]").replace("dot(y)**2)", "dot(y)**2 + dot(z)**2)") + "  - x**2 + y**2 = 4\n", "constraint 2 contradicts constraint 1", 10, 5),
    Case("coordinate without inertia", GOOD.replace("[x, y]", "[x, y, z]"), "the velocity of 'z' appears in no quadratic kinetic term and no constraint fixes 'z'", 2, 21),
    Case("wrong 'independent'", GOOD.replace("[x, y]", "[x, y, z]").replace("dot(y)**2)", "dot(y)**2 + dot(z)**2)").replace("x**2 + y**2 = 1", "x = t") + "independent: [x, z]\n", "the constraints do not determine 'y'", 10, 1, "for example independent: [y, z]"),
]


@pytest.mark.parametrize("case", CASES, ids=[case.name for case in CASES])
def test_broken_file_is_refused_with_its_position(case: Case, tmp_path: Path) -> None:
    path = tmp_path / "system.yaml"
    path.write_bytes(case.content.encode() if isinstance(case.content, str) else case.content)
    result = CliRunner().invoke(main, ["derive", str(path)])
    assert result.exit_code == 1, result.output
    assert result.stdout == ""
    first, *rest = result.stderr.splitlines()
    assert first.startswith(f"{path}:{case.line}:{case.column}: error: "), first
    assert case.message in first, first
    assert "Traceback" not in result.stderr
    if case.hint is not None:
        assert rest and rest[0].startswith("  hint: ") and case.hint in rest[0], rest


def test_at_least_25_distinct_hostile_inputs() -> None:
    assert len({case.content for case in CASES}) == len(CASES) >= 25


@pytest.mark.slow
def test_import_in_kinetic_energy_runs_nothing(tmp_path: Path) -> None:
    """A real process: the kinetic energy `__import__('os').system('touch X')` leaves no X behind."""
    system = tmp_path / "evil.yaml"
    system.write_text(replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: \"__import__('os').system('touch X')\""))
    unquoted = tmp_path / "evil-plain.yaml"
    unquoted.write_text(replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: __import__('os').system('touch X')"))
    result = run_holocon("derive", str(system), str(unquoted), cwd=tmp_path, text=True, timeout=120)
    assert result.returncode == 1
    assert result.stdout == ""
    lines = [line for line in result.stderr.splitlines() if "error:" in line]
    assert lines == [
        f"{system}:6:11: error: in 'kinetic': '__import__': double-underscore names are never allowed",
        f"{unquoted}:6:10: error: in 'kinetic': '__import__': double-underscore names are never allowed",
    ]
    assert not (tmp_path / "X").exists()
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["evil-plain.yaml", "evil.yaml"]


@pytest.mark.slow
def test_pathological_but_valid_system_times_out(tmp_path: Path) -> None:
    """Ten coordinates with a dense nonlinear kinetic energy: --timeout 1 ends it, naming the stage."""
    names = [f"q{i}" for i in range(10)]
    kinetic = " + ".join(f"cos(q{i} - q{j})*dot(q{i})*dot(q{j})" for i in range(10) for j in range(i, 10))
    path = tmp_path / "dense.yaml"
    path.write_text(
        f"name: dense\ncoordinates: [{', '.join(names)}]\nkinetic: {kinetic}\n"
        f"potential: {' + '.join(f'cos({q})' for q in names)}\nconstraints:\n  - q0**2 + q1**2 = 1\n"
    )
    result = CliRunner().invoke(main, ["derive", str(path), "--timeout", "1"])
    assert result.exit_code == 1
    assert result.stdout == ""
    assert result.stderr.splitlines()[0] == f"{path}: error: timed out while deriving"


def test_missing_file_is_a_usage_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["derive", str(tmp_path / "nowhere.yaml")])
    assert result.exit_code == 2
    assert result.stdout == ""
    assert "no such file or built-in system" in result.stderr


def test_unknown_option_is_a_usage_error(tmp_path: Path) -> None:
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    result = CliRunner().invoke(main, ["derive", str(path), "--no-such-option"])
    assert result.exit_code == 2
    assert result.stdout == ""
    assert "No such option" in result.stderr


def test_the_good_file_is_good(tmp_path: Path) -> None:
    """The base of every case above derives, so each case fails for its own change only."""
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    result = CliRunner().invoke(main, ["derive", str(path), "--format", "json"])
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""


def test_failed_file_leaves_no_output_file(tmp_path: Path) -> None:
    """--output is written atomically: a failing file never leaves a partial or empty output behind."""
    broken = tmp_path / "broken.yaml"
    broken.write_text(replace("potential: m*g*y", "potential: m*gg*y"))
    output = tmp_path / "out.json"
    result = CliRunner().invoke(main, ["derive", str(broken), "--format", "json", "--output", str(output)])
    assert result.exit_code == 1
    assert not output.exists()
    assert sorted(entry.name for entry in tmp_path.iterdir()) == ["broken.yaml"]


@pytest.mark.slow
def test_debug_shows_a_traceback_only_when_asked(tmp_path: Path) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text(replace("potential: m*g*y", "potential: m*gg*y"))
    plain = run_holocon("derive", str(broken), text=True, timeout=120)
    debug = run_holocon("derive", str(broken), "--debug", text=True, timeout=120)
    assert plain.returncode == debug.returncode == 1
    assert "Traceback" not in plain.stderr
    assert "Traceback" in debug.stderr
    assert f"{broken}:7:14: error: in 'potential': unknown name 'gg'" in debug.stderr
