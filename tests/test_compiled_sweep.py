"""The compiled engine through the sweep and the library: the same bytes for every batch size and worker count,
rows within 1e-8 of the DOP853 engine, and holocon.sweep(..., engine=...) naming the engine that ran."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled engine needs numba (pip install '.[fast]'); .ci/run installs it")
# each process that integrates compiles the integrator and the system (about 10 s of CPU): one in process (the
# worker that runs tests/test_compiled.py too, through xdist_group), two workers
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("numba")]

from conftest import SYSTEMS_DIR

import holocon
from holocon.analysis.sweep import Engine, Outputs, Settings, execute, make_plan
from holocon.io.load import load_system

PENDULUM = SYSTEMS_DIR / "pendulum.yaml"
# the smallest shipped system with a constraint; a failing run (x = 2 is off the unit circle) among the others
VALUES = {"mu": "0,0.3", "initial": {"x": "0.2,0.5,0.8,2,0.95"}}


@pytest.fixture(scope="module")
def pendulum():
    return load_system(PENDULUM)


def _csv(system, tmp_path: Path, name: str, **options) -> bytes:
    plan = make_plan(system, mu=VALUES["mu"], initial=VALUES["initial"], settings=Settings(t_end=2.0, samples=11))
    path = tmp_path / name
    execute(system, plan, outputs=Outputs(path, "csv"), **options)
    return path.read_bytes()


def test_the_compiled_rows_are_the_same_bytes_for_any_batch_and_any_workers(pendulum, tmp_path: Path) -> None:
    reference = _csv(pendulum, tmp_path, "one-batch.csv", batch_size=512, engine=Engine(numeric="compiled"))
    assert reference.count(b"\n") == 11 and reference.count(b",failed,") == 2
    for size in (1, 3):
        assert _csv(pendulum, tmp_path, f"batch-{size}.csv", batch_size=size, engine=Engine(numeric="compiled")) == reference
    two = _csv(pendulum, tmp_path, "two-workers.csv", batch_size=2, engine=Engine(jobs=2, numeric="compiled"))
    assert two == reference  # a LocalCluster of two processes, each compiling its own copy


def test_holocon_sweep_takes_the_engine(pendulum) -> None:
    options = {"mu": VALUES["mu"], "initial": VALUES["initial"], "t_end": 2.0, "samples": 11}
    compiled = holocon.sweep(pendulum, engine="compiled", **options)
    default = holocon.sweep(pendulum, **options)
    assert (compiled.engine, default.engine, default.compile_seconds) == ("compiled", "dop853", 0.0)
    assert compiled.compile_seconds > 0
    assert compiled.runs["status"].tolist() == default.runs["status"].tolist()
    assert compiled.runs["message"].tolist() == default.runs["message"].tolist()
    for column in ("x", "y", "dot(x)", "dot(y)", "max_abs(lambda_1)", "constraint_residual"):
        a, b = compiled.runs[column].to_numpy(), default.runs[column].to_numpy()
        scale = np.nanmax(np.abs(b)) if column != "constraint_residual" else 1.0
        assert np.allclose(a, b, rtol=1e-8, atol=1e-8 * scale, equal_nan=True), column
