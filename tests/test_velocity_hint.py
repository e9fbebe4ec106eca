"""Given velocities that violate the velocity constraints (session 12, finding F12): the refusal's hint gives the
values that would be consistent, to paste into the file or the command line; checked against the constraint's
own time derivative, worked out by hand, and against the model's residuals once pasted."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import invoke

from holocon.errors import HoloconError, SystemFileError, UsageError
from holocon.io.load import load_system
from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values
from holocon.numeric.model import build_numeric_model

# the pendulum of finding F12: a bob on a rod of length l whose pivot moves as A cos(nu t)
KAPITZA = """\
name: kapitza-cart
coordinates: [x, y]
parameters:
  m: 0.3
  l: 0.45
  A: 0.021
  nu: 93.0
  g: 9.81
mu: 0.02
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + (y - A*cos(nu*t))**2 = l**2
initial:
  x: 0.2
  dot(x): 1.0
  dot(y): DY
"""
DOUBLE = """\
name: double
coordinates: [x1, y1, x2, y2]
parameters: {m: 1, l1: 1, l2: 0.8, g: 9.81}
kinetic: m*(dot(x1)**2 + dot(y1)**2 + dot(x2)**2 + dot(y2)**2)/2
potential: m*g*(y1 + y2)
constraints:
  - x1**2 + y1**2 = l1**2
  - (x2 - x1)**2 + (y2 - y1)**2 = l2**2
initial: {x1: 0.6, x2: 1.1}
"""
HINT = re.compile(r"use (.*), consistent with the other initial values; or give fewer initial values")


def _state(text: str, overrides: dict[str, float]):
    """The model, parameters and initial values of the file `text` with `overrides` (given by the caller)."""
    from holocon.io.load import load_system_text

    system = load_system_text(text)
    model = build_numeric_model(system)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    return model, p, initial_values(system, numbers, overrides)


def _hinted(error: HoloconError) -> dict[str, float]:
    """The values the hint proposes, by name."""
    found = HINT.search(error.hint or "")
    assert found, error.hint
    return {name: float(value) for name, value in (pair.split(" = ") for pair in found.group(1).split(", "))}


def test_the_hint_gives_the_velocity_the_constraint_needs(tmp_path: Path) -> None:
    path = tmp_path / "kapitza.yaml"
    path.write_text(KAPITZA.replace("DY", "1.0"))
    result = invoke("solve", str(path), "--t-end", "0.1", "--samples", "3", "--no-cache")
    assert result.exit_code != 0
    assert "residual -0.406 at t = 0" in result.output
    # the constraint's derivative at t = 0 (the pivot at rest there): 2 x dx + 2 (y - A) dy = 0, with
    # y - A = -sqrt(l^2 - x^2) on the lower root
    x, l = 0.2, 0.45
    expected = -x * 1.0 / (-math.sqrt(l**2 - x**2))
    hinted = re.search(r"use dot\(y\) = (\S+), consistent", result.output)
    assert hinted, result.output
    assert float(hinted.group(1)) == pytest.approx(expected, rel=1e-14)
    # pasted into the file, the state is accepted as it is: no projection, no error
    path.write_text(KAPITZA.replace("DY", hinted.group(1)))
    pasted = invoke("solve", str(path), "--t-end", "0.1", "--samples", "3", "--no-cache")
    assert pasted.exit_code == 0, pasted.output
    assert "projected" not in pasted.output


def test_a_callers_velocities_get_the_hint_as_a_usage_error() -> None:
    model, p, values = _state(KAPITZA.replace("DY", "0.0"), {"dot(y)": 2.5})
    with pytest.raises(UsageError) as raised:
        consistent_initial_state(model, p, values, ["dot(y)"])
    assert list(_hinted(raised.value)) == ["dot(y)"]


@pytest.mark.parametrize(("given", "solved"), [
    # one velocity too many: dot(x2), dot(y2) alone cannot meet both constraints, so dot(y1) changes with dot(x2)
    ({"dot(x1)": 0.3, "dot(y1)": 1.0}, {"dot(y1)", "dot(x2)"}),
    # all four: two change, those of the coordinates the positions solve (y1, y2)
    ({"dot(x1)": 0.3, "dot(y1)": 1.0, "dot(x2)": -0.2, "dot(y2)": 0.4}, {"dot(y1)", "dot(y2)"}),
    # three: dot(x1), not given, and dot(y1)
    ({"dot(y1)": 2.0, "dot(x2)": -0.2, "dot(y2)": 0.4}, {"dot(x1)", "dot(y1)"}),
])
def test_any_number_of_given_velocities_get_consistent_values(given: dict[str, float], solved: set[str]) -> None:
    model, p, values = _state(DOUBLE, given)
    with pytest.raises(UsageError) as raised:
        consistent_initial_state(model, p, values, list(given))
    hinted = _hinted(raised.value)
    assert set(hinted) == solved and len(hinted) == model.m
    # pasted, the values are a consistent state: kept to rounding (no projection worth a warning), residuals ~ 0
    pasted = {**given, **hinted}
    state = consistent_initial_state(model, p, {**values, **hinted}, list(pasted))
    assert not any("projected" in note for note in state.warnings)
    names = model.info.coordinate_names
    assert [state.qd[names.index(name[4:-1])] for name in pasted] == pytest.approx(list(pasted.values()), rel=1e-13, abs=1e-13)
    position, velocity = model.residuals(0.0, state.q, state.qd, p)
    assert np.abs(position).max() <= 1e-12 and np.abs(velocity).max() <= 1e-12
    # and the velocity residual of the hinted values themselves, J qd + df/dt at the solved positions
    qd = np.array([pasted.get(f"dot({name})", 0.0) for name in names])
    assert np.abs(model.residuals(0.0, state.q, qd, p)[1]).max() <= 1e-12
    if solved == {"dot(y1)", "dot(y2)"}:  # by hand: x1 dx1 + y1 dy1 = 0, (x2 - x1)(dx2 - dx1) + (y2 - y1)(dy2 - dy1) = 0
        x1, y1, x2, y2 = state.q
        dy1 = -x1 * given["dot(x1)"] / y1
        dy2 = dy1 - (x2 - x1) * (given["dot(x2)"] - given["dot(x1)"]) / (y2 - y1)
        assert [hinted["dot(y1)"], hinted["dot(y2)"]] == pytest.approx([dy1, dy2], rel=1e-14)


def test_a_files_own_velocities_are_refused_with_the_hint_at_the_file(tmp_path: Path) -> None:
    path = tmp_path / "kapitza.yaml"
    path.write_text(KAPITZA.replace("DY", "1.0"))
    system = load_system(str(path))
    model = build_numeric_model(system)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    with pytest.raises(SystemFileError) as raised:
        consistent_initial_state(model, p, initial_values(system, numbers, {}))
    assert list(_hinted(raised.value)) == ["dot(y)"]
