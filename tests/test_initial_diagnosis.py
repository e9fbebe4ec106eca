"""Initial states diagnosed, not just refused (issue 27): which constraint cannot be met, which given or file
values make it so and what they would have to be; tangencies solved exactly, ties said, values rounded only
where the constraint gives the rounded value."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from conftest import PENDULUM_LENGTH_TEXT
from helpers import invoke

from holocon.io.load import load_system, load_system_text
from holocon.numeric.initial import consistent_initial_state
from holocon.numeric.model import build_numeric_model


def test_double_pendulum_names_the_second_rod_and_both_values() -> None:
    result = invoke("solve", "double-pendulum", "--initial", "x1=0.1", "--samples", "2")
    assert result.exit_code == 2
    assert result.output == (
        "double-pendulum: error: the initial values violate constraint 2 (-l2**2 + (-x1 + x2)**2 + (-y1 + y2)**2 = 0):"
        " it cannot be met with x1 = 0.1 (given) and x2 = 1.2 (from the file)\n"
        "  hint: change one of them: with x2 = 1.2, x1 must be at least 0.2; with x1 = 0.1, x2 must be at most 1.1\n"
    )


def test_a_value_outside_the_constraint_gets_its_bound() -> None:
    result = invoke("solve", "pendulum", "--initial", "x=2", "--samples", "2")
    assert result.exit_code == 2
    assert result.output == (
        "pendulum: error: the initial value x = 2 (given) is outside what constraint 1 (-l**2 + x**2 + y**2 = 0)"
        " allows: x must be at most 1\n  hint: give x a value of at most 1\n"
    )


def test_a_file_value_outside_the_constraint_is_a_file_error(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(PENDULUM_LENGTH_TEXT + "initial: {x: -2}\n")
    result = invoke("solve", str(path), "--samples", "2")
    assert result.exit_code == 1
    assert result.output == (
        f"{path}:8:1: error: the initial value x = -2 (from the file) is outside what constraint 1"
        " (-l**2 + x**2 + y**2 = 0) allows: x must be at least -1\n  hint: give x a value of at least -1\n"
    )


def test_bounds_on_other_systems_match_the_geometry(tmp_path: Path) -> None:
    """A bead on a sphere of radius R (|z| <= R) and a double pendulum of unequal rods (|x2 - x1| <= l2)."""
    sphere = load_system_text(
        "name: s\ncoordinates: [x, y, z]\nparameters: {m: 1, R: 1.5, g: 9.81}\nkinetic: m*(dot(x)**2 + dot(y)**2 + dot(z)**2)/2\n"
        "potential: m*g*z\nconstraints:\n  - x**2 + y**2 + z**2 = R**2\n", "s.yaml",
    )
    model = build_numeric_model(sphere)
    p = np.array([1.0, 1.5, 9.81])
    try:
        consistent_initial_state(model, p, {"z": 2.0}, ["z"])
    except Exception as error:  # noqa: BLE001 - the message is what is checked
        assert str(error.message).endswith("allows: z must be at most 1.5")
        assert error.hint == "give z a value of at most 1.5"
    else:
        raise AssertionError("z = 2 on a sphere of radius 1.5 was accepted")
    double = build_numeric_model(load_system("double-pendulum"))
    p = np.array([1.0, 1.0, 1.0, 0.5, 9.81])  # l2 = 0.5: x2 - x1 <= 0.5 and x1 >= x2 - 0.5
    try:
        consistent_initial_state(double, p, {"x1": 0.2, "x2": 1.0}, ["x2"])
    except Exception as error:  # noqa: BLE001
        assert "violate constraint 2" in error.message and "x1 = 0.2 (from the file) and x2 = 1 (given)" in error.message
        assert error.hint == "change one of them: with x2 = 1, x1 must be at least 0.5; with x1 = 0.2, x2 must be at most 0.7"
    else:
        raise AssertionError("x2 - x1 = 0.8 with l2 = 0.5 was accepted")


def test_over_determined_values_name_both_and_the_values_they_force() -> None:
    result = invoke("solve", "pendulum", "--initial", "x=0.5", "--initial", "y=0.5", "--samples", "2")
    assert result.exit_code == 2
    assert "it cannot be met with x = 0.5 (given) and y = 0.5 (given)" in result.output
    assert "with y = 0.5, x must be 0.866025" in result.output and "or give fewer initial values" in result.output


def test_a_tangency_gives_exact_zeros() -> None:
    result = invoke("solve", "pendulum", "--initial", "x=1", "--samples", "2", "-f", "json")
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    assert document["initial"] == {"x": 1.0, "y": 0.0, "dot(x)": 0.0, "dot(y)": 0.0}
    assert document["warnings"] == []
    assert document["samples"]["lambda_1"][0] == 0.0
    model = build_numeric_model(load_system("double-pendulum"))
    state = consistent_initial_state(model, np.array([1.0, 1, 1, 1, 9.81]), {"x1": 1.0, "x2": 1.2})
    assert state.q[1] == 0.0 and math.isclose(state.q[3], -math.sqrt(1 - (1.2 - 1.0) ** 2), rel_tol=1e-14)


def test_a_tie_in_potential_energy_is_said(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(PENDULUM_LENGTH_TEXT)
    result = invoke("solve", str(path), "--samples", "2")
    assert result.exit_code == 0
    assert result.output.splitlines()[0] == (
        f"{path}: warning: the constraints allow several initial positions with y = 0 (not given); took x = -1 over x = 1"
        " (a tie: equal potential energy); give x in the initial values to choose"
    )


def test_values_rounded_only_where_the_constraint_gives_them() -> None:
    model = build_numeric_model(load_system("pendulum"))
    p = np.array([1.0, 1.0, 9.81])
    assert consistent_initial_state(model, p, {"x": 0.6}).q[1] == -0.8  # Newton gives -0.8000000000000009
    assert consistent_initial_state(model, p, {"x": 0.28}).q[1] == -0.96
    assert consistent_initial_state(model, p, {"x": 0.5}).q[1] == -math.sqrt(0.75)  # kept to the last digit


BEAD = """\
name: b
coordinates: [x, y]
parameters: {m: 1, g: 9.81}
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
"""


def test_a_constraint_python_cannot_evaluate_at_a_trial_point_is_diagnosed_not_an_internal_error(tmp_path: Path) -> None:
    """A division by zero or a complex power at a point the diagnosis tries counts as no value there, as in a batch."""
    cases = {
        "  - y - 1/x\ninitial: {x: 1, y: 2}\n": "with y = 2, x must be 0.5; with x = 1, y must be 1",
        "  - y - x**(3/2)\ninitial: {x: -1, y: 1}\n": "the initial values violate constraint 1",
    }
    for number, (tail, message) in enumerate(cases.items()):
        path = tmp_path / f"b{number}.yaml"
        path.write_text(BEAD + tail)
        result = invoke("solve", str(path), "--samples", "2")
        assert result.exit_code == 1, result.output
        assert "internal error" not in result.output and message in result.output
        assert result.output.startswith(f"{path}:8:1: error: ")


def test_the_model_gives_nan_where_python_cannot_evaluate_a_constraint() -> None:
    model = build_numeric_model(load_system_text(BEAD + "  - y - 1/x + (y - 3)**(3/2)\n"))
    p = np.array([1.0, 9.81])
    assert np.isnan(model.constraint_values(0.0, np.array([0.0, 4.0]), p)).all()  # 1/0
    assert np.isnan(model.constraint_values(0.0, np.array([1.0, 2.0]), p)).all()  # (-1)**1.5 is complex in Python
    assert np.isnan(model.jacobian_matrix(0.0, np.array([0.0, 4.0]), p)).any()
    assert np.isfinite(model.constraint_values(0.0, np.array([1.0, 4.0]), p)).all()


def test_a_newton_run_off_to_infinity_is_no_root(tmp_path: Path) -> None:
    """y - 1/x = 0 with y = 2: from the usual starts Newton runs to x -> -1e15, where f is still 2 but small
    against |x|; that is refused by solve and by a sweep's batch alike, not taken as an initial state."""
    path = tmp_path / "b.yaml"
    path.write_text(BEAD + "  - y - 1/x\ninitial: {y: 2}\n")
    result = invoke("solve", str(path), "--samples", "2")
    assert result.exit_code == 1 and "no initial state meeting the constraints was found" in result.output
    swept = invoke("sweep", str(path), "--initial", "y=1:2:2", "--t-end", "0.1", "-f", "jsonl")
    rows = [json.loads(line) for line in swept.stdout.splitlines() if line.startswith("{")]
    assert [row["status"] for row in rows] == ["ok", "failed"]
    assert "no initial state meeting the constraints was found" in rows[1]["message"]
    assert abs(rows[0]["x"] * rows[0]["y"] - 1) < 1e-9  # y = 1 has its root (x = 1) and keeps it
