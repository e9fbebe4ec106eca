"""The messages for a newcomer's common mistakes (issue 27): derivatives spelt xdot, x_dot, vx, x'; inequalities
and '==' in constraints; each through a real file and the real command line, with its exact wording and
file:line:col."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import invoke, run_holocon

from holocon.io.expr import meant_derivative

HEAD = """\
name: bead
coordinates: [x, y]
parameters: {m: 1, l: 1, g: 9.81}
"""
KINETIC = "kinetic: m*(dot(x)**2 + dot(y)**2)/2\n"
CONSTRAINT = "constraints:\n  - x**2 + y**2 = l**2\n"
VELOCITY_HINT = "  hint: did you mean 'dot(x)'? The velocity of x is written dot(x)"


def check(tmp_path: Path, text: str) -> str:
    """`holocon check` on a file holding `text`: its error output (the command must fail with status 1)."""
    path = tmp_path / "f.yaml"
    path.write_text(text)
    result = invoke("check", str(path))
    assert result.exit_code == 1, result.output
    return result.output.replace(str(path), "f.yaml").strip()


@pytest.mark.parametrize(
    ("written", "column"),
    [("xdot", 12), ("x_dot", 12), ("xd", 12), ("vx", 12), ("v_x", 12), ("dx", 12), ("dot_x", 12)],
)
def test_a_velocity_spelt_as_a_name_suggests_dot(tmp_path: Path, written: str, column: int) -> None:
    output = check(tmp_path, HEAD + f"kinetic: m*{written}**2/2\n" + CONSTRAINT)
    assert output == f"f.yaml:4:{column}: error: in 'kinetic': unknown name '{written}'\n{VELOCITY_HINT}"


@pytest.mark.parametrize(
    ("key", "line_text", "column"),
    [
        ("potential", "potential: m*g*y + k*xdot", 22),
        ("definitions", "definitions: {speed: sqrt(xdot**2 + dot(y)**2)}", 27),
        ("forces", "forces: {x: -0.1*x_dot}", 18),
        ("constraints", "constraints: [x**2 + y**2 = l**2 + vx]", 36),
    ],
)
def test_every_section_suggests_dot(tmp_path: Path, key: str, line_text: str, column: int) -> None:
    text = HEAD + KINETIC + (CONSTRAINT if key != "constraints" else "") + line_text + "\n"
    if key == "potential":
        text = text.replace(HEAD, HEAD.replace("g: 9.81}", "g: 9.81, k: 1}"))
    line = text.splitlines().index(line_text) + 1
    output = check(tmp_path, text)
    written = {"potential": "xdot", "definitions": "xdot", "forces": "x_dot", "constraints": "vx"}[key]
    assert output.splitlines()[0].startswith(f"f.yaml:{line}:{column}: error: ")
    assert output.splitlines()[0].endswith(f"unknown name '{written}'")
    assert output.splitlines()[1] == VELOCITY_HINT


def test_a_prime_is_not_a_syntax_error(tmp_path: Path) -> None:
    output = check(tmp_path, HEAD + "kinetic: m*x'**2/2\n" + CONSTRAINT)
    assert output == "f.yaml:4:12: error: in 'kinetic': \"x'\": a prime is not a derivative in holocon\n" + VELOCITY_HINT


def test_two_primes_suggest_ddot(tmp_path: Path) -> None:
    output = check(tmp_path, HEAD + KINETIC + "potential: m*g*y + y''\n" + CONSTRAINT)
    assert output == (
        "f.yaml:5:20: error: in 'potential': \"y''\": a prime is not a derivative in holocon\n"
        "  hint: did you mean 'ddot(y)'? The acceleration of y is written ddot(y)"
    )


def test_xddot_suggests_ddot(tmp_path: Path) -> None:
    output = check(tmp_path, HEAD + KINETIC + "potential: m*g*y + xddot\n" + CONSTRAINT)
    assert output == (
        "f.yaml:5:20: error: in 'potential': unknown name 'xddot'\n"
        "  hint: did you mean 'ddot(x)'? The acceleration of x is written ddot(x)"
    )


@pytest.mark.parametrize(("key", "meant"), [("xdot", "x"), ("ydot", "y"), ("x'", "x"), ("vy", "y"), ("x_dot", "x")])
def test_initial_velocity_names_suggest_the_coordinate_meant(tmp_path: Path, key: str, meant: str) -> None:
    output = check(tmp_path, HEAD + KINETIC + CONSTRAINT + f"initial:\n  {key}: 0\n")
    assert output == (
        f"f.yaml:8:3: error: 'initial' names '{key}', which is not a coordinate or its velocity\n"
        f"  hint: did you mean 'dot({meant})'? The velocity of {meant} is written dot({meant})"
    )


def test_the_nearest_name_is_sought_for_what_was_meant(tmp_path: Path) -> None:
    text = HEAD.replace("[x, y]", "[theta, phi]") + "kinetic: m*thetdot**2/2 + dot(phi)**2\nconstraints: []\n"
    assert check(tmp_path, text) == (
        "f.yaml:4:12: error: in 'kinetic': unknown name 'thetdot'\n"
        "  hint: did you mean 'dot(theta)'? The velocity of theta is written dot(theta)"
    )
    assert meant_derivative("phid", ["theta", "phi"]) == ("dot", "phi")
    assert meant_derivative("omega", ["theta", "phi"]) is None  # not a derivative spelling: the plain hint speaks
    assert meant_derivative("d", ["x"]) is None


def test_a_definition_velocity_is_suggested_too(tmp_path: Path) -> None:
    text = HEAD + "definitions: {r: sqrt(x**2 + y**2)}\n" + KINETIC + "potential: m*g*y + rdot\n" + CONSTRAINT
    assert check(tmp_path, text) == (
        "f.yaml:6:20: error: in 'potential': unknown name 'rdot'\n"
        "  hint: did you mean 'dot(r)'? The velocity of r is written dot(r)"
    )


INEQUALITY_HINT = (
    "  hint: an inequality is a unilateral constraint (one that can come apart, like a contact), which holocon does not"
    " model; write an equation 'lhs = rhs'"
)


@pytest.mark.parametrize(("operator", "column"), [("<=", 17), (">=", 17), ("<", 17), (">", 17)])
def test_an_inequality_constraint_has_its_own_message(tmp_path: Path, operator: str, column: int) -> None:
    output = check(tmp_path, HEAD + KINETIC + f"constraints:\n  - x**2 + y**2 {operator} l**2\n")
    assert output == (
        f"f.yaml:6:{column}: error: constraint 1 is an inequality ('{operator}'): holocon's constraints are equations"
        f" f(q, t) = 0\n{INEQUALITY_HINT}"
    )


def test_double_equals_asks_for_one(tmp_path: Path) -> None:
    output = check(tmp_path, HEAD + KINETIC + "constraints:\n  - x**2 = 1 - y**2\n  - x**2 + y**2 == l**2\n")
    assert output == "f.yaml:7:17: error: constraint 2 uses '==': an equation is written with one '='\n  hint: write 'lhs = rhs'"


def test_two_equals_point_at_the_second(tmp_path: Path) -> None:
    output = check(tmp_path, HEAD + KINETIC + "constraints:\n  - x**2 = y**2 = l**2\n")
    assert output == "f.yaml:6:17: error: a constraint has at most one '='\n  hint: write 'lhs = rhs' or an expression meaning '= 0'"


def test_messages_through_a_real_process(tmp_path: Path) -> None:
    path = tmp_path / "bead.yaml"
    path.write_text(HEAD + "kinetic: m*(x'**2 + dot(y)**2)/2\n" + "constraints:\n  - x**2 + y**2 <= l**2\n")
    result = run_holocon("derive", str(path), text=True)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith(f"{path}:4:13: error: in 'kinetic': \"x'\": a prime is not a derivative in holocon\n")
    path.write_text(HEAD + KINETIC + "constraints:\n  - x**2 + y**2 <= l**2\n")
    result = run_holocon("derive", str(path), text=True)
    assert result.returncode == 1
    assert result.stderr.startswith(f"{path}:6:17: error: constraint 1 is an inequality ('<=')")


def test_strings_and_names_keep_their_old_messages(tmp_path: Path) -> None:
    assert "strings are not allowed in expressions" in check(tmp_path, HEAD + "kinetic: m*'abc'\n" + CONSTRAINT)
    output = check(tmp_path, HEAD + "kinetic: m*gg*dot(x)**2\n" + CONSTRAINT)
    assert output.endswith("hint: did you mean 'g'? Or declare 'gg' under parameters, coordinates or definitions.")


def test_a_name_in_a_constant_is_not_sent_to_be_declared(tmp_path: Path) -> None:
    # mu and parameter values are constants: declaring the name (a parameter called t is refused) cannot help
    damped = check(tmp_path, HEAD + "mu: 0.02*t\n" + KINETIC + "potential: m*g*y\n" + CONSTRAINT + "initial:\n  x: 0.5\n")
    assert damped.splitlines() == [
        "f.yaml:4:10: error: in 'mu': unknown name 't'",
        ("  hint: 'mu' must be a number or a constant expression such as pi/6, without names; what changes in time"
         " belongs in the Lagrangian or the forces"),
    ]
    value = check(tmp_path, "name: bead\ncoordinates: [x, y]\nparameters: {m: 1, l: 1, g: 2*m}\n" + KINETIC + CONSTRAINT)
    assert value.splitlines()[1] == "  hint: the value of parameter 'g' must be a number or a constant expression such as pi/6, without names"
