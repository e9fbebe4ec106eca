"""holocon.numeric.model: the generated per-step linear system against the derivation's explicit solution."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import SYSTEM_FILES, SYSTEM_IDS, derived, loaded
from helpers import assert_evaluator_is_the_generated_code, slow_cases

from holocon.numeric.integrate import consistent_initial_state, initial_values, parameter_values
from holocon.numeric.model import build_numeric_model
from holocon.symbolic.derive import derive


def _manifold_state(path: Path):
    """The model, the parameter vector and the file's initial state made consistent with the constraints."""
    system = loaded(str(path))
    model = build_numeric_model(system)
    values = parameter_values(system, None)
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    state = consistent_initial_state(model, p, initial_values(system, values, None), [])
    return system, model, values, p, state


# the triangle's explicit accelerations take most of a minute to derive
@pytest.mark.parametrize("system_path", slow_cases(SYSTEM_FILES, {"triangle"}, key=lambda path: path.stem), ids=SYSTEM_IDS)
def test_accelerations_are_the_explicit_ones_on_the_manifold(system_path: Path) -> None:
    """Scattering the nonzero entries into [M -J^T; J 0] and solving gives derive's explicit qdd and lambda."""
    system, model, values, p, state = _manifold_state(system_path)
    derivation = derived(str(system_path))
    if derivation.form != "explicit":  # derive stops at the mass-matrix form above its size limit
        derivation = derive(system, explicit=True)
    assert derivation.form == "explicit"
    mu, t = 0.3, 0.0  # at t = 0 the file's initial state lies on time-dependent constraints too
    qdd, scaled = model.accelerations(t, state.q, state.qd, mu, p)
    point = {parameter.symbol: values[parameter.name] for parameter in system.parameters}
    point |= dict(zip(system.coordinates, state.q)) | dict(zip(system.velocities, state.qd))
    point |= {system.mu: mu, system.time: t}
    expected_qdd = np.array([float(a.xreplace(point)) for a in derivation.accelerations])
    expected_lambda = np.array([float(lam.xreplace(point)) for lam in derivation.multipliers])
    scale = max(1.0, float(np.abs(expected_qdd).max(initial=0.0)))
    assert np.abs(qdd - expected_qdd).max() < 1e-9 * scale
    if model.m:
        lam_scale = max(1.0, float(np.abs(expected_lambda).max()))
        assert np.abs(scaled * math.exp(mu * t) - expected_lambda).max() < 1e-9 * lam_scale


def test_only_nonzero_entries_are_generated() -> None:
    """The Cartesian pendulum's [M -J^T; J 0] is 3 x 3 with two zeros (M is diagonal, no J-J block)."""
    system = loaded("pendulum")
    model = build_numeric_model(system)
    size = model.n + model.m
    assert size == 3
    # M = diag(m, m), J = [2x 2y]: entries (0,0), (1,1), (0,2), (1,2), (2,0), (2,1) are nonzero
    assert sorted(int(k) for k in model.pattern) == sorted(i * size + j for i, j in [(0, 0), (1, 1), (0, 2), (1, 2), (2, 0), (2, 1)])
    # and only M's and J's are generated: -J^T is J's mirror
    assert [int(k) for k in model.nonzero] == [i * size + j for i, j in [(0, 0), (1, 1), (2, 0), (2, 1)]]
    assert [int(k) for k in model.mirror] == [i * size + j for i, j in [(0, 2), (1, 2)]]
    assert len(model.dynamics(0.0, [0.6, -0.8], [0.8, 0.6], 0.1, [1.0] * len(system.parameters))) == 4 + size


def test_a_system_without_constraints_solves_with_the_mass_matrix_alone() -> None:
    """The Caldirola-Kanai oscillator: m qdd = -k q - m mu qdot, with no multipliers."""
    system = loaded("caldirola-kanai")
    model = build_numeric_model(system)
    assert model.m == 0
    values = {parameter.name: parameter.value for parameter in system.parameters}
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    q, qd, mu = np.array([0.4]), np.array([-1.1]), 0.25
    qdd, scaled = model.accelerations(0.0, q, qd, mu, p)
    assert scaled.shape == (0,)
    expected = -values["k"] / values["m"] * q[0] - mu * qd[0]
    assert qdd[0] == pytest.approx(expected, rel=1e-12)


