"""holocon.analysis.sweep: plans, rows, writers, resume, and the same bytes from every engine (Dask workers killed included)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pandas
import pyarrow.parquet as pq
import pytest
from conftest import SYSTEMS_DIR
from helpers import run_python

import holocon
from holocon.analysis.sweep import Engine, Outputs, Settings, execute, make_plan, parse_values, parts_directory
from holocon.errors import UsageError
from holocon.io.load import load_system
from holocon.numeric.integrate import solve
from holocon.numeric.model import build_numeric_model

pytestmark = pytest.mark.slow  # sweeps through batches, dask clusters and killed workers

PENDULUM = SYSTEMS_DIR / "pendulum.yaml"
DOUBLE = SYSTEMS_DIR / "double-pendulum.yaml"
SHORT = Settings(t_end=2.0, samples=11)


@pytest.fixture(scope="module")
def pendulum():
    return load_system(PENDULUM)


def _csv(system, plan, tmp_path: Path, name: str, **options) -> bytes:
    path = tmp_path / name
    execute(system, plan, outputs=Outputs(path, "csv"), **options)
    return path.read_bytes()


# ------------------------------------------------------------------------------------------ plans


def test_value_specs() -> None:
    assert parse_values("0:1:5", "--mu")[0] == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert parse_values("9.7,9.81,9.9", "--set g")[0] == (9.7, 9.81, 9.9)
    assert parse_values("pi/2", "--mu")[0] == (np.pi / 2,)
    for bad in ("0:1", "0:1:x", "1,,2", "0:1:0", "__import__('os')", "1/0"):
        with pytest.raises(UsageError):
            parse_values(bad, "--mu")


def test_grid_zip_and_random_plans(pendulum) -> None:
    grid = make_plan(pendulum, mu="0,1", parameters={"g": "9,10,11"})
    assert [(run.mu, run.parameters) for run in grid.runs()][:4] == [
        (0.0, (("g", 9.0),)), (0.0, (("g", 10.0),)), (0.0, (("g", 11.0),)), (1.0, (("g", 9.0),))]
    assert grid.size() == 6
    zipped = make_plan(pendulum, mu="0:1:3", initial={"x": "0.1,0.2,0.3"}, zipped=True)
    assert [(run.mu, run.initial) for run in zipped.runs()] == [(0.0, (("x", 0.1),)), (0.5, (("x", 0.2),)), (1.0, (("x", 0.3),))]
    with pytest.raises(UsageError, match="as many values"):
        make_plan(pendulum, mu="0:1:3", initial={"x": "0.1,0.2"}, zipped=True)
    first = make_plan(pendulum, mu="0:1:3", parameters={"g": "9,10"}, random=50, seed=3).values()
    assert first == make_plan(pendulum, mu="0:1:3", parameters={"g": "9,10"}, random=50, seed=3).values()
    assert first != make_plan(pendulum, mu="0:1:3", parameters={"g": "9,10"}, random=50, seed=4).values()
    mus, gs = np.array(first).T
    assert 0 <= mus.min() and mus.max() <= 1 and len(set(mus)) == 50  # uniform in the range
    assert set(gs) == {9.0, 10.0}  # drawn among the listed values
    with pytest.raises(UsageError, match="no parameter 'G'"):
        make_plan(pendulum, parameters={"G": "1"})


# ------------------------------------------------------------------------------------------ rows


def test_rows_agree_with_individual_solves(pendulum) -> None:
    """The target's test: a 200-run sweep, every run within 1e-8 (relative) of holocon.numeric.integrate, residuals <= 1e-8."""
    frame = holocon.sweep(pendulum, mu="0:0.5:10", initial={"x": "-0.9:0.9:20"}, samples=11, batch_size=64).runs
    assert len(frame) == 200 and (frame["status"] == "ok").all()
    assert frame["constraint_residual"].max() <= 1e-8
    keys = ["x", "y", "dot(x)", "dot(y)"]
    model = build_numeric_model(pendulum)  # the one `solve` builds for itself on each call, built once
    for run in frame.index:
        reference = solve(pendulum, mu=frame.at[run, "mu"], initial={"x": frame.at[run, "initial.x"]}, method="numeric",
                          samples=11, model=model)
        expected = np.array([reference.samples[key][-1] for key in keys])
        got = frame.loc[run, keys].to_numpy(dtype=float)
        assert np.abs(got - expected).max() <= 1e-8 * np.abs(expected).max()
        lam = np.abs(reference.samples["lambda_1"]).max()
        assert abs(frame.at[run, "max_abs(lambda_1)"] - lam) <= 1e-8 * lam
        assert frame.at[run, "min(x)"] == pytest.approx(min(reference.samples["x"]), abs=1e-8)


