"""What the tests share besides fixtures: the repository's paths and the two ways of running the command line."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner, Result

REPO = Path(__file__).resolve().parent.parent
SYSTEMS_DIR = REPO / "systems"


def run_holocon(
    *args: str,
    cwd: Path | str | None = REPO,
    env: Mapping[str, str] | None = None,
    cache: Path | None = None,
    stdin: bytes | str | None = None,
    text: bool = False,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """`python -m holocon ARGS` as a real subprocess with pipes (`env` over os.environ; `cache`: HOLOCON_CACHE_DIR)."""
    environment = {**os.environ, **(env or {})}
    if cache is not None:
        environment["HOLOCON_CACHE_DIR"] = str(cache)
    return subprocess.run(
        [sys.executable, "-m", "holocon", *args], input=stdin, capture_output=True, text=text, cwd=cwd, env=environment,
        timeout=timeout, check=False,
    )


@contextlib.contextmanager
def working_directory(path: Path) -> Iterator[Path]:
    """Run the block in `path` (for CliRunner tests that write relative files; click 8.4 deprecates isolated_filesystem)."""
    before = Path.cwd()
    os.chdir(path)
    try:
        yield path
    finally:
        os.chdir(before)


def run_python(code: str, *, cwd: Path | str | None = REPO, env: Mapping[str, str] | None = None,
               timeout: float = 300) -> subprocess.CompletedProcess:
    """`python -c CODE` in a fresh interpreter (text output), for what must hold in a process of its own."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, **(env or {})}, timeout=timeout, check=False)


def solve_noting_sympy(cache: Path, *args: str) -> subprocess.CompletedProcess:
    """`holocon solve ARGS` in a fresh interpreter that writes 'SYMPY [...]' (the sympy modules loaded) at exit."""
    script = (
        "import sys, atexit\n"
        "atexit.register(lambda: sys.stderr.write('SYMPY ' + str(sorted(m for m in sys.modules if m == 'sympy' or m.startswith('sympy.'))[:3]) + '\\n'))\n"
        "from holocon.cli import main\n"
        f"sys.argv = ['holocon', 'solve', *{list(args)!r}]\n"
        "main()\n"
    )
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, cwd=REPO, env=env, timeout=300, check=False)


def invoke(*args: str, input: str | bytes | None = None, catch_exceptions: bool = True) -> Result:
    """`holocon ARGS` in this process through click's CliRunner (fast; no real terminal, pipes or signals)."""
    from holocon.cli import main  # on first use, so that importing this module loads no command

    return CliRunner().invoke(main, list(args), input=input, catch_exceptions=catch_exceptions)


def slow_cases(
    values: Iterable[Any], slow: Collection[object], key: Callable[[Any], object] = lambda value: value
) -> list[Any]:
    """Parameters for pytest.mark.parametrize: the cases whose key is in `slow` marked slow, the others left quick."""
    return [pytest.param(value, marks=pytest.mark.slow) if key(value) in slow else value for value in values]


def assert_evaluator_is_the_generated_code(system: Any, model: Any, p: Any, seed: int, points: int) -> None:
    """A model's single-state evaluator (and the one read back from its JSON) gives the full generated dynamics' numbers."""
    import numpy as np

    from holocon.numeric.model import NumericCode, model_from_code

    again = model_from_code(NumericCode.checked(model.code.to_json()), system)
    rng = np.random.default_rng(seed)
    parameters = (p * rng.uniform(0.5, 1.5, p.shape)).tolist()
    for mu in (0.0, 0.3):
        for candidate in (model, again):
            evaluate = candidate.evaluator(mu, parameters)
            for t, y in zip(rng.uniform(0, 5, points), rng.standard_normal((points, 2 * model.n))):
                expected = model.dynamics_values(float(t), y[: model.n].tolist(), y[model.n :].tolist(), mu, parameters)
                assert np.allclose(evaluate(float(t), y), expected, rtol=1e-14, atol=1e-14)


