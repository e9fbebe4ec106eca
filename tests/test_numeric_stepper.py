"""holocon's DOP853 steps (holocon.numeric.stepper) are scipy's DOP853 steps to the last bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import DOP853

from holocon.numeric.stepper import LeanDOP853


def coupled(t: float, y: np.ndarray) -> np.ndarray:
    """Two Duffing oscillators, coupled and driven: nonlinear, time-dependent, no symmetry that would hide an error."""
    x, v = y[:2], y[2:]
    a = -x - 4.0 * x**3 + 0.3 * (x[::-1] - x) - 0.05 * v + np.array([0.4 * np.cos(1.3 * t), 0.0])
    return np.concatenate((v, a))


class Counted:
    """`coupled` counting its calls, written into out when given (the contract of a right-hand side that fills rows)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, t: float, y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        self.calls += 1
        value = coupled(t, y)
        if out is None:
            return value
        out[...] = value
        return out


def steps(solver: DOP853, count: int) -> list[tuple]:
    """Each step's time, state, derivative, size and three dense-output points."""
    taken = []
    for _ in range(count):
        solver.step()
        dense = solver.dense_output()
        inside = solver.t_old + np.array([0.25, 0.5, 0.75]) * (solver.t - solver.t_old)
        taken.append((solver.t, solver.y.copy(), solver.f.copy(), solver.step_size, dense(inside)))
        if solver.status != "running":
            break
    return taken


@pytest.mark.parametrize("fills_rows", [False, True])
def test_holocons_dop853_takes_scipys_steps_to_the_last_bit(fills_rows: bool) -> None:
    """Times, states, derivatives, step sizes, dense output and the evaluation count equal scipy's exactly, rejected steps included."""
    y0 = np.array([1.1, -0.4, 0.0, 0.7])
    # a first step far too long: the first steps are rejected and shortened (the rejection branch is exercised)
    options = {"rtol": 1e-10, "atol": 1e-12, "first_step": 2.0}
    reference = DOP853(coupled, 0.0, y0, 100.0, **options)
    lean = LeanDOP853(coupled, 0.0, y0, 100.0, **options)
    lean.fun, lean.fills_rows = Counted(), fills_rows  # as holocon.numeric.integrate runs it: its own counting fun
    expected, got = steps(reference, 400), steps(lean, 400)
    assert len(got) == len(expected) == 400
    assert reference.nfev > 15 * 400  # 12 per step and 3 for each dense output: more, so some steps were rejected
    assert lean.nfev + lean.fun.calls == reference.nfev
    for (t1, y1, f1, h1, d1), (t2, y2, f2, h2, d2) in zip(expected, got):
        assert t1 == t2 and h1 == h2
        assert np.array_equal(y1, y2) and np.array_equal(f1, f2) and np.array_equal(d1, d2)


def test_holocons_dop853_reaches_the_end_time_and_reports_a_too_small_step_like_scipys() -> None:
    """The end of the interval and a failed step (a singular right-hand side) end both solvers the same way."""
    y0 = np.array([1.1, -0.4, 0.0, 0.7])
    reference, lean = DOP853(coupled, 0.0, y0, 0.5, rtol=1e-8, atol=1e-10), LeanDOP853(coupled, 0.0, y0, 0.5, rtol=1e-8, atol=1e-10)
    expected, got = steps(reference, 1000), steps(lean, 1000)
    assert reference.status == lean.status == "finished" and len(got) == len(expected) and got[-1][0] == 0.5

    def blowing_up(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([1.0 / (1.0 - t) ** 2])  # y = 1/(1 - t): the step size collapses before t = 1

    messages = []
    for cls in (DOP853, LeanDOP853):
        solver = cls(blowing_up, 0.0, np.array([1.0]), 2.0, rtol=1e-10, atol=1e-12)
        with np.errstate(all="ignore"):
            while solver.status == "running":
                message = solver.step()
        messages.append((solver.status, message, solver.t, solver.nfev))
    assert messages[0] == messages[1] and messages[0][0] == "failed"


def test_a_scipy_without_what_the_lean_steps_read_falls_back_to_its_own_dop853(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where scipy's DOP853 lacks an attribute LeanDOP853 relies on, it takes scipy's own steps: the same solve."""
    from helpers import SYSTEMS_DIR

    from holocon.io.load import load_system
    from holocon.numeric import stepper
    from holocon.numeric.integrate import solve

    system = load_system(SYSTEMS_DIR / "double-pendulum.yaml")
    lean = solve(system, mu=0.1, t_end=2.0, samples=11, method="numeric", integrator="DOP853")
    monkeypatch.setattr(stepper, "REQUIRED_ATTRIBUTES", (*stepper.REQUIRED_ATTRIBUTES, "no_such_attribute"))
    assert not LeanDOP853(coupled, 0.0, np.zeros(4), 1.0).lean
    plain = solve(system, mu=0.1, t_end=2.0, samples=11, method="numeric", integrator="DOP853")
    assert plain.samples == lean.samples and plain.diagnostics == lean.diagnostics