# --- the linear-algebra layouts -----------------------------------------------------------------------

import ast
import sys

from holocon.io.load import load_system_text
from holocon.numeric.model import (
    NumericCode,
    UnsafeSource,
    choose_layout,
    function_from_source,
    model_from_code,
    validate_source,
)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from chain import Chain, chain_yaml


def _chain_model(links: int, layout: str = "auto"):
    system = load_system_text(chain_yaml(links), f"chain-{links}")
    model = build_numeric_model(system, layout=layout)
    values = parameter_values(system, None)
    p = np.array([values[parameter.name] for parameter in system.parameters], dtype=float)
    return system, model, p


@pytest.mark.slow
@pytest.mark.parametrize("links", [3, 30])
def test_schur_and_banded_layouts_solve_the_same_system_as_the_dense_one(links: int) -> None:
    """Lambda from S = J M^-1 J^T (dense or LAPACK band) and qdd = M^-1 (b + J^T Lambda) equal the (n+m)^2 solve."""
    system, dense, p = _chain_model(links, "dense")
    q, qd = (np.array(v) for v in Chain(links).moving_state([0.3 * (-1) ** i for i in range(links)]))
    expected_qdd, expected_lambda = dense.accelerations(0.4, q, qd, 0.1, p)
    for layout in ("schur", "banded"):
        model = model_from_code(dense.code, system, layout)
        assert model.layout == layout
        qdd, scaled = model.accelerations(0.4, q, qd, 0.1, p)
        assert np.abs(qdd - expected_qdd).max() <= 1e-10 * max(1.0, float(np.abs(expected_qdd).max()))
        assert np.abs(scaled - expected_lambda).max() <= 1e-10 * max(1.0, float(np.abs(expected_lambda).max()))
        # and the velocity residual J qd from the same output matches the dense Jacobian
        values = np.asarray(model.dynamics(0.4, q, qd, 0.1, p), dtype=float)
        assert np.allclose(model._solver.jacobian_times(values, qd), model.jacobian_matrix(0.4, q, p) @ qd, atol=1e-13)


@pytest.mark.slow
def test_the_layout_follows_size_and_structure() -> None:
    """Small systems solve densely; a long chain (diagonal M, tridiagonal S) uses the band solve; a non-diagonal M never the Schur one."""
    assert _chain_model(2)[1].layout == "dense"
    assert _chain_model(30)[1].layout == "banded"
    coupled = load_system_text(
        "name: coupled\ncoordinates: [x, y]\nparameters:\n  m: 1.0\nkinetic: m*(dot(x)**2 + dot(x)*dot(y) + dot(y)**2)/2\n"
        "potential: 0\nconstraints:\n  - x + y = 0\n"
    )
    model = build_numeric_model(coupled)
    assert model.layout == "dense"
    with pytest.raises(ValueError, match="diagonal mass matrix"):
        choose_layout(model.nonzero, model.n, model.m, "schur")


# --- generated source: cached as text, validated before it runs ---------------------------------------


def test_generated_code_round_trips_through_json_and_gives_the_same_numbers() -> None:
    system, model, p = _chain_model(3)
    text = model.code.to_json()
    again = model_from_code(NumericCode.checked(text))
    q, qd = (np.array(v) for v in Chain(3).moving_state([0.2, -0.1, 0.4]))
    assert np.array_equal(again.accelerations(0.0, q, qd, 0.1, p)[0], model.accelerations(0.0, q, qd, 0.1, p)[0])
    assert again.info.coordinate_names == system.coordinate_names
    assert again.initial_values(p) == {key: pytest.approx(float(value)) for key, value in zip(system.initial, again.initial(p))}
    assert "sympy" not in {type(value).__module__.split(".")[0] for value in vars(again).values()}