def test_energy_drift_only_at_mu_zero(pendulum) -> None:
    frame = holocon.sweep(pendulum, mu="0,0.1", initial={"x": "0.3,0.8"}, samples=21).runs
    at_zero = frame[frame["mu"] == 0.0]["energy_drift"]
    assert at_zero.notna().all() and (at_zero < 1e-8).all()
    assert frame[frame["mu"] != 0.0]["energy_drift"].isna().all()


def test_failed_runs_are_rows_and_do_not_stop_the_others(pendulum, tmp_path: Path) -> None:
    # m = 0 makes the motion singular; x = 2 cannot be on the unit circle
    plan = make_plan(pendulum, parameters={"m": "1,0"}, initial={"x": "0.5,2"}, settings=SHORT)
    result = execute(pendulum, plan, outputs=Outputs(tmp_path / "rows.csv", "csv"))
    rows = pandas.read_csv(tmp_path / "rows.csv", keep_default_na=False)
    assert rows["status"].tolist() == ["ok", "failed", "failed", "failed"]
    assert "singular" in rows["message"][2] and "initial state" in rows["message"][1]
    assert result.failures == 3
    assert rows["x [m]"][1] == ""  # no state for a failed run (NaN is an empty field)
    alone = holocon.sweep(pendulum, initial={"x": 0.5}, t_end=2.0, samples=11).runs
    assert float(rows["x [m]"][0]) == alone["x"].iloc[0]


# ------------------------------------------------------------------------------------------ same bytes


def test_batch_size_and_engines_give_the_same_bytes(pendulum, tmp_path: Path) -> None:
    plan = make_plan(pendulum, mu="0:0.3:3", initial={"x": "0.2:0.8:4"}, settings=SHORT)
    reference = _csv(pendulum, plan, tmp_path, "serial.csv", batch_size=512)
    assert reference.count(b"\n") == 13
    assert _csv(pendulum, plan, tmp_path, "one.csv", batch_size=1) == reference
    assert _csv(pendulum, plan, tmp_path, "five.csv", batch_size=5) == reference
    assert _csv(pendulum, plan, tmp_path, "jobs.csv", batch_size=2, engine=Engine(jobs=2)) == reference
    assert _csv(pendulum, plan, tmp_path, "local.csv", batch_size=3, engine=Engine(scheduler="local", jobs=2)) == reference


def test_parquet_and_trajectories_do_not_depend_on_the_batches(pendulum, tmp_path: Path) -> None:
    plan = make_plan(pendulum, mu="0,0.2", initial={"x": "0.1:0.9:70"}, settings=SHORT)
    for size in (1000, 9):
        execute(pendulum, plan, outputs=Outputs(tmp_path / f"rows-{size}.parquet", "parquet", tmp_path / f"traj-{size}.parquet"), batch_size=size)
    assert (tmp_path / "rows-1000.parquet").read_bytes() == (tmp_path / "rows-9.parquet").read_bytes()
    assert (tmp_path / "traj-1000.parquet").read_bytes() == (tmp_path / "traj-9.parquet").read_bytes()
    trajectories = pq.ParquetFile(tmp_path / "traj-9.parquet")
    assert trajectories.metadata.num_rows == 140 * 11
    assert trajectories.metadata.num_row_groups == 3  # groups of 64 runs, whatever the batch size
    table = trajectories.read().to_pandas()
    assert table.columns.tolist() == ["run", "t", "x", "y", "dot(x)", "dot(y)", "lambda_1"]
    rows = pandas.read_parquet(tmp_path / "rows-9.parquet")
    last = table[table["t"] == 2.0].set_index("run")
    assert np.array_equal(last["x"].to_numpy(), rows["x"].to_numpy())
    assert not parts_directory(tmp_path / "rows-9.parquet").exists()
    result = holocon.sweep(pendulum, mu="0,0.2", initial={"x": "0.1:0.9:70"}, t_end=2.0, samples=11, trajectories=True)
    frame, dataset = result.runs, result.trajectories
    assert np.array_equal(dataset["x"].to_numpy().reshape(-1), table["x"].to_numpy())
    assert dataset["mu"].values.tolist() == frame["mu"].tolist()


