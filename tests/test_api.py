"""The public API: plain functions taking a path, a built-in name or a System, shared defaults, and result records."""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas
import pytest
import xarray
from conftest import SYSTEMS_DIR, loaded
from helpers import invoke

import holocon
from holocon.analysis.sweep import SweepResult

PUBLIC = ("derive", "solve", "sweep", "linearize", "export", "report")
PENDULUM = SYSTEMS_DIR / "pendulum.yaml"
SHORT = {"t_end": 1.0, "samples": 5}


def _forms() -> dict[str, object]:
    """The three ways of naming the Cartesian pendulum: a path, a built-in name, a System."""
    return {"path": PENDULUM, "name": "pendulum", "system": loaded(str(PENDULUM))}


def _without_source(text: str) -> dict:
    """A JSON document without its `source` key, which says how the system was named."""
    document = json.loads(text)
    document.pop("source")
    return document


# ------------------------------------------------------------------------------------------ functions


@pytest.mark.parametrize("name", PUBLIC)
def test_public_names_are_plain_documented_functions(name: str) -> None:
    function = getattr(holocon, name)
    assert inspect.isfunction(function) and function.__module__ == "holocon._api"
    assert function.__doc__ and "\n" not in function.__doc__.strip()
    first = next(iter(inspect.signature(function).parameters.values()))
    assert first.name == "system" and first.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
    assert name in holocon.__all__


def test_shared_parameters_have_the_same_names_kinds_and_defaults() -> None:
    signatures = {name: inspect.signature(getattr(holocon, name)).parameters for name in PUBLIC}
    shared = {"mu", "parameters", "initial", "t_end", "samples", "rtol", "atol", "use_cache", "explicit", "solve_budget", "simplify_budget"}
    for parameter in shared:
        owners = {name: parameters[parameter] for name, parameters in signatures.items() if parameter in parameters}
        assert len(owners) >= 2, parameter
        defaults = {owner.default for owner in owners.values()}
        assert len(defaults) == 1, (parameter, {name: owner.default for name, owner in owners.items()})
        assert all(owner.kind is inspect.Parameter.KEYWORD_ONLY for owner in owners.values()), parameter
    assert all(parameters["use_cache"].default is True for parameters in signatures.values())
    for name in ("solve", "sweep"):  # the integration settings of a single solve and of a sweep
        assert {"mu", "parameters", "initial", "t_end", "samples", "rtol", "atol"} <= set(signatures[name])
    assert signatures["solve"]["t_end"].default == signatures["report"]["t_end"].default == 10.0
    # every keyword of one function that another has too is in the shared set: nothing drifts unnoticed
    keywords = [set(parameters) - {"system"} for parameters in signatures.values()]
    common = {key for i, first in enumerate(keywords) for second in keywords[i + 1:] for key in first & second}
    assert common == shared


@pytest.mark.parametrize("form", ["path", "name", "system"])
def test_derive_accepts_every_form(form: str) -> None:
    derivation = holocon.derive(_forms()[form])
    reference = holocon.derive(loaded(str(PENDULUM)))
    assert derivation.accelerations == reference.accelerations and derivation.multipliers == reference.multipliers
    assert _without_source(derivation.to_json()) == _without_source(reference.to_json())


def test_solve_gives_the_same_motion_for_every_form_and_from_the_code_cache() -> None:
    documents = {form: _without_source(holocon.solve(system, mu=0.2, **SHORT).to_json()) for form, system in _forms().items()}
    assert documents["path"] == documents["name"] == documents["system"]
    # a second solve of the file comes from the numeric code cache: the sympy-free summary, the same numbers
    again = holocon.solve("pendulum", mu=0.2, **SHORT)
    assert type(again.system).__name__ == "SystemInfo"
    assert _without_source(again.to_json()) == documents["name"]
    fresh = holocon.solve("pendulum", mu=0.2, use_cache=False, **SHORT)
    assert type(fresh.system).__name__ == "System" and _without_source(fresh.to_json()) == documents["name"]
    assert documents["name"]["samples"]["x"][0] == 0.5 and len(documents["name"]["samples"]["t"]) == 5


