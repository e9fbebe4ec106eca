"""A newcomer's mistakes that used to get no advice or advice pointing elsewhere (session 12, findings F8-F11): a
negative kinetic energy, a count printed with a plural noun, a tab or a line indented too deep in the YAML, and
`dot x` without parentheses; each through a real file and the real command line, exact wording and file:line:col."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PENDULUM_LENGTH_TEXT
from helpers import invoke

from holocon.io.load import load_system
from holocon.numeric.initial import consistent_initial_state, consistent_initial_states
from holocon.numeric.model import build_numeric_model

NEGATIVE = """\
name: signtypo
coordinates: [x]
parameters: {m: 1, k: 2}
kinetic: -m*dot(x)**2/2
potential: k*x**2/2
initial: {x: 1}
"""
# indefinite: the matrix of T = (dx^2 - 3 dy^2 + 4 dx dy)/2 is [[1, 2], [2, -3]], eigenvalues -1 +- 2 sqrt(2)
INDEFINITE = """\
name: indefinite
coordinates: [x, y]
parameters: {m: 1, k: 2}
kinetic: m*(dot(x)**2 - 3*dot(y)**2 + 4*dot(x)*dot(y))/2
potential: k*(x**2 + y**2)/2
initial: {x: 1}
"""
# on the circle only the tangent velocity (-y, x) counts: T = (x^2 - y^2) v^2/2, negative where |x| > |y|
CONSTRAINED = """\
name: hyperbolic-bead
coordinates: [x, y]
parameters: {m: 1, l: 1, g: 9.81}
lagrangian: m*(dot(x)**2 - dot(y)**2)/2 - m*g*y
constraints:
  - x**2 + y**2 = l**2
