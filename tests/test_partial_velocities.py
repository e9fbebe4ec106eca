"""Given velocities kept where the unknown ones alone can meet the velocity constraints (issue 25, item 5): no m
unknown velocities have an invertible block (the double pendulum's dot(x2), dot(y2) against the first rod), yet
together they cancel what the given ones leave; they are solved as the smallest that fit, the given ones kept to
the bit, no warning. Checked against the rods' velocity constraints worked out by hand, singly and in a batch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SYSTEMS_DIR
from helpers import invoke
from test_initial_batch import _against_singles

import holocon
from holocon.errors import UsageError
from holocon.io.load import load_system
from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values
from holocon.numeric.model import build_numeric_model

# a double pendulum whose pivot moves as A sin(nu t) and whose second rod's length is l2 (1 + eps sin(nu t)),
# so that both velocity constraints have a df/dt at t = 0; z, on a spring, is in no constraint
DRIVEN = """\
name: driven-double
coordinates: [x1, y1, x2, y2, z]
parameters: {m: 1, l1: 1, l2: 0.8, A: 0.05, nu: 7, eps: 0.1, k: 2, g: 9.81}
kinetic: m*(dot(x1)**2 + dot(y1)**2 + dot(x2)**2 + dot(y2)**2 + dot(z)**2)/2
potential: m*g*(y1 + y2) + k*z**2/2
constraints:
  - (x1 - A*sin(nu*t))**2 + y1**2 = l1**2
  - (x2 - x1)**2 + (y2 - y1)**2 = (l2*(1 + eps*sin(nu*t)))**2