def test_sweep_gives_equal_results_for_every_form() -> None:
    results = [holocon.sweep(system, mu=[0.0, 0.1], initial={"x": [0.2, 0.4]}, **SHORT) for system in _forms().values()]
    assert results[0] == results[1] == results[2]
    assert len(results[0].runs) == 4 and (results[0].runs["status"] == "ok").all()


def test_linearize_gives_equal_results_for_every_form() -> None:
    results = [holocon.linearize(system, about={"x": 0.1}, mu=0.2) for system in _forms().values()]
    documents = [_without_source(result.to_json()) for result in results]
    assert documents[0] == documents[1] == documents[2]
    # at rest at the bottom of the unit circle, the one mode has omega^2 = g/l
    assert results[0].equilibrium["y"] == pytest.approx(-1.0) and results[0].omega_squared[0] == pytest.approx(9.81)
    assert results[0].verdict == "stable"


def test_export_gives_the_same_code_for_every_form() -> None:
    sources = {form: holocon.export(system, "python") for form, system in _forms().items()}
    assert sources["path"] == sources["system"]
    # the code names the file as given (pendulum.yaml, or the built-in pendulum); the rest is the same
    assert sources["path"].replace("pendulum.yaml", "pendulum") == sources["name"]
    assert "SOURCE = 'pendulum'" in sources["name"] and sources["name"].count("\n") > 20
    compile(sources["name"], "pendulum.py", "exec")


@pytest.mark.slow
def test_report_gives_the_same_document_for_every_form(tmp_path: Path) -> None:
    texts = {}
    for form, system in _forms().items():
        (tmp_path / form).mkdir()
        written = holocon.report(system, tmp_path / form / "report.tex", mu=0.2, **SHORT)
        assert written.pages is None and written.path == tmp_path / form / "report.tex"
        texts[form] = written.path.read_text()
    assert texts["path"] == texts["system"]
    assert len(texts["name"]) > 1000 and r"\lambda_{1}" in texts["name"]


def test_a_bad_system_argument_is_a_clear_error() -> None:
    with pytest.raises(holocon.SystemFileError, match="cannot read the file"):
        holocon.solve("no-such-system.yaml")


def test_sweep_names_its_engine_and_refuses_an_unknown_one() -> None:
    result = holocon.sweep("pendulum", initial={"x": [0.2]}, **SHORT)
    assert (result.engine, result.compile_seconds) == ("dop853", 0.0)
    assert inspect.signature(holocon.sweep).parameters["engine"].default == "dop853"
    with pytest.raises(holocon.UsageError, match="`engine` must be one of dop853, compiled, taylor, got 'rk4'"):
        holocon.sweep("pendulum", initial={"x": [0.2]}, engine="rk4", **SHORT)


# ------------------------------------------------------------------------------------------ records


@pytest.fixture(scope="module")
def swept() -> SweepResult:
    return holocon.sweep("pendulum", mu=[0, 0.2], initial={"x": "0.2:0.6:3"}, t_end=2, samples=11, trajectories=True)


def test_sweep_result_is_a_frozen_record_of_rows_and_trajectories(swept: SweepResult) -> None:
    assert isinstance(swept, SweepResult) and holocon.SweepResult is SweepResult and dataclasses.is_dataclass(swept)
    with pytest.raises(dataclasses.FrozenInstanceError):
        swept.runs = None  # type: ignore[misc]
    assert isinstance(swept.runs, pandas.DataFrame) and isinstance(swept.trajectories, xarray.Dataset)
    assert swept.runs["run"].tolist() == list(range(6)) and swept.runs.index.name == "run"
    assert dict(swept.trajectories.sizes) == {"run": 6, "t": 11}
    # the end state of each run's trajectory is its row's state
    assert swept.trajectories["x"].isel(t=-1).values.tolist() == swept.runs["x"].tolist()
    assert swept.to_pandas() is swept.runs and swept.to_xarray() is swept.trajectories
    rows_only = holocon.sweep("pendulum", mu=[0, 0.2], initial={"x": "0.2:0.6:3"}, t_end=2, samples=11)
    assert rows_only.trajectories is None and rows_only.runs.equals(swept.runs) and rows_only != swept
    dataset = rows_only.to_xarray()
    assert dict(dataset.sizes) == {"run": 6} and dataset["mu"].values.tolist() == swept.runs["mu"].tolist()
    assert dataset["status"].values.tolist() == ["ok"] * 6