def derived_values(derivation: Any, t: float, mu: float, q: Sequence[float], qdot: Sequence[float], digits: int = 30,
                   ) -> tuple[list[float], list[float]]:
    """holocon's accelerations and lambda_k at a state: its explicit expressions, or its mass-matrix form solved."""
    import math

    import numpy
    import sympy

    system = derivation.system
    point: dict[Any, Any] = {system.time: sympy.Float(t, digits), system.mu: sympy.Float(mu, digits)}
    point.update({parameter.symbol: sympy.Float(parameter.value, digits) for parameter in system.parameters})
    for symbol, rate, value, speed in zip(system.coordinates, system.velocities, q, qdot, strict=True):
        point[symbol], point[rate] = sympy.Float(value, digits), sympy.Float(speed, digits)

    def number(expr: Any) -> float:
        value = sympy.sympify(expr).xreplace(point).evalf(digits)
        assert not value.free_symbols, f"{value} is not a number"
        return float(value)

    if derivation.form == "explicit":
        return [number(x) for x in derivation.accelerations], [number(x) for x in derivation.multipliers]
    n, m = derivation.mass_matrix.rows, derivation.constraint_jacobian.rows
    mass = numpy.array([[number(derivation.mass_matrix[i, j]) for j in range(n)] for i in range(n)])
    jacobian = numpy.array([[number(derivation.constraint_jacobian[k, i]) for i in range(n)] for k in range(m)]).reshape(m, n)
    matrix = numpy.block([[mass, -jacobian.T], [jacobian, numpy.zeros((m, m))]])
    rhs = numpy.concatenate([[number(f) for f in derivation.forcing], [-number(c) for c in derivation.constraint_bias]])
    solution = numpy.linalg.solve(matrix, rhs)
    grow = math.exp(mu * t)  # the mass-matrix form's Lambda_k = lambda_k exp(-mu t)
    return list(solution[:n]), [float(value) * grow for value in solution[n:]]


def file_state_batch(prepared: Any, mus: Sequence[float], overrides: Mapping[int, Mapping[str, float]] | None = None) -> Any:
    """A sweep engine's BatchInput: runs from the file's initial state at the given mu, with per-run parameter overrides."""
    import numpy as np

    from holocon.numeric.ensemble import BatchInput
    from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values

    system, model = prepared.system, prepared.model
    ps, states = [], []
    for i in range(len(mus)):
        values = parameter_values(system, (overrides or {}).get(i, {}))
        p = np.array([values[parameter.name] for parameter in system.parameters])
        ps.append(p)
        states.append(consistent_initial_state(model, p, initial_values(system, values, {}), []))
    return BatchInput(np.array(mus, dtype=float), np.array(ps).T.copy(), np.array([s.q for s in states]).T.copy(),
                      np.array([s.qd for s in states]).T.copy())


def derive_linear_system(path: str | Path) -> tuple[Any, Any]:
    """derive's linear system of a file as derive builds it (Lagrangian in its reduced form), and its Kinematics."""
    import sympy

    from holocon.io.load import load_system
    from holocon.symbolic import derive as derive_module
    from holocon.symbolic.kinematics import Kinematics, velocity_derivatives
    from holocon.symbolic.manifold import choose_manifold, dependent_columns

    system = derive_module._with_reduced_lagrangian(load_system(str(path)))
    kin = Kinematics.of(system)
    momenta0 = velocity_derivatives(system.lagrangian0, kin.qd)
    mass, jacobian = derive_module._mass_and_jacobian(system, momenta0)
    manifold = choose_manifold(system, kin, jacobian)
    bias = derive_module._constraint_bias(system, kin, jacobian)
    _, forcing, _ = derive_module._equations_over_growth(system, kin, momenta0, mass)
    expanded = tuple(sympy.expand(entry) for entry in bias)
    return derive_module._Linear(mass, forcing, jacobian, bias, expanded, manifold, dependent_columns(manifold, kin)), kin


def batch_columns(batch: Any, runs: Any) -> Any:
    """The runs `runs` of a sweep engine's BatchInput, as a BatchInput of their own (contiguous arrays)."""
    import numpy as np

    from holocon.numeric.ensemble import BatchInput

    return BatchInput(batch.mu[runs], np.ascontiguousarray(batch.p[:, runs]), np.ascontiguousarray(batch.q0[:, runs]),
                      np.ascontiguousarray(batch.qd0[:, runs]))
