"""holocon.system (a System from sympy objects or strings) and System.to_yaml (a System back to a system file)."""

from __future__ import annotations

import dataclasses
import inspect
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from helpers import REPO, SYSTEMS_DIR
from sympy.physics.mechanics import dynamicsymbols

import holocon
from holocon.errors import HoloconError, SystemFileError
from holocon.io.load import builtin_systems, load_system, load_system_text
from holocon.numeric.integrate import solve

PENDULUM = SYSTEMS_DIR / "pendulum.yaml"
T = dynamicsymbols._t
X, Y = dynamicsymbols("x y")
M, G, L = sp.symbols("m g l")
# Fields a file gives besides the system itself: where it was read from, its positions and its own text.
LOCATION_FIELDS = {"source", "positions", "text"}


def pendulum_from_sympy(**changes: object) -> holocon.System:
    arguments: dict[str, object] = {
        "name": "pendulum-cartesian", "title": "Simple pendulum in Cartesian coordinates", "coordinates": [X, Y],
        "parameters": {M: 1.0, L: 1.0, G: 9.81}, "mu": 0.1,
        "kinetic": M * (X.diff(T) ** 2 + Y.diff(T) ** 2) / 2, "potential": M * G * Y,
        "constraints": [sp.Eq(X**2 + Y**2, L**2)], "initial": {X: 0.5, X.diff(T): 0},
    }  # fmt: skip
    arguments.update(changes)
    return holocon.system(**{key: value for key, value in arguments.items() if value is not None})


def pendulum_from_strings() -> holocon.System:
    return holocon.system(
        name="pendulum-cartesian", coordinates=["x", "y"], parameters={"m": 1.0, "l": 1.0, "g": 9.81}, mu="0.1",
        kinetic="m*(dot(x)**2 + dot(y)**2)/2", potential="m*g*y", constraints=["x**2 + y**2 = l**2"],
        initial={"x": "0.5", "dot(x)": 0},
    )


def same_system(one: holocon.System, two: holocon.System, ignore: set[str] = LOCATION_FIELDS) -> list[str]:
    """The fields in which two systems differ, besides `ignore`."""
    return [f.name for f in dataclasses.fields(one) if f.name not in ignore and getattr(one, f.name) != getattr(two, f.name)]


def assert_same_motion(one: holocon.Solution, two: holocon.Solution) -> None:
    np.testing.assert_allclose(one.times, two.times, rtol=0, atol=1e-10)
    assert set(one.samples) == set(two.samples)
    for key in one.samples:
        np.testing.assert_allclose(one.samples[key], two.samples[key], rtol=0, atol=1e-10, err_msg=key)


@pytest.fixture(scope="module")
def reference() -> holocon.Solution:
    return solve(load_system(PENDULUM))


def test_system_is_a_plain_function() -> None:
    assert inspect.isfunction(holocon.system)
    assert "system" in holocon.__all__


def test_pendulum_from_sympy_objects_solves_as_the_file(reference: holocon.Solution) -> None:
    built = pendulum_from_sympy()
    loaded = load_system(PENDULUM)
    # the same system as the file: only the parameters' descriptions and units, the file's description, drawing and
    # units differ
    assert same_system(built, loaded) == ["parameters", "description", "drawing", "units"]
    assert [(p.name, p.value) for p in built.parameters] == [(p.name, p.value) for p in loaded.parameters]
    assert built.source == "<python>" and dict(built.positions) == {}
    assert built.text == built.to_yaml()
    assert_same_motion(solve(built), reference)


def test_pendulum_from_strings_solves_as_the_file(reference: holocon.Solution) -> None:
    built = pendulum_from_strings()
    assert same_system(built, pendulum_from_sympy(title="")) == []
    assert_same_motion(holocon.solve(built, use_cache=False), reference)