def test_sweep_to_json_is_the_command_lines_json_lines(swept: SweepResult) -> None:
    run = invoke("sweep", "pendulum", "--mu", "0,0.2", "--initial", "x=0.2:0.6:3", "--t-end", "2", "--samples", "11",
                 "-f", "jsonl", "-q")
    assert run.exit_code == 0, run.output
    assert swept.to_json() == run.stdout
    assert [json.loads(line)["run"] for line in run.stdout.splitlines()] == list(range(6))


def test_solution_to_json_is_the_command_lines_document() -> None:
    solution = holocon.solve("pendulum", mu=0.2, **SHORT)
    run = invoke("solve", "pendulum", "--mu", "0.2", "--t-end", "1", "--samples", "5", "-f", "json")
    assert run.exit_code == 0, run.output
    assert solution.to_json() == run.stdout
    lines = invoke("solve", "pendulum", "--mu", "0.2", "--t-end", "1", "--samples", "5", "-f", "jsonl")
    assert solution.to_json(lines=True) == lines.stdout and lines.stdout.count("\n") == 1
    frame = solution.to_pandas()
    assert frame.index.name == "t" and list(frame.columns) == ["x", "y", "dot(x)", "dot(y)", "lambda_1"]
    assert set(solution.to_xarray().data_vars) == set(frame.columns)


def test_derivation_to_json_is_the_command_lines_document() -> None:
    derivation = holocon.derive("pendulum", canonical=True)  # `holocon derive` reports the canonical part too
    run = invoke("derive", "pendulum", "-f", "json")
    assert run.exit_code == 0, run.output
    assert derivation.to_json() == run.stdout
    assert derivation.to_json(lines=True) == invoke("derive", "pendulum", "-f", "jsonl").stdout


def test_linearization_to_json_is_the_command_lines_document() -> None:
    result = holocon.linearize("pendulum", about={"x": 0.1}, mu=0.2)
    run = invoke("linearize", "pendulum", "--about", "x=0.1", "--mu", "0.2", "-f", "json")
    assert run.exit_code == 0, run.output
    assert result.to_json() == run.stdout
    assert json.loads(run.stdout)["format"] == "holocon/linearization"


# ------------------------------------------------------------------------------------------ import cost


@pytest.mark.slow
def test_a_repeated_solve_of_a_file_runs_from_the_code_cache_without_sympy(tmp_path: Path) -> None:
    script = textwrap.dedent("""
        import sys
        import holocon
        solution = holocon.solve("disk", mu=0.1, t_end=1, samples=5)
        print(type(solution.system).__name__, "sympy" in sys.modules, solution.samples["theta"][-1])
    """)
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache)}
    first, second = (
        subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False, env=env)
        for _ in range(2)
    )
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    kind, with_sympy, theta = first.stdout.split()
    assert (kind, with_sympy) == ("System", "True")  # derived and generated, then stored
    assert second.stdout.split() == ["SystemInfo", "False", theta]  # the same number, on numpy alone


def test_import_holocon_loads_neither_sympy_nor_numpy() -> None:
    script = textwrap.dedent("""
        import inspect, sys
        import holocon
        assert all(inspect.isfunction(getattr(holocon, name)) for name in {names!r})
        holocon.Solution, holocon.System, holocon.Derivation
        print(sorted(name for name in ("sympy", "numpy", "scipy", "pandas", "xarray") if name in sys.modules))
    """).format(names=PUBLIC)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"