HOSTILE_SOURCES = [
    "import os\ndef f(x):\n    return x\n",
    "def f(x):\n    return __import__('os').system('true')\n",
    "def f(x):\n    return x.__class__\n",
    "def f(x):\n    return open('/etc/passwd')\n",
    "def f(x):\n    return getattr(x, 'y')\n",
    "def f(x):\n    return [y for y in x]\n",
    "def f(x):\n    return x[0]\n",
    "def f(x):\n    return lambda: 1\n",
    "def f(x):\n    return 'text'\n",
    "@decorate\ndef f(x):\n    return x\n",
    "def f(x=print):\n    return x\n",
    "def f(x):\n    sin = print\n    return sin(x)\n",
    "def f(x):\n    return y\n",
    "def f(x):\n    global y\n    return x\n",
    "def f(x):\n    while True:\n        pass\n    return x\n",
    "def f(x):\n    return sin(x, out=x)\n",
    "def f(x):\n    return x\ndef g(x):\n    return x\n",
    "def f(x):\n    return x\nf(1)\n",
    "def f(*x):\n    return x\n",
    "def f(x):\n    return sin(x) if x else 0\n",
    "def f(x):\n    [*a] = x\n    return a\n",
    "def f(x):\n    x[0] = 1\n    return x\n",
    "def f(x):\n    x.y = 1\n    return x\n",
    "def f(x):\n    return sin(*x)\n",
    "def f(x):\n    return sin(x)(x)\n",
    "def f(x):\n    return True\n",
    "def f(x):\n    return (y := x)\n",
    "def f(x):\n    return x // 2\n",
    "def f(x):\n    return [x, {1: 2}]\n",
    "def f(x: int):\n    return x\n",
    "def f(x):\n    __y = x\n    return x\n",
    "def f(x):\n    return x < 1\n",
]


@pytest.mark.parametrize("source", HOSTILE_SOURCES, ids=range(len(HOSTILE_SOURCES)))
def test_generated_source_that_is_not_plain_arithmetic_is_refused(source: str) -> None:
    with pytest.raises(UnsafeSource):
        validate_source(source)


def test_a_refused_source_stays_refused_after_accepted_ones() -> None:
    """The validation is memoized on the text: an accepted text does not vouch for another one."""
    assert validate_source("def f(x):\n    return x\n") == "f"
    for _ in range(2):
        with pytest.raises(UnsafeSource):
            function_from_source("def f(x):\n    return x.__class__\n")


def test_tidied_source_computes_the_same_numbers() -> None:
    """Float literals and (x*x) for x**2 (exponents and other bases untouched) give lambdify's numbers."""
    from holocon.numeric.model import _tidy

    source = "def f(x, y):\n    a = 2*x**2 - y/x**2 + (x - y)**2 + 3**x + 12345678901234567890*x\n    return [a, 0, -y**2, x**(-2), 9007199254740993/3]\n"
    tidied = _tidy(source)
    assert tidied == (
        "def f(x, y):\n    a = 2.0*(x*x) - y/(x*x) + (x - y)**2.0 + 3.0**x + 1.2345678901234567e+19*x\n"
        "    return [a, 0.0, -(y*y), x**(-2.0), 9007199254740993/3.0]\n"
    )
    # the untidied text has integers outside a division, which validate_source refuses: run it as Python here
    namespace: dict = {"__builtins__": {}}
    exec(compile(source, "<plain>", "exec"), namespace)  # noqa: S102 (a literal of this test)
    plain_f, tidy_f = namespace["f"], function_from_source(tidied)
    rng = np.random.default_rng(5)
    for x, y in rng.uniform(-3, 3, (50, 2)):
        assert np.allclose(tidy_f(float(x), float(y)), plain_f(float(x), float(y)), rtol=4e-16, atol=0)
    x, y = rng.uniform(0.5, 2, (2, 7))  # arrays of states (holocon.numeric.ensemble) too
    for tidy_value, plain_value in zip(tidy_f(x, y), plain_f(x, y)):
        assert np.allclose(tidy_value, plain_value, rtol=4e-16, atol=0)


