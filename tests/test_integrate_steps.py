"""The integrator's steps call the right-hand side directly: the same motion as scipy's own driver (holocon.numeric.integrate)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from holocon.io.load import load_system_text
from holocon.numeric.integrate import consistent_initial_state, initial_values, parameter_values, solve
from holocon.numeric.model import build_numeric_model

# no constraints, so that nothing is projected: holocon's run is scipy's DOP853 and nothing else
OSCILLATOR = """
name: anharmonic
coordinates: [x, y]
parameters:
  k: 2.0
  c: 0.3
mu: 0.2
kinetic: (dot(x)**2 + dot(y)**2)/2
potential: k*x**2/2 + y**4/4 + c*x*y**2
constraints: []
initial:
  x: 0.7
  y: -0.4
  dot(x): 0.1
  dot(y): 0.5
"""


def test_a_dop853_solve_is_scipys_solve_ivp_on_the_same_equations() -> None:
    """Samples and evaluation count equal solve_ivp(DOP853) on the model's accelerations, an independent driver."""
    system = load_system_text(OSCILLATOR, "anharmonic.yaml")
    model = build_numeric_model(system)
    values = parameter_values(system, None)
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    state = consistent_initial_state(model, p, initial_values(system, values, None, model), [])
    mu, n = system.mu_value, model.n

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[n:], model.accelerations(t, y[:n], y[n:], mu, p)[0]])

    # t = 0 is the initial state, not a point of the dense output (solve_ivp would interpolate it at 3 evaluations)
    times = np.linspace(0.0, 3.0, 7)[1:]
    reference = solve_ivp(rhs, (0.0, 3.0), np.concatenate([state.q, state.qd]), method="DOP853", t_eval=times, rtol=1e-10, atol=1e-12)
    solution = solve(system, model=model, method="numeric", t_end=3.0, samples=7, rtol=1e-10, atol=1e-12)
    assert solution.diagnostics["method"] == "DOP853" and solution.diagnostics["projections"] == 0
    assert solution.diagnostics["rhs_evaluations"] == reference.nfev
    for i, name in enumerate(system.coordinate_names):
        assert np.allclose(solution.samples[name][1:], reference.y[i], rtol=0, atol=1e-13)
        assert np.allclose(solution.samples[f"dot({name})"][1:], reference.y[n + i], rtol=0, atol=1e-13)
