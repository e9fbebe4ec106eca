"""`holocon sweep` end to end, as a real subprocess: formats, files, plots, exit statuses, --jobs and --scheduler local."""

from __future__ import annotations

import io
import json
import subprocess
from pathlib import Path

import pandas
import pytest
from helpers import run_holocon

import holocon

pytestmark = pytest.mark.slow  # real `holocon sweep` processes, some on a dask cluster

SMALL = ["pendulum", "--mu", "0,0.2", "--initial", "x=0.2:0.6:3", "--t-end", "2", "--samples", "11"]


def sweep(*args: str, cache: Path) -> subprocess.CompletedProcess:
    """The installed command as a real subprocess, with its own cache directory."""
    return run_holocon("sweep", *args, cache=cache, env={"NO_COLOR": "1"})


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def serial(cache: Path) -> subprocess.CompletedProcess:
    return sweep(*SMALL, cache=cache)


def test_csv_on_stdout_matches_the_library(serial: subprocess.CompletedProcess) -> None:
    assert serial.returncode == 0, serial.stderr
    rows = pandas.read_csv(io.BytesIO(serial.stdout), keep_default_na=False)
    assert rows.columns.tolist()[:4] == ["run", "mu [1/s]", "initial.x [m]", "x [m]"]
    assert rows["run"].tolist() == list(range(6))
    frame = holocon.sweep("pendulum", mu=[0, 0.2], initial={"x": "0.2:0.6:3"}, t_end=2, samples=11).runs
    assert rows["x [m]"].tolist() == frame["x"].tolist()  # shortest round-trip floats: exactly the same numbers
    assert b"6 of 6 runs have a note" in serial.stderr  # the lower of the two positions of y was chosen


def test_jobs_and_local_cluster_write_the_same_bytes(serial: subprocess.CompletedProcess, cache: Path) -> None:
    jobs = sweep(*SMALL, "--jobs", "2", "--batch-size", "2", cache=cache)
    assert jobs.returncode == 0, jobs.stderr
    assert jobs.stdout == serial.stdout
    local = sweep(*SMALL, "--scheduler", "local", "--jobs", "2", "--batch-size", "1", cache=cache)
    assert local.returncode == 0, local.stderr
    assert local.stdout == serial.stdout


def test_output_files_and_formats(tmp_path: Path, cache: Path, serial: subprocess.CompletedProcess) -> None:
    target = tmp_path / "rows.csv"
    written = sweep(*SMALL, "-o", str(target), "-q", cache=cache)
    assert written.returncode == 0 and written.stdout == b"" and written.stderr == b""
    assert target.read_bytes() == serial.stdout
    lines = sweep(*SMALL, "--format", "jsonl", cache=cache).stdout.decode().splitlines()
    records = [json.loads(line) for line in lines]
    assert [r["run"] for r in records] == list(range(6)) and records[0]["energy_drift"] is not None
    assert records[3]["energy_drift"] is None  # mu = 0.2: no energy to conserve
    parquet = tmp_path / "rows.parquet"
    trajectories = tmp_path / "traj.parquet"
    assert sweep(*SMALL, "-o", str(parquet), "--trajectories", str(trajectories), cache=cache).returncode == 0
    # the CSV's headers carry units, the Parquet's column names are plain keys
    assert pandas.read_parquet(parquet)["x"].tolist() == pandas.read_csv(target)["x [m]"].tolist()
    assert len(pandas.read_parquet(trajectories)) == 6 * 11
    resumed = sweep(*SMALL, "-o", str(parquet), "--resume", cache=cache)
    assert resumed.returncode == 0 and pandas.read_parquet(parquet)["x"].tolist() == pandas.read_csv(target)["x [m]"].tolist()


def test_plots(tmp_path: Path, cache: Path) -> None:
    from PIL import Image

    line = tmp_path / "line.png"
    heat = tmp_path / "heat.png"
    assert sweep("spinning-hoop", "--set", "omega=3:8:6", "--t-end", "5", "--samples", "5", "--plot", str(line), "-q", cache=cache).returncode == 0
    done = sweep("spinning-hoop", "--set", "omega=3:8:4", "--mu", "0.5,1", "--t-end", "5", "--samples", "5",
                 "--plot", str(heat), "--metric", "max(theta)", "-q", cache=cache)
    assert done.returncode == 0, done.stderr
    for path in (line, heat):
        assert Image.open(path).size[0] > 400


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--mu", "0:1"], b"--mu: '0:1' is not START:STOP:COUNT"),
        (["--set", "G=1"], b"has no parameter 'G'"),
        (["--initial", "x=abc"], b"--initial x: 'abc' is not a number"),
        (["--format", "parquet"], b"--format parquet needs --output"),
        (["--zip", "--mu", "0,1", "--set", "g=1,2,3"], b"--zip pairs the values"),
        (["--mu", "0,1", "--set", "g=1,2", "--initial", "x=0.1,0.2", "--plot", "p.png"], b"--plot draws one or two"),
        (["--mu", "0,1", "--metric", "x"], b"--metric only chooses"),
        (["--mu", "0,1", "--plot", "p.png", "--metric", "nope"], b"--metric nope: no such numeric column"),
    ],
)
def test_a_wrong_command_line_exits_2(args: list[str], message: bytes, cache: Path, tmp_path: Path) -> None:
    run = sweep("pendulum", *args, cache=cache)
    assert run.returncode == 2
    assert message in run.stderr and b"Traceback" not in run.stderr
    assert run.stdout == b""


def test_failed_runs_exit_1_and_the_rows_are_still_written(tmp_path: Path, cache: Path) -> None:
    target = tmp_path / "rows.csv"
    run = sweep("pendulum", "--set", "m=1,0", "--t-end", "1", "--samples", "3", "-o", str(target), cache=cache)
    assert run.returncode == 1
    assert b"1 of 2 runs failed" in run.stderr
    rows = pandas.read_csv(target, keep_default_na=False)
    assert rows["status"].tolist() == ["ok", "failed"] and "singular" in rows["message"][1]