initial: {x: X}
"""
WARNING = (
    "the kinetic energy is negative {where} at the initial state (the mass matrix is not positive definite),"
    " so a motion that should oscillate may grow exponentially: check the sign of {what}"
)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "f.yaml"
    path.write_text(text)
    return path


def _warnings(tmp_path: Path, text: str) -> tuple[str, ...]:
    """The initial state's warnings of the file holding `text`, with the file's initial values."""
    system = load_system(str(_write(tmp_path, text)))
    model = build_numeric_model(system)
    p = np.array([float(parameter.value) for parameter in system.parameters])
    values = {key: float(value) for key, value in system.initial.items()}
    return consistent_initial_state(model, p, values).warnings


def test_a_negative_kinetic_energy_is_warned_naming_the_coordinate(tmp_path: Path) -> None:
    path = _write(tmp_path, NEGATIVE)
    result = invoke("solve", str(path), "--t-end", "0.5", "--samples", "3", "--no-cache")
    assert result.exit_code == 0, result.output
    expected = WARNING.format(where="for motion along x alone", what="'kinetic'")
    assert f"{path}: warning: {expected}" in result.output


def test_an_indefinite_kinetic_energy_names_a_direction(tmp_path: Path) -> None:
    # the negative eigenvector of [[1, 2], [2, -3]] is (1 - sqrt(2), 1)
    where = "for some velocities (dot(x) = -0.414, dot(y) = 1)"
    assert _warnings(tmp_path, INDEFINITE) == (WARNING.format(where=where, what="'kinetic'"),)


def test_only_the_velocities_the_constraints_allow_count(tmp_path: Path) -> None:
    # x = 0.3: the tangent (0.954, 0.3) has positive kinetic energy although M = diag(1, -1)
    assert not any("kinetic" in note for note in _warnings(tmp_path, CONSTRAINED.replace("X", "0.3")))
    # x = 0.9, y = -0.436: the tangent (0.436, 0.9), scaled to (0.484, 1), has negative kinetic energy
    notes = _warnings(tmp_path, CONSTRAINED.replace("X", "0.9"))
    where = "for some velocities (dot(x) = 0.484, dot(y) = 1)"
    assert notes[-1] == WARNING.format(where=where, what="the kinetic terms of 'lagrangian'")


def test_a_positive_kinetic_energy_gives_no_such_warning(tmp_path: Path) -> None:
    assert _warnings(tmp_path, NEGATIVE.replace("-m*", "m*")) == ()


@pytest.mark.parametrize("text", [NEGATIVE, CONSTRAINED.replace("X", "0.9")], ids=["free", "constrained"])
def test_a_sweeps_initial_states_warn_as_the_single_run(tmp_path: Path, text: str) -> None:
    system = load_system(str(_write(tmp_path, text)))
    model = build_numeric_model(system)
    p = np.array([float(parameter.value) for parameter in system.parameters])
    runs = [{key: float(value) * scale for key, value in system.initial.items()} for scale in (1.0, 0.95)]
    batch = consistent_initial_states(model, [p, p], runs, [[], []])
    for values, state in zip(runs, batch):
        single = consistent_initial_state(model, p, values)
        assert state.warnings == single.warnings
        assert any("kinetic energy is negative" in note for note in state.warnings)


def _check(tmp_path: Path, text: str) -> str:
    path = _write(tmp_path, text)
    result = invoke("check", str(path))
    assert result.exit_code == 1, result.output
    return result.output.replace(str(path), "f.yaml").strip()


def test_a_count_of_one_takes_a_singular_noun(tmp_path: Path) -> None:
    text = "name: s\ncoordinates: [x, y]\nindependent: [x, y]\nparameters: {m: 1, l: 1}\n" \
        "kinetic: m*(dot(x)**2 + dot(y)**2)/2\npotential: 0\nconstraints:\n  - x**2 + y**2 = l**2\n"
    assert _check(tmp_path, text) == (
        "f.yaml:3:14: error: 'independent' lists 2 coordinates; 2 coordinates with 1 constraint leave 1\n"
        "  hint: list exactly 1"
    )


LAYOUT_MISTAKES = {
    "a tab in the indentation says use spaces": (
        "name: s\ncoordinates: [x]\nparameters:\n\tm: 1\nkinetic: m*dot(x)**2/2\n",
        ("f.yaml:4:1: error: invalid YAML: found character '\\t' that cannot start any token\n"
         "  hint: indent with spaces, not tabs (YAML does not allow tabs in indentation)"),
    ),
    "a line indented too deep says so": (
        "name: s\ncoordinates: [x]\nparameters:\n  m: 1\n   l: 1\nkinetic: m*dot(x)**2/2\n",
        ("f.yaml:5:5: error: invalid YAML: mapping values are not allowed here\n"
         "  hint: this line is indented deeper than the line above it, whose key already has a value: indent it like that key"),
    ),
    "a line indented too little says so": (
        "name: s\ncoordinates: [x]\nparameters:\n  m: 1\n l: 1\nkinetic: m*dot(x)**2/2\n",
        ("f.yaml:5:2: error: invalid YAML: expected <block end>, but found '<block mapping start>'\n"
         "  hint: this line's indentation matches no key above it: indent the keys of one mapping equally"),
    ),
}


@pytest.mark.parametrize("mistake", sorted(LAYOUT_MISTAKES))
def test_a_yaml_layout_mistake_gets_a_hint_about_the_layout(tmp_path: Path, mistake: str) -> None:
    text, expected = LAYOUT_MISTAKES[mistake]
    assert _check(tmp_path, text) == expected


HEAD = "name: s\ncoordinates: [x, y]\nparameters: {m: 1}\npotential: 0\n"


def test_dot_without_parentheses_points_at_the_name(tmp_path: Path) -> None:
    assert _check(tmp_path, HEAD + "kinetic: m*(dot x**2 + dot(y)**2)/2\n") == (
        "f.yaml:5:17: error: in 'kinetic': syntax error: 'dot x' without parentheses\n  hint: write dot(x)"
    )


def test_a_missing_operator_points_at_the_second_operand(tmp_path: Path) -> None:
    assert _check(tmp_path, HEAD + "kinetic: m*x y\n") == (
        "f.yaml:5:14: error: in 'kinetic': syntax error: an operator is missing between 'x' and 'y'\n"
        "  hint: write * for a product"
    )




def _projected(tmp_path: Path, text: str, values: dict[str, float]) -> np.ndarray:
    system = load_system(str(_write(tmp_path, text)))
    state = consistent_initial_state(build_numeric_model(system), np.array([1.0, 1.0, 9.81]), values)
    assert any("projected onto the constraints" in note for note in state.warnings)
    assert abs(state.q @ state.q - 1.0) < 1e-14
    return state.q


def test_a_projection_moves_only_the_coordinate_the_constraint_is_most_sensitive_to(tmp_path: Path) -> None:
    # |y| > |x|: moving y alone takes up the rounding with the smallest move, and x stays as written
    q = _projected(tmp_path, PENDULUM_LENGTH_TEXT, {"x": 0.5, "y": -0.866})
    assert q[0] == 0.5 and q[1] == pytest.approx(-np.sqrt(0.75), abs=1e-15)


def test_a_projection_moves_the_declared_dependent_coordinate(tmp_path: Path) -> None:
    # |x| > |y| would pick x; `independent: [x]` keeps x and moves y
    values = {"x": 0.866, "y": -0.5}
    unchosen = _projected(tmp_path, PENDULUM_LENGTH_TEXT, values)
    assert unchosen[1] == -0.5 and unchosen[0] != 0.866
    q = _projected(tmp_path, PENDULUM_LENGTH_TEXT + "independent: [x]\n", values)
    assert q[0] == 0.866 and q[1] == pytest.approx(-np.sqrt(1 - 0.866**2), abs=1e-15)
