"""A solve's evaluators (holocon.numeric.jit): heyoka's compiled equations against numpy's, and auto's decision."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("heyoka", reason="the heyoka evaluator needs heyoka (pip install '.[fast]'); .ci/run installs it")

from conftest import ABS_SPRING_TEXT, SYSTEM_FILES, SYSTEM_IDS, SYSTEMS_DIR
from helpers import invoke

import holocon
from holocon.errors import UsageError
from holocon.io.load import load_system, load_system_text
from holocon.numeric.integrate import _compile_if_it_pays, _RightHandSide, _Run
from holocon.numeric.jit import Costs, compile_derivative, costs
from holocon.numeric.model import build_numeric_model

# a sign typo: M = -m is negative, so the compiled elimination's pivot is too
NEGATIVE_MASS = """\
name: negative-mass
coordinates: [x]
parameters:
  m: {value: 1.0}
  k: {value: 1.0}
kinetic: -m*dot(x)**2/2
potential: k*x**2/2
initial:
  x: 0.5
  dot(x): 0
"""


def _columns(solution: holocon.Solution) -> np.ndarray:
    """Every sampled column (coordinates, velocities, multipliers) as rows of one array."""
    return np.array([values for key, values in solution.samples.items() if key != "t"], dtype=float)


def _relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b) / np.maximum(1.0, np.abs(b))).max(initial=0.0))


@pytest.mark.slow
@pytest.mark.parametrize("path", SYSTEM_FILES, ids=SYSTEM_IDS)
def test_the_heyoka_evaluator_agrees_with_numpy_on_every_shipped_system(path):
    """Over [0, 2] with the defaults: coordinates, velocities and multipliers within 1e-8 (relative to max(1, |x|))."""
    options = {"t_end": 2.0, "samples": 11, "method": "numeric", "use_cache": False}
    reference = holocon.solve(str(path), evaluator="numpy", **options)
    try:
        compiled = holocon.solve(str(path), evaluator="heyoka", **options)
    except UsageError as error:  # equations with abs() or sign(): said so, and auto keeps numpy
        assert "abs() or sign()" in error.message
        assert holocon.solve(str(path), evaluator="auto", **options).diagnostics["evaluator"] == "numpy"
        return
    assert compiled.diagnostics["evaluator"] == "heyoka"
    assert _relative_difference(_columns(compiled), _columns(reference)) <= 1e-8
    assert compiled.diagnostics["max_constraint_residual"] <= 1e-8


def test_the_diagnostics_name_the_evaluator_and_its_compile_time():
    options = {"t_end": 1.0, "samples": 5, "use_cache": False}
    numpy_solution = holocon.solve("double-pendulum", evaluator="numpy", **options)
    assert numpy_solution.diagnostics["evaluator"] == "numpy"
    assert "evaluator_note" not in numpy_solution.diagnostics
    compiled = holocon.solve("double-pendulum", evaluator="heyoka", **options)
    assert compiled.diagnostics["evaluator"] == "heyoka"
    assert compiled.diagnostics["evaluator_note"].startswith("compiled by heyoka after 0 evaluations in ")
    assert compiled.diagnostics["evaluator_note"].endswith(" s")


@pytest.mark.parametrize("integrator", ["RK45", "RK23", "Radau", "BDF", "LSODA"])
def test_every_integrator_takes_the_compiled_equations(integrator):
    """The implicit methods evaluate on the columns of a finite-difference Jacobian (not contiguous arrays)."""
    options = {"t_end": 0.5, "samples": 3, "integrator": integrator, "use_cache": False}
    compiled = holocon.solve("double-pendulum", evaluator="heyoka", **options)
    reference = holocon.solve("double-pendulum", evaluator="numpy", **options)
    assert compiled.diagnostics["evaluator"] == "heyoka"
    assert _relative_difference(_columns(compiled), _columns(reference)) <= 1e-8


def test_auto_keeps_numpy_where_compiling_cannot_pay():
    """The pendulum over [0, 10]: a few thousand evaluations, a compile worth more: auto's numbers are numpy's, bit for bit."""
    options = {"samples": 21, "method": "numeric", "use_cache": False}
    auto = holocon.solve("pendulum", evaluator="auto", **options)
    reference = holocon.solve("pendulum", evaluator="numpy", **options)
    assert auto.diagnostics["evaluator"] == "numpy"
    assert np.array_equal(_columns(auto), _columns(reference))


def _run_and_rhs(name: str, evaluations: int) -> tuple[_Run, _RightHandSide]:
    """A solve's record and right-hand side for a shipped system over [0, 10], as if `evaluations` had been made."""
    model = build_numeric_model(load_system(SYSTEMS_DIR / f"{name}.yaml"))
    p = np.array([parameter.value for parameter in model.info.parameters], dtype=float)
    times = np.linspace(0.0, 10.0, 11)
    run = _Run(model, 0.0, p, times, np.zeros(0), 1e-10, 1e-12, "auto", 0.0, 10.0, tuple(p.tolist()))
    rhs = _RightHandSide(model, model.evaluator(0.0, list(run.floats)))
    rhs.evaluations = evaluations
    return run, rhs


