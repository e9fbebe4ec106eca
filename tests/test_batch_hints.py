"""A sweep's initial states without the refusals' hints: the same states, warnings and messages, the hint's searches skipped."""

from __future__ import annotations

import numpy as np
from conftest import SYSTEMS_DIR

import holocon
from holocon.errors import HoloconError
from holocon.io.load import load_system
from holocon.numeric.initial import (
    consistent_initial_state,
    consistent_initial_states,
    initial_values,
    parameter_values,
)
from holocon.numeric.model import build_numeric_model


def _grid():
    """The double pendulum over x1 in [-1, 1] x x2 in [-1.5, 1.5]: about 40 % of the runs cannot be assembled."""
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    model = build_numeric_model(system)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    points = [(a, b) for a in np.linspace(-1.0, 1.0, 6) for b in np.linspace(-1.5, 1.5, 6)]
    values = [initial_values(system, numbers, {"x1": float(a), "x2": float(b)}) for a, b in points]
    return system, model, p, points, values


def test_without_hints_the_states_warnings_and_messages_are_the_same():
    _, model, p, _, values = _grid()
    overrides = [["x1", "x2"]] * len(values)
    hinted = consistent_initial_states(model, [p] * len(values), values, overrides)
    plain = consistent_initial_states(model, [p] * len(values), values, overrides, hints=False)
    failed = [k for k, state in enumerate(hinted) if isinstance(state, HoloconError)]
    assert 8 <= len(failed) < len(values)
    for a, b in zip(hinted, plain):
        assert type(a) is type(b)
        if isinstance(a, HoloconError):
            assert a.message == b.message
        else:
            assert (a.q.tobytes(), a.qd.tobytes(), a.warnings) == (b.q.tobytes(), b.qd.tobytes(), b.warnings)
    # the hints that name bounds ("x1 must be at most -0.5") are the ones left out
    bounded = [k for k in failed if "must be" in hinted[k].hint]
    assert bounded and not any("must be" in plain[k].hint for k in failed)


def test_a_single_run_without_hints_says_the_same():
    _, model, p, points, values = _grid()
    k = points.index((1.0, -1.5))
    errors = []
    for hints in (True, False):
        try:
            consistent_initial_state(model, p, values[k], ["x1", "x2"], hints=hints)
        except HoloconError as error:
            errors.append(error)
    assert len(errors) == 2 and errors[0].message == errors[1].message
    assert "must be" in errors[0].hint and "must be" not in errors[1].hint


def test_a_sweeps_failed_rows_carry_the_single_runs_message():
    system, model, p, _, _ = _grid()
    result = holocon.sweep(system, initial={"x1": [1.0, 0.95, 0.2], "x2": [-1.5, 0.5]}, t_end=0.1, samples=2)
    for _, row in result.runs.iterrows():
        given = {"x1": float(row["initial.x1"]), "x2": float(row["initial.x2"])}
        try:
            consistent_initial_state(model, p, initial_values(system, parameter_values(system, {}), given), list(given))
        except HoloconError as error:
            assert (row["status"], row["message"]) == ("failed", f"the initial state failed: {error.message}")
        else:
            assert row["status"] == "ok"
    assert list(result.runs["status"]).count("failed") >= 2