def test_a_difference_is_one_subtraction_and_a_squared_sum_one_multiplication() -> None:
    """-a + b at the start of an expression is written b - a; the base of a non-symbol square becomes a temporary."""
    import sympy

    from holocon.numeric.model import _tidy, generate_source

    source = "def f(a, b, c):\n    d = -a + b\n    return [(-a + b, -a + b*c, c*(-a + b) - c), -a + b + c]\n"
    assert _tidy(source) == "def f(a, b, c):\n    d = b - a\n    return [(b - a, -a + b*c, c*(b - a) - c), b - a + c]\n"
    a, b, c = sympy.symbols("a b c")
    generated = generate_source([a, b, c], [2 * (b - a) ** 2 + (a + c) ** 2, (b - a) ** 2 * c])
    assert "**" not in generated
    function = function_from_source(generated)
    rng = np.random.default_rng(3)
    for x, y, z in rng.uniform(-2, 2, (20, 3)):
        expected = [2 * (y - x) ** 2 + (x + z) ** 2, (y - x) ** 2 * z]
        assert np.allclose(function(float(x), float(y), float(z)), expected, rtol=1e-15, atol=0)


def test_the_bias_keeps_the_grouping_of_its_constraint_when_that_is_shorter() -> None:
    """c_k = d^2 f_k/dt^2 at ddot(q) = 0: a rod's 2*(dot(x2) - dot(x1))**2 + ... equals the derivation's expanded bias."""
    import sympy

    from holocon.numeric.model import compact_bias
    from holocon.symbolic.derive import derive

    system = load_system_text(chain_yaml(3), "chain-3")
    derivation = derive(system, explicit=False)
    for constraint, bias in zip(system.constraints, derivation.constraint_bias):
        compact = compact_bias(constraint, bias, system)
        assert sympy.expand(compact - bias) == 0
        assert sympy.count_ops(compact) <= sympy.count_ops(bias)
    assert sympy.count_ops(compact) < sympy.count_ops(bias)  # the second rod's grouped form is shorter
    moving = load_system_text(
        "name: moving\ncoordinates: [x, y]\nparameters:\n  a: 0.5\n  w: 2.0\nkinetic: (dot(x)**2 + dot(y)**2)/2\n"
        "potential: 0\nconstraints:\n  - (x - a*cos(w*t))**2 + y**2 = 1\n"
    )
    moving_bias = derive(moving, explicit=False).constraint_bias[0]
    assert sympy.simplify(compact_bias(moving.constraints[0], moving_bias, moving) - moving_bias) == 0


def test_affine_entries_are_read_off_their_terms() -> None:
    """Entries affine in the state with coefficients of parameters and mu only; products, functions and t are not."""
    import sympy

    from holocon.numeric.model import affine_part

    t, x, y, v, m, g, mu = sympy.symbols("t x y v m g mu")
    outputs = [2 * x - 3 * m * y + m, x * y, sympy.sin(x), -m * mu * v - g * m, t * x, sympy.Integer(5), x**2 + y]
    part, coefficients = affine_part(outputs, t, [x, y, v])
    assert part.positions == (0, 3, 5)
    assert part.rows == (0, 0, 1) and part.columns == (0, 1, 2)
    assert coefficients == [2, -3 * m, -m * mu, m, -g * m, 5]


@pytest.mark.slow
def test_a_long_chain_computes_its_affine_entries_as_one_sparse_product() -> None:
    """The 30-chain's M, J and b + Q come from the linear part; the evaluator gives dynamics_values' numbers."""
    from holocon.numeric.model import LINEAR_SPLIT_MIN_ENTRIES

    system, model, p = _chain_model(30)
    assert model.code.linear is not None and len(model.code.linear.positions) >= LINEAR_SPLIT_MIN_ENTRIES
    # M's diagonal, J's 4 entries per rod (2 for the first, fixed at the origin), b + Q; the bias c stays generated
    assert len(model.code.linear.positions) == model.n + (4 * 30 - 2) + model.n
    assert_evaluator_is_the_generated_code(system, model, p, seed=11, points=4)
    assert _chain_model(3)[1].code.linear is None  # small: generated arithmetic alone is faster