def test_the_decision_extrapolates_the_recent_rate_against_the_compile_cost():
    """1,000 evaluations over [0.5, 1] since the last look: 18,000 to come over the 9 s left."""
    run, rhs = _run_and_rhs("double-pendulum", 1_500)
    expensive = Costs(saving_us=10.0, compile_us=18_000 * 10.0 + 1.0)
    assert _compile_if_it_pays(run, rhs, expensive, (500, 0.5), 1.0) == (1_500, 1.0)
    assert rhs.compiled is None
    cheap = Costs(saving_us=10.0, compile_us=18_000 * 10.0 - 1.0)
    assert _compile_if_it_pays(run, rhs, cheap, (500, 0.5), 1.0) is None  # compiled: no more looks
    assert rhs.compiled is not None and rhs.compiled_from == 1_500


def test_the_cost_model_grows_with_the_system():
    small = costs(build_numeric_model(load_system(SYSTEMS_DIR / "pendulum.yaml")))
    large = costs(build_numeric_model(load_system(SYSTEMS_DIR / "double-pendulum.yaml")))
    assert small is not None and large is not None
    assert large.compile_us > small.compile_us and large.saving_us > small.saving_us
    assert not small.pays(5_000)  # a pendulum's solve over [0, 10] makes about 2,000 evaluations


def test_a_pivot_that_is_not_positive_returns_the_solve_to_numpy():
    """A negative mass: the compiled elimination's pivot is negative from the first step on."""
    system = load_system_text(NEGATIVE_MASS.encode("utf-8"), "negative-mass.yaml")
    options = {"t_end": 1.0, "samples": 5, "method": "numeric", "use_cache": False}
    compiled = holocon.solve(system, evaluator="heyoka", **options)
    reference = holocon.solve(system, evaluator="numpy", **options)
    assert "numpy again from t = " in compiled.diagnostics["evaluator_note"]
    assert _relative_difference(_columns(compiled), _columns(reference)) <= 1e-8


def test_equations_heyoka_lacks_are_refused_for_heyoka_and_numpy_for_auto():
    system = load_system_text(ABS_SPRING_TEXT.encode("utf-8"), "abs-spring.yaml")
    assert compile_derivative(build_numeric_model(system), 0.0, [1.0]) is None
    with pytest.raises(UsageError, match=r"heyoka needs heyoka .* and equations without abs\(\) or sign\(\)"):
        holocon.solve(system, evaluator="heyoka", t_end=1.0, use_cache=False)
    assert holocon.solve(system, evaluator="auto", t_end=1.0, use_cache=False).diagnostics["evaluator"] == "numpy"


def test_without_heyoka_auto_is_numpy_and_heyoka_is_refused(monkeypatch):
    """An interpreter where `import heyoka` fails (a None entry in sys.modules makes it raise ImportError)."""
    model = build_numeric_model(load_system(SYSTEMS_DIR / "double-pendulum.yaml"))
    monkeypatch.setitem(sys.modules, "heyoka", None)
    assert costs(model) is None
    with pytest.raises(UsageError, match=r"pip install 'holocon\[fast\]'"):
        holocon.solve("double-pendulum", evaluator="heyoka", t_end=1.0, use_cache=False)


def test_the_command_line_takes_the_evaluator():
    result = invoke("solve", "double-pendulum", "--evaluator", "heyoka", "--t-end", "1", "--samples", "3", "-f", "json",
                    "--no-cache", "--quiet")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["diagnostics"]["evaluator"] == "heyoka"
    refused = invoke("solve", "double-pendulum", "--evaluator", "llvm")
    assert refused.exit_code == 2
    assert "'llvm' is not one of 'auto', 'numpy', 'heyoka'" in refused.output


def test_the_command_line_names_its_flag_where_heyoka_cannot_take_the_equations(tmp_path):
    path = tmp_path / "abs-spring.yaml"
    path.write_text(ABS_SPRING_TEXT)
    result = invoke("solve", str(path), "--evaluator", "heyoka", "--no-cache")
    assert result.exit_code != 0
    assert "--evaluator heyoka needs heyoka" in result.output and "use --evaluator auto or numpy" in result.output
    assert "Traceback" not in result.output