def test_resume_skips_the_batches_already_written(pendulum, tmp_path: Path) -> None:
    plan = make_plan(pendulum, mu="0:0.4:5", initial={"x": "0.2,0.6"}, settings=SHORT)
    whole = tmp_path / "whole.parquet"
    execute(pendulum, plan, outputs=Outputs(whole, "parquet"), batch_size=3)
    target = tmp_path / "resumed.parquet"

    def interrupt(done: int, total: int) -> None:
        if done >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        execute(pendulum, plan, outputs=Outputs(target, "parquet"), batch_size=3, progress=interrupt)
    assert not target.exists() and len(list(parts_directory(target).iterdir())) == 2
    result = execute(pendulum, plan, outputs=Outputs(target, "parquet", resume=True), batch_size=4)
    assert result.computed == 4
    assert target.read_bytes() == whole.read_bytes()
    again = execute(pendulum, plan, outputs=Outputs(target, "parquet", resume=True))
    assert again.computed == 0 and target.read_bytes() == whole.read_bytes()
    other = make_plan(pendulum, mu="0:0.4:5", initial={"x": "0.2,0.7"}, settings=SHORT)
    with pytest.raises(UsageError, match="different sweep"):
        execute(pendulum, other, outputs=Outputs(target, "parquet", resume=True))


def test_a_killed_dask_worker_changes_nothing(tmp_path: Path) -> None:
    """A worker process killed mid-sweep: Dask reruns its batches on the restarted worker, the output is the same.

    Then the same cluster by its address (--scheduler ADDRESS): the same output again.
    """
    import logging

    from dask.distributed import Client, LocalCluster

    system = load_system(DOUBLE)
    plan = make_plan(system, mu="0,0.05", parameters={"m2": "0.5:2:12"}, settings=Settings(t_end=3.0, samples=7))
    reference = _csv(system, plan, tmp_path, "serial.csv")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        before = client.run(os.getpid)
        killed: list[int] = []

        def kill_one(done: int, total: int) -> None:
            if done and not killed:
                killed.append(next(iter(before.values())))
                os.kill(killed[0], signal.SIGKILL)

        output = _csv(system, plan, tmp_path, "killed.csv", batch_size=1, engine=Engine(client=client), progress=kill_one)
        client.wait_for_workers(2, timeout=60)
        after = client.run(os.getpid)
        reruns = client.run_on_scheduler(_processing_transitions)
        # the same cluster reached by its address, as --scheduler ADDRESS does
        by_address = _csv(system, plan, tmp_path, "address.csv", batch_size=4, engine=Engine(scheduler=cluster.scheduler_address))
    assert by_address == reference
    assert killed and killed[0] not in after.values()  # the worker really died (its nanny started a new one)
    assert reruns > plan.size()  # and some batch was processed more than once
    assert output == reference


def _processing_transitions(dask_scheduler) -> int:
    return sum(1 for entry in dask_scheduler.transition_log if str(entry[0]).startswith("holocon-sweep-") and entry[2] == "processing")


# ------------------------------------------------------------------------------------------ imports


def test_import_holocon_and_derive_stay_light() -> None:
    heavy = ("numpy", "pandas", "pyarrow", "dask", "distributed", "xarray")
    code = (
        "import sys, holocon\n"
        f"assert not [m for m in {heavy!r} if m in sys.modules], 'import holocon'\n"
        "assert callable(holocon.sweep)\n"
        "from holocon.cli import main\n"
        "try:\n    main(['derive', 'pendulum', '--section', 'equations', '--no-cache'])\n"
        "except SystemExit:\n    pass\n"
        f"loaded = [m for m in {heavy[1:]!r} if m in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    run = run_python(code, timeout=120)
    assert run.returncode == 0, run.stderr