initial: {x1: 0.3, x2: 0.9}
"""


def _double():
    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    return system, build_numeric_model(system)


def _inputs(system, given: dict[str, float]):
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    return p, initial_values(system, numbers, given)


def _upper_velocity(system, model, x1: float, dx1: float, rate: float = 0.0) -> float:
    """dot(y1) on the first rod at x1 (at the position the solve takes), from x1 dx1 + y1 dy1 = rate / 2 (by hand)."""
    p, values = _inputs(system, {"x1": x1})
    y1 = consistent_initial_state(model, p, values, ["x1"]).q[1]
    return float((rate / 2 - x1 * dx1) / y1)


def _smallest_lower(q: np.ndarray, qd: np.ndarray, rate: float = 0.0) -> tuple[float, float]:
    """The smallest (dot(x2), dot(y2)) on the second rod: u (dx2 - dx1) + w (dy2 - dy1) = rate / 2 along (u, w)."""
    u, w = q[2] - q[0], q[3] - q[1]
    c = u * qd[0] + w * qd[1] + rate / 2
    return c * u / (u * u + w * w), c * w / (u * u + w * w)


def test_the_given_upper_velocities_are_kept_and_the_lower_ones_solved() -> None:
    system, model = _double()
    dy1 = _upper_velocity(system, model, 0.3, 0.8)
    given = {"x1": 0.3, "dot(x1)": 0.8, "dot(y1)": dy1}
    p, values = _inputs(system, given)
    state = consistent_initial_state(model, p, values, list(given))
    assert not any("projected" in note for note in state.warnings), state.warnings
    assert (state.qd[0], state.qd[1]) == (0.8, dy1)  # to the bit
    assert state.qd[2:] == pytest.approx(_smallest_lower(state.q, state.qd), rel=1e-14, abs=1e-15)
    position, velocity = model.residuals(0.0, state.q, state.qd, p)
    assert np.abs(velocity).max() <= 1e-14 and np.abs(position).max() <= 1e-14


def test_a_solve_from_them_reports_no_projection() -> None:
    system, model = _double()
    dy1 = _upper_velocity(system, model, 0.3, 0.8)
    result = invoke("solve", str(SYSTEMS_DIR / "double-pendulum.yaml"), "--initial", "x1=0.3", "--initial", "dot(x1)=0.8",
                    "--initial", f"dot(y1)={dy1!r}", "--t-end", "0.05", "--samples", "2", "--no-cache", "-f", "json")
    assert result.exit_code == 0, result.output
    assert "projected" not in result.output


def test_upper_velocities_off_the_first_rod_are_projected_or_refused_as_before() -> None:
    # the lower velocities cannot change the first rod's residual: the projection decides, as before (from the
    # lower velocities at 0; at x1 = 0.6 the rods are in line, so the second rod's residual is 0 there): within
    # 0.1 % projected with the warning (the given values move), beyond it refused with the hint
    system, model = _double()
    dy1 = _upper_velocity(system, model, 0.6, 0.8)
    near = {"x1": 0.6, "dot(x1)": 0.8, "dot(y1)": dy1 + 1e-5}
    p, values = _inputs(system, near)
    state = consistent_initial_state(model, p, values, list(near))
    assert any("initial velocities projected" in note for note in state.warnings)
    assert state.qd[1] != near["dot(y1)"]
    assert np.abs(model.residuals(0.0, state.q, state.qd, p)[1]).max() <= 1e-12
    far = {**near, "dot(y1)": dy1 + 0.5}
    p, values = _inputs(system, far)
    with pytest.raises(UsageError, match="violate the time derivative of constraint") as raised:
        consistent_initial_state(model, p, values, list(far))
    assert "consistent with the other initial values" in (raised.value.hint or "")


def test_a_lone_unknown_velocity_that_cannot_meet_both_rods_is_not_taken() -> None:
    # dot(y2) alone unknown has a nonzero column (the second rod), but the first rod's residual is out of its reach:
    # the given velocities are projected by what is theirs (1e-5), or refused naming the first rod
    system, model = _double()
    dy1 = _upper_velocity(system, model, 0.3, 0.8)
    given = {"x1": 0.3, "dot(x1)": 0.8, "dot(y1)": dy1 + 1e-5, "dot(x2)": 0.1}
    p, values = _inputs(system, given)
    projected = consistent_initial_state(model, p, values, list(given))
    assert any("projected onto the velocity constraints (moved by 1e-05)" in note for note in projected.warnings)
    assert np.abs(model.residuals(0.0, projected.q, projected.qd, p)[1]).max() <= 1e-12
    far = {**given, "dot(y1)": dy1 + 0.1}
    p, values = _inputs(system, far)
    with pytest.raises(UsageError, match=r"violate the time derivative of constraint 1 .*: residual"):
        consistent_initial_state(model, p, values, list(far))
    # with dot(y1) on the first rod, dot(y2) alone fits the second: kept, dot(y2) from the rod by hand
    exact = {**given, "dot(y1)": dy1}
    p, values = _inputs(system, exact)
    state = consistent_initial_state(model, p, values, list(exact))
    assert not state.warnings or not any("projected" in note for note in state.warnings)
    assert list(state.qd[:3]) == [0.8, dy1, 0.1]
    u, w = state.q[2] - state.q[0], state.q[3] - state.q[1]
    assert state.qd[3] == pytest.approx(dy1 - u * (0.1 - 0.8) / w, rel=1e-14)


def test_time_dependent_constraints_the_unknowns_cancel_the_rates_too() -> None:
    system = holocon.load_system_text(DRIVEN)
    model = build_numeric_model(system)
    numbers = parameter_values(system, {})
    A, nu, l2, eps = (numbers[name] for name in ("A", "nu", "l2", "eps"))
    # at t = 0 the rates: d/dt of rod 1 is -2 x1 A nu (the pivot at 0, moving at A nu); of rod 2, -2 l2^2 eps nu
    p, values = _inputs(system, {"x1": 0.3})
    y1 = consistent_initial_state(model, p, values, ["x1"]).q[1]
    dy1 = (0.3 * A * nu - 0.3 * 0.6) / y1  # x1 (dx1 - A nu) + y1 dy1 = 0
    given = {"x1": 0.3, "dot(x1)": 0.6, "dot(y1)": dy1}
    p, values = _inputs(system, given)
    state = consistent_initial_state(model, p, values, list(given))
    assert not any("projected" in note for note in state.warnings), state.warnings
    assert (state.qd[0], state.qd[1]) == (0.6, dy1)
    assert state.qd[4] == 0.0  # in no constraint: not moved from 0
    assert state.qd[2:4] == pytest.approx(_smallest_lower(state.q, state.qd, 2 * l2**2 * eps * nu), rel=1e-14)
    assert np.abs(model.rate_values(0.0, state.q, p)).min() > 0.1  # the rates are not 0: they were cancelled
    assert np.abs(model.residuals(0.0, state.q, state.qd, p)[1]).max() <= 1e-14
    # the batch: a grid of x1, the first rod's dot(y1) fitted (kept) or off by 1 (refused)
    runs = []
    for x1 in (0.2, 0.3, 0.45):
        p, values = _inputs(system, {"x1": x1})
        q = consistent_initial_state(model, p, values, ["x1"]).q
        fitted = (x1 * A * nu - x1 * 0.6) / q[1]
        runs += [({}, {"x1": x1, "dot(x1)": 0.6, "dot(y1)": float(fitted) + offset}) for offset in (0.0, 1.0)]
    singles = _against_singles(system, model, runs)[3]
    assert [isinstance(state, UsageError) for state in singles] == [False, True] * 3
    assert not any("projected" in note for state in singles[0::2] for note in state.warnings)


@pytest.mark.parametrize("given", [
    {"dot(x1)": (0.8, -0.3)},  # dot(y1) set to fit below
    {"dot(x1)": (0.8, -0.3), "dot(x2)": (0.1, 0.6)},
])
def test_batched_states_are_the_single_run_states_to_the_bit(given: dict[str, tuple[float, ...]]) -> None:
    system, model = _double()
    runs = []
    for x1 in (0.25, 0.3, 0.6, 0.9):
        for dx1 in given["dot(x1)"]:
            for dx2 in given.get("dot(x2)", (None,)):
                for offset in (0.0, 1e-5):
                    values = {"x1": x1, "dot(x1)": dx1, "dot(y1)": _upper_velocity(system, model, x1, dx1) + offset}
                    runs.append(({}, values if dx2 is None else {**values, "dot(x2)": dx2}))
    singles = _against_singles(system, model, runs)[3]
    kept = singles[0::2]
    assert all(not isinstance(state, Exception) and not any("projected" in note for note in state.warnings) for state in kept)
    # 1e-5 off the first rod: projected by about that much (the unknown velocities take the second rod's residual)
    assert all(not isinstance(state, UsageError) and any("projected" in note for note in state.warnings) for state in singles[1::2])
    assert all(math.isfinite(value) for state in kept for value in state.qd)


def test_the_refusals_hint_pasted_with_or_without_its_unknown_velocities_is_kept() -> None:
    # dot(y1) off the first rod: refused, the hint solving dot(y1) and dot(x2); pasted in full the state is the
    # one shown, pasted without dot(x2) the lower velocities are solved again (the smallest that fit)
    system, model = _double()
    given = {"x1": 0.3, "dot(x1)": 0.8, "dot(y1)": 0.25}
    p, values = _inputs(system, given)
    with pytest.raises(UsageError) as raised:
        consistent_initial_state(model, p, values, list(given))
    hint = raised.value.hint or ""
    hinted = dict(pair.split(" = ") for pair in hint[len("use "):hint.index(", consistent")].split(", "))
    assert set(hinted) == {"dot(y1)", "dot(x2)"}
    for pasted in ({**given, **{name: float(value) for name, value in hinted.items()}}, {**given, "dot(y1)": float(hinted["dot(y1)"])}):
        p, values = _inputs(system, pasted)
        state = consistent_initial_state(model, p, values, list(pasted))
        assert not any("projected" in note for note in state.warnings)
        names = model.info.coordinate_names
        assert [state.qd[names.index(name[4:-1])] for name in pasted if name.startswith("dot(")] == [
            value for name, value in pasted.items() if name.startswith("dot(")]
        assert np.abs(model.residuals(0.0, state.q, state.qd, p)[1]).max() <= 1e-14