def test_to_yaml_passes_check_and_loads_to_an_equal_system(tmp_path: Path, reference: holocon.Solution) -> None:
    built = pendulum_from_sympy(title='A "quoted" title: with # and \\ and é\nand a second line', description="x: y")
    path = tmp_path / "pendulum.yaml"
    path.write_text(built.to_yaml(), encoding="utf-8")
    checked = subprocess.run([sys.executable, "-m", "holocon", "check", str(path)], capture_output=True, text=True, cwd=REPO, timeout=300, check=False)
    assert checked.returncode == 0, checked.stderr
    loaded = load_system(path)
    assert same_system(built, loaded, {"source", "positions"}) == []  # text included: the file is its to_yaml()
    assert loaded.title == built.title and loaded.to_yaml() == built.to_yaml()
    assert_same_motion(solve(loaded), reference)


@pytest.mark.parametrize("name", sorted(builtin_systems()))
def test_every_builtin_system_round_trips_through_to_yaml(name: str) -> None:
    loaded = load_system(name)
    text = loaded.to_yaml()
    again = load_system_text(text, f"{name}-copy.yaml")
    assert same_system(loaded, again) == []  # drawings, definitions, forces, independent, lagrangian forms included
    assert again.to_yaml() == text


def test_built_system_uses_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "cache.log"
    monkeypatch.setenv("HOLOCON_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("HOLOCON_CACHE_LOG", str(log))
    first = holocon.derive(pendulum_from_sympy(title=None), use_cache=True)
    second = holocon.derive(pendulum_from_strings(), use_cache=True)  # the same system, written another way
    events = [line.split()[0] for line in log.read_text().splitlines()]
    assert events[:2] == ["miss", "stored"] and "hit" in events[2:]
    assert second.accelerations == first.accelerations


# --- bad input: the same message as the loader's for the same content in a file -------------------------------

BASE_YAML = {
    "name": "name: p", "coordinates": "coordinates: [x, y]", "parameters": "parameters: {m: 1.0, l: 1.0, g: 9.81}",
    "kinetic": "kinetic: m*(dot(x)**2 + dot(y)**2)/2", "potential": "potential: m*g*y",
    "constraints": "constraints:\n  - x**2 + y**2 = l**2",
}  # fmt: skip
BASE_PYTHON: dict[str, object] = {
    "name": "p", "coordinates": [X, Y], "parameters": {M: 1.0, L: 1.0, G: 9.81},
    "kinetic": M * (X.diff(T) ** 2 + Y.diff(T) ** 2) / 2, "potential": M * G * Y, "constraints": [sp.Eq(X**2 + Y**2, L**2)],
}  # fmt: skip
GG, MU, LAMBDA = sp.Symbol("gg"), sp.Symbol("mu"), sp.Symbol("lambda")
F = dynamicsymbols("f")

# (case, Python arguments changed, the same change in a file)
BAD = [
    ("unknown name", {"potential": M * GG * Y}, {"potential": "potential: m*gg*y"}),
    ("unknown name as string", {"potential": "m*gg*y"}, {"potential": "potential: m*gg*y"}),
    ("velocity in a constraint", {"constraints": [sp.Eq(X**2 + Y**2, L**2 + X.diff(T))]}, {"constraints": "constraints: ['x**2 + y**2 = l**2 + dot(x)']"}),
    ("function off the whitelist", {"potential": M * G * sp.acosh(Y)}, {"potential": "potential: m*g*acosh(y)"}),
    ("undefined function", {"potential": sp.Function("h")(Y)}, {"potential": "potential: h(y)"}),
    ("derivative of a non-coordinate", {"potential": F.diff(T)}, {"potential": "potential: dot(f)"}),
    ("derivative of a parameter", {"parameters": {M: 1.0, L: 1.0, G: 9.81, F: 1.0}, "potential": F.diff(T)},
     {"parameters": "parameters: {m: 1.0, l: 1.0, g: 9.81, f: 1.0}", "potential": "potential: dot(f)"}),
    ("acceleration in kinetic", {"kinetic": M * X.diff(T, 2)}, {"kinetic": "kinetic: m*ddot(x)"}),
    ("equation as energy", {"potential": sp.Eq(M * G * Y, 0)}, {"potential": "potential: m*g*y = 0"}),
    ("duplicate names", {"parameters": {M: 1.0, L: 1.0, G: 9.81, X: 2.0}}, {"parameters": "parameters: {m: 1.0, l: 1.0, g: 9.81, x: 2.0}"}),
    ("duplicate key", {"parameters": {M: 1.0, L: 1.0, G: 9.81, "m": 2.0}}, {"parameters": "parameters: {m: 1.0, l: 1.0, g: 9.81, m: 2.0}"}),
    ("reserved t", {"coordinates": [X, Y, T]}, {"coordinates": "coordinates: [x, y, t]"}),
    ("reserved mu", {"parameters": {M: 1.0, L: 1.0, G: 9.81, MU: 1.0}}, {"parameters": "parameters: {m: 1.0, l: 1.0, g: 9.81, mu: 1.0}"}),
    ("reserved multiplier", {"coordinates": [X, Y, "lambda_1"]}, {"coordinates": "coordinates: [x, y, lambda_1]"}),
    ("keyword name", {"coordinates": [X, Y, LAMBDA]}, {"coordinates": "coordinates: [x, y, lambda]"}),
    ("no coordinates", {"coordinates": []}, {"coordinates": "coordinates: []"}),
    ("no kinetic", {"kinetic": None, "potential": None}, {"kinetic": None, "potential": None}),
    ("kinetic and lagrangian", {"lagrangian": M * X.diff(T) ** 2}, {"lagrangian": "lagrangian: m*dot(x)**2"}),
    ("too many constraints", {"constraints": [sp.Eq(X, 1), sp.Eq(Y, 1), X + Y]}, {"constraints": "constraints: [x = 1, y = 1, x + y]"}),
    ("constraint without a coordinate", {"constraints": [L - 1]}, {"constraints": "constraints: [l - 1]"}),
    ("force on a parameter", {"forces": {M: 1}}, {"forces": "forces: {m: 1}"}),
    ("initial of a parameter", {"initial": {G: 1}}, {"initial": "initial: {g: 1}"}),
    ("initial not constant", {"initial": {X: 2 * Y}}, {"initial": "initial: {x: 2*y}"}),
    ("bad system name", {"name": "a b"}, {"name": "name: a b"}),
    ("list as energy", {"potential": [M, G]}, {"potential": "potential: [m, g]"}),
    ("mu not a number", {"mu": M}, {"mu": "mu: m"}),
]


def without_positions(message: str) -> str:
    """A message with the places only a file has ('at line 3', '(first at line 2, again at line 4)') removed."""
    return re.sub(r" \(first at line [^)]*\)| at line \d+", "", message)


def yaml_error(changes: dict[str, str | None]) -> SystemFileError:
    parts = {**BASE_YAML, **changes}
    with pytest.raises(SystemFileError) as caught:
        load_system_text("\n".join(part for part in parts.values() if part is not None) + "\n", "bad.yaml")
    return caught.value


@pytest.mark.parametrize(("python", "in_yaml"), [case[1:] for case in BAD], ids=[case[0] for case in BAD])
def test_bad_input_is_refused_with_the_loaders_message(python: dict[str, object], in_yaml: dict[str, str | None]) -> None:
    expected = yaml_error(in_yaml)
    arguments = {**BASE_PYTHON, **python}
    with pytest.raises(SystemFileError) as caught:
        holocon.system(**{key: value for key, value in arguments.items() if value is not None})
    assert caught.value.position is None and expected.position is not None
    assert caught.value.message == without_positions(expected.message)
    assert caught.value.hint == expected.hint
    assert caught.value.format().startswith("error: ")


def test_parameter_without_value_is_refused_where_it_is_needed() -> None:
    built = holocon.system(**{**BASE_PYTHON, "parameters": {M: 1.0, L: 1.0, G: None}})
    assert built.parameter_values == {"m": 1.0, "l": 1.0, "g": None}  # allowed, as in a file, until a value is needed
    loaded = load_system_text("\n".join({**BASE_YAML, "parameters": "parameters: {m: 1.0, l: 1.0, g: }"}.values()), "p.yaml")
    messages = []
    for system in (built, loaded):
        with pytest.raises(HoloconError) as caught:
            solve(system)
        messages.append(caught.value.message)
    assert messages == ["parameter 'g' has no value"] * 2


S = sp.Symbol("s")
# What the expression language cannot say, refused before anything is parsed (no file could say it)
UNWRITABLE = [
    ("coordinate of another variable", {"potential": sp.Function("x")(S)}, "'x(s)' is a function of 's', not of the time 't'"),
    ("derivative by another variable", {"potential": sp.Derivative(X, S)}, "not with respect to the time 't'"),
    ("third derivative", {"potential": X.diff(T, 3)}, "is of order 3"),
    ("derivative of an expression", {"potential": sp.Derivative(X * Y, T)}, "is not of a coordinate or definition of the time 't'"),
    ("symbol name off the language", {"potential": sp.Symbol("m g")}, "the sympy symbol 'm g' is not a name of the expression language"),
    ("dummy symbol", {"potential": sp.Dummy("d")}, "starts with '_'"),
    ("infinite number", {"mu": float("inf")}, "in 'mu': inf is not a finite number"),
    ("infinity", {"potential": sp.oo * Y}, "in 'potential': expression is undefined or infinite"),
    ("not an expression", {"potential": object()}, "'potential' must be a sympy expression, a number or a string, not object"),
]


@pytest.mark.parametrize(("python", "expected"), [case[1:] for case in UNWRITABLE], ids=[case[0] for case in UNWRITABLE])
def test_sympy_the_language_cannot_write_is_refused(python: dict[str, object], expected: str) -> None:
    with pytest.raises(SystemFileError) as caught:
        holocon.system(**{**BASE_PYTHON, **python})
    assert expected in caught.value.message
    assert caught.value.position is None


def test_messages_name_the_entry() -> None:
    with pytest.raises(SystemFileError, match=r"^in the force on 'x': the sympy symbol 'a b'"):
        holocon.system(**BASE_PYTHON, forces={X: sp.Symbol("a b")})
    with pytest.raises(SystemFileError, match=r"^in constraint 2: the derivative"):
        holocon.system(**{**BASE_PYTHON, "constraints": [X - 1, sp.Derivative(X * Y, T)]})


def test_definitions_forces_and_time_from_sympy() -> None:
    tau = sp.Symbol("tau")
    q = sp.Function("q")(tau)
    r, b = sp.symbols("r b")
    built = holocon.system(
        coordinates=[q], time=tau, parameters={M: 2, b: "1/10"}, definitions={r: 2 * q},
        kinetic=M * q.diff(tau) ** 2 / 2, potential=r**2, forces={q: -b * q.diff(tau)}, initial={q: 1, q.diff(tau): "b"},
    )
    assert built.time.name == "tau" and built.definitions[0][0] == "r"
    assert str(built.potential) == "4*q**2" and str(built.forces[0]) == "-b*dot(q)"
    assert same_system(built, load_system_text(built.to_yaml(), "copy.yaml")) == []


def test_the_documented_example_runs_and_prints_as_documented() -> None:
    text = (REPO / "docs" / "system-format.md").read_text(encoding="utf-8")
    section = text.split("## From Python", 1)[1].split("\n## ", 1)[0]
    code, written = re.findall(r"```(?:python|yaml)\n(.*?)```", section, re.DOTALL)
    namespace: dict[str, object] = {}
    exec(compile(code, "system-format.md", "exec"), namespace)  # noqa: S102 - the repository's own documented example
    assert namespace["pendulum"].to_yaml() == written
    assert_same_motion(namespace["solution"], holocon.solve(PENDULUM))
