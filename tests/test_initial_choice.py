"""The initial state of a closed loop: assemblies whole turns apart are one, a guess gets the consistent state nearby.

A four-bar with unequal links (tests/systems/checked/fourbar.yaml, t1 given) has two assemblies, the open and the
crossed one. Newton from far starts lands on them whole turns away; those are the same positions and must not be
offered as choices. Independent check: the two assemblies from the loop-closure equations by hand (the circle of
radius b about the crank's end meets the circle of radius c about the ground pivot in two points).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
import yaml
from helpers import REPO, invoke

FOURBAR = REPO / "tests" / "systems" / "checked" / "fourbar.yaml"


def _assemblies(a: float, b: float, c: float, d: float, t1: float) -> list[tuple[float, float]]:
    """(t2, t3) of both assemblies: B = a(cos t1, sin t1), C on both circles |C - B| = b and |C - (d, 0)| = c."""
    bx, by = a * math.cos(t1), a * math.sin(t1)
    dx, dy = d - bx, -by
    distance = math.hypot(dx, dy)
    along = (b * b - c * c + distance * distance) / (2 * distance)
    across = math.sqrt(b * b - along * along)
    found = []
    for sign in (1, -1):
        cx = bx + (along * dx - sign * across * dy) / distance
        cy = by + (along * dy + sign * across * dx) / distance
        found.append((math.atan2(cy - by, cx - bx), math.atan2(cy, cx - d)))
    return found


def _positions(warning: str) -> list[tuple[float, float]]:
    return [(float(t2), float(t3)) for t2, t3 in re.findall(r"t2 = (-?[\d.]+), t3 = (-?[\d.]+)", warning)]


def _same_angle(x: float, y: float) -> bool:
    return abs(math.remainder(x - y, 2 * math.pi)) < 1e-4


def test_assemblies_whole_turns_apart_are_listed_once() -> None:
    system = yaml.safe_load(FOURBAR.read_text())
    values = system["parameters"]
    expected = _assemblies(values["a"], values["b"], values["c"], values["d"], system["initial"]["t1"])
    result = invoke("solve", str(FOURBAR), "--samples", "2", "-f", "json")
    assert result.exit_code == 0, result.output
    warnings = [w for w in json.loads(result.stdout)["warnings"] if "several initial positions" in w]
    assert len(warnings) == 1
    listed = _positions(warnings[0])
    assert len(listed) == 2, warnings[0]
    for t2, t3 in expected:
        assert any(_same_angle(t2, u2) and _same_angle(t3, u3) for u2, u3 in listed)
    # each listed within half a turn of where Newton started (the file's values, 0): no whole turns left in them
    assert all(abs(u) <= math.pi + 1e-9 for position in listed for u in position)


@pytest.mark.parametrize("guess", [(-1.17, -2.2), (0.37, 1.4)], ids=["crossed", "open"])
def test_a_guess_of_the_dependent_angles_gets_the_state_nearby(tmp_path: Path, guess: tuple[float, float]) -> None:
    system = yaml.safe_load(FOURBAR.read_text())
    system["initial"].update({"t2": guess[0], "t3": guess[1]})
    path = tmp_path / "guess.yaml"
    path.write_text(yaml.safe_dump(system, sort_keys=False))
    refused = invoke("solve", str(path), "--samples", "2")
    assert refused.exit_code != 0
    hint = re.search(r"use the consistent state nearby, t1 = (\S+), t2 = (\S+), t3 = ([^;\s]+)", refused.output)
    assert hint is not None, refused.output
    t1, t2, t3 = (float(value) for value in hint.groups())
    assert t1 == system["initial"]["t1"]  # the independent angle is kept
    values = system["parameters"]
    nearest = min(_assemblies(values["a"], values["b"], values["c"], values["d"], t1),
                  key=lambda pair: abs(math.remainder(pair[0] - guess[0], 2 * math.pi)))
    assert _same_angle(t2, nearest[0]) and _same_angle(t3, nearest[1])
    # pasting the hint's values into the file solves, in the assembly the user meant
    system["initial"].update({"t2": t2, "t3": t3})
    path.write_text(yaml.safe_dump(system, sort_keys=False))
    solved = invoke("solve", str(path), "--samples", "2", "-f", "json")
    assert solved.exit_code == 0, solved.output
    start = json.loads(solved.stdout)["initial"]
    assert _same_angle(start["t2"], nearest[0]) and _same_angle(start["t3"], nearest[1])


def test_a_wrong_unit_in_the_potential_names_the_parameters_units(tmp_path: Path) -> None:
    path = tmp_path / "units.yaml"
    path.write_text(
        "name: drop\ncoordinates: [y]\nparameters:\n  m: {value: 0.3, unit: kg}\n  g: {value: 9.81, unit: m/s}\n"
        "units: {y: m, t: s}\nkinetic: m*dot(y)**2/2\npotential: m*g*y\ninitial:\n  y: 1.0\n"
    )
    result = invoke("derive", str(path))
    assert result.exit_code != 0
    assert "hint: check the units of m (kg), g (m/s)" in result.output
    assert "dot(" not in result.output.split("hint:")[1]


def test_a_singular_position_is_not_shown_to_be_the_same_turned() -> None:
    # at the pendulum's pivot J = 0 and the accelerations cannot be solved: the comparison says "not the same"
    # (the root is then kept as found) instead of stopping the initial-state search with an internal error
    import numpy as np

    from holocon.io.load import load_system
    from holocon.numeric.initial import _same_state
    from holocon.numeric.model import build_numeric_model

    model = build_numeric_model(load_system("pendulum"))
    p = np.array([parameter.value for parameter in model.info.parameters])
    assert _same_state(model, 0.0, np.array([0.6, -0.8]), np.array([0.6, -0.8]), p)
    assert not _same_state(model, 0.0, np.zeros(2), np.array([2 * math.pi, 0.0]), p)