@pytest.mark.slow
def test_a_stored_linear_part_is_checked_before_it_is_used() -> None:
    """Indices out of range, or a linear part without its functions (or the reverse), are refused on reading."""
    import json

    _, model, _ = _chain_model(30)
    data = json.loads(model.code.to_json())
    for change in (
        lambda d: d["linear"]["rows"].__setitem__(0, 10**6),
        lambda d: d["linear"]["columns"].__setitem__(0, -1),
        lambda d: d["linear"]["positions"].reverse(),
        lambda d: d["sources"].pop("nonlinear"),
        lambda d: d.__setitem__("linear", None),
    ):
        broken = json.loads(json.dumps(data))
        change(broken)
        with pytest.raises(ValueError):
            NumericCode.from_json(json.dumps(broken))


def test_generated_outputs_are_read_into_new_float_arrays() -> None:
    """struct reads a list of numbers; anything else (a complex, a wrong count) is numpy's conversion, as before."""
    from holocon.numeric.model import _Floats

    floats = _Floats(3)
    values = floats([1.5, 2, np.float64(-0.25)])
    assert values.dtype == float and values.flags.writeable and values.tolist() == [1.5, 2.0, -0.25]
    assert floats([1.0, 2.0, 3.0]) is not floats([1.0, 2.0, 3.0])
    assert floats([1.0, 2.0]).tolist() == [1.0, 2.0]
    with pytest.raises(TypeError):
        floats([1j, 2.0, 3.0])


def test_the_band_solve_of_a_wider_band_agrees_with_the_dense_solve() -> None:
    """S = J M^-1 J^T with bandwidth 2 (constraints k and k + 2 share a point) goes through LAPACK dpbsv."""
    points = 6
    coordinates = [f"{axis}{i}" for i in range(1, points + 1) for axis in "xy"]
    kinetic = " + ".join(f"m{i}*(dot(x{i})**2 + dot(y{i})**2)/2" for i in range(1, points + 1))
    rods = [f"x{i}**2 + y{i}**2 = 1" for i in (1, 2)]
    rods += [f"(x{i + 2} - x{i})**2 + (y{i + 2} - y{i})**2 = 1" for i in range(1, points - 1)]
    text = (
        "name: braced\ncoordinates: [" + ", ".join(coordinates) + "]\nparameters:\n  g: 9.81\n"
        + "".join(f"  m{i}: {1 + 0.25 * i}\n" for i in range(1, points + 1))
        + f"kinetic: {kinetic}\npotential: " + " + ".join(f"m{i}*g*y{i}" for i in range(1, points + 1))
        + "\nconstraints:\n" + "".join(f"  - {rod}\n" for rod in rods)
    )
    system = load_system_text(text, "braced")
    dense = build_numeric_model(system, layout="dense")
    banded = model_from_code(dense.code, system, "banded")
    assert banded._solver.structure.bandwidth == 2
    p = np.array([parameter.value for parameter in system.parameters], dtype=float)
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-1, 1, dense.n), rng.uniform(-1, 1, dense.n)
    expected_qdd, expected_lambda = dense.accelerations(0.2, q, qd, 0.1, p)
    qdd, scaled = banded.accelerations(0.2, q, qd, 0.1, p)
    assert np.abs(qdd - expected_qdd).max() <= 1e-10 * max(1.0, float(np.abs(expected_qdd).max()))
    assert np.abs(scaled - expected_lambda).max() <= 1e-10 * max(1.0, float(np.abs(expected_lambda).max()))
    assert np.array_equal(banded.jacobian_matrix(0.2, q, p), dense.jacobian_matrix(0.2, q, p))


def test_what_lambdify_writes_is_accepted_and_runs_with_numpy_alone() -> None:
    _, model, _ = _chain_model(2)
    for name, source in model.code.sources.items():
        assert validate_source(source)
        function = function_from_source(source, name)
        assert set(function.__globals__) <= {"__builtins__", "pi", "e", *__import__("holocon.numeric.model").numeric.model.FUNCTION_NAMES}
        assert function.__globals__["__builtins__"] == {}
    assert isinstance(ast.parse(model.code.sources["dynamics"]).body[0], ast.FunctionDef)
