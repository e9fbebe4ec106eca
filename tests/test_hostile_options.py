"""Hostile command-line sizes and hostile names: every size option is bounded before any allocation, and user
names never collide with the columns the outputs write themselves (issue 22, classes 3 and 5)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import holocon
from holocon.limits import MAX_BATCH_SIZE, MAX_RUNS, MAX_SAMPLES, LimitError, usable_cores

pytestmark = pytest.mark.slow  # real CLI runs under a memory limit

SECONDS = 60  # a refusal takes about a second (plus sympy for the sweep's value specs); an allocation of GiB far more
ADDRESS_SPACE = 3 * 2**30  # the child may not map more: an allocation of what was asked (7 GiB for --mu 0:1:1e9) fails loudly


def _limit_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def holocon_run(*args: str, cwd: Path, bounded: bool = True, seconds: float = SECONDS) -> tuple[int, str, str, float]:
    """`python -m holocon ARGS` in a real subprocess with bounded address space: status, stdout, stderr and seconds."""
    env = {**os.environ, "MPLBACKEND": "Agg", "HOLOCON_CACHE_DIR": str(cwd / "cache")}
    start = time.monotonic()
    process = subprocess.Popen([sys.executable, "-m", "holocon", *args], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               preexec_fn=_limit_memory if bounded else None)  # noqa: PLW1509  (setrlimit only, no locks taken)
    try:
        out, err = process.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        raise AssertionError(f"holocon {' '.join(args)} took more than {seconds} s") from None
    return process.returncode, out.decode(), err.decode(), time.monotonic() - start


# option, its value, the text that must name the limit; zero and negative values where they are invalid
CASES = [
    # solve
    (["solve", "disk", "--samples", str(MAX_SAMPLES + 1)], "--samples", f"{MAX_SAMPLES:,}"),
    (["solve", "disk", "--samples", str(10**9)], "--samples", f"{MAX_SAMPLES:,}"),
    (["solve", "disk", "--samples", "0"], "--samples", "at least 2"),
    (["solve", "disk", "--samples", "-5"], "--samples", "at least 2"),
    (["solve", "disk", "--rows", str(MAX_SAMPLES + 1)], "--rows", f"{MAX_SAMPLES:,}"),
    (["solve", "disk", "--rows", str(10**9)], "--rows", f"{MAX_SAMPLES:,}"),
    (["solve", "disk", "--rows", "0"], "--rows", "at least 2"),
    (["solve", "disk", "--samples", str(MAX_SAMPLES), "--mu", "1", "--mu", "2"], "--samples", "10,000,000"),
    # sweep: one range, the product of several, --random, --samples, --batch-size, --seed
    (["sweep", "pendulum", "--mu", f"0:1:{MAX_RUNS + 1}"], "--mu", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--mu", "0:1:1000000000"], "--mu", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--mu", "0:1:0"], "--mu 0:1:0", "at least 1"),
    (["sweep", "pendulum", "--set", f"g=1:2:{10**9}"], "--set g=", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--initial", f"x=0:1:{10**9}"], "--initial x=", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--mu", "0:1:1001", "--set", "g=1:2:1000"], "--mu 0:1:1001 --set g=1:2:1000", "1,001,000 runs"),
    (["sweep", "pendulum", "--mu", "0:1:100000", "--initial", "x=0:0.5:100000"], "--initial x=0:0.5:100000", f"{MAX_RUNS:,} runs"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--random", str(MAX_RUNS + 1)], "--random", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--random", str(10**9)], "--random", f"{MAX_RUNS:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--random", "0"], "--random", "at least 1"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--samples", str(MAX_SAMPLES + 1)], "--samples", f"{MAX_SAMPLES:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--samples", str(10**9)], "--samples", f"{MAX_SAMPLES:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--samples", "1"], "--samples", "at least 2"),
    (["sweep", "triangle", "--mu", "0:1:3", "--samples", str(MAX_SAMPLES)], "--samples", "10,000,000 values per batch"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--batch-size", str(MAX_BATCH_SIZE + 1)], "--batch-size", f"{MAX_BATCH_SIZE:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--batch-size", str(10**9)], "--batch-size", f"{MAX_BATCH_SIZE:,}"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--batch-size", "0"], "--batch-size", "at least 1"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--random", "2", "--seed", "-1"], "--seed", "from 0 to"),
    (["sweep", "pendulum", "--mu", "0:1:3", "--random", "2", "--seed", str(2**64)], "--seed", "from 0 to"),
    # rows kept in memory (a plot; Parquet is streamed) for a 10**6-run grid of a system with many columns
    (["sweep", "double-pendulum", "--mu", "0:1:1000", "--set", "g=1:2:1000", "--plot", "rows.png"], "--mu 0:1:1000", "20,000,000"),
    # linearize --sweep-param N (click's bound, already present)
    (["linearize", "shaken-pendulum", "--floquet", "--sweep-param", "nu=20:150:100000", "--plot", "k.png"], "--sweep-param", "10000"),
    (["linearize", "shaken-pendulum", "--floquet", "--sweep-param", "nu=20:150:0", "--plot", "k.png"], "--sweep-param", "10000"),
]


@pytest.mark.parametrize(("args", "option", "limit"), CASES, ids=[" ".join(case[0][:1] + case[0][2:])[:60] for case in CASES])
def test_a_size_out_of_bounds_is_refused_before_any_work(args: list[str], option: str, limit: str, tmp_path: Path) -> None:
    status, out, err, elapsed = holocon_run(*args, cwd=tmp_path)
    assert status == 2, (status, err)
    assert option in err and limit in err, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert out == "", out
    assert elapsed < SECONDS, elapsed
    assert sorted(path.name for path in tmp_path.iterdir() if path.name != "cache") == [], "a refused command wrote a file"


def test_jobs_beyond_the_cores_are_clamped_with_a_note(tmp_path: Path) -> None:
    status, out, err, _ = holocon_run("sweep", "pendulum", "--mu", "0,0.1", "--t-end", "0.5", "--samples", "3", "--jobs", "10000",
                                  cwd=tmp_path, bounded=False, seconds=300)  # a LocalCluster of the usable cores, not 10,000
    assert status == 0, err
    assert f"--jobs: 10,000 workers asked for, {usable_cores()} usable cores here: running {usable_cores()}" in err, err
    assert out.count("\n") == 3, out
    status, out, err, _ = holocon_run("solve", "disk", "disk", "--samples", "3", "--jobs", "10000", "-f", "csv", cwd=tmp_path, bounded=False, seconds=300)
    assert status == 0, err
    assert "--jobs: 10,000 workers asked for" in err and "Traceback" not in err, err


def test_the_library_refuses_the_same_sizes_without_naming_options() -> None:
    with pytest.raises(LimitError) as caught:
        holocon.sweep("pendulum", mu=f"0:1:{10**9}")
    assert caught.value.setting == "mu" and "--" not in caught.value.message and f"{MAX_RUNS:,}" in caught.value.message
    with pytest.raises(LimitError) as caught:
        holocon.solve("disk", samples=10**9)
    assert caught.value.setting == "samples" and "--" not in caught.value.message
    with pytest.raises(LimitError):
        holocon.sweep("pendulum", mu="0:1:1001", parameters={"g": "1:2:1000"})
    with pytest.raises(LimitError):
        holocon.sweep("pendulum", mu=[0.0, 0.1], batch_size=10**9)


HOSTILE = """\
name: hostile-names
time: tau
coordinates: [run, status, t, lam]
parameters:
  message: {value: 1.0}
  energy_drift: {value: 9.81}
  system: {value: 1.0}
  constraint_residual: {value: 2.0}
mu: 0.1
kinetic: message*(dot(run)**2 + dot(status)**2)/2 + dot(t)**2/2 + dot(lam)**2/2
potential: message*energy_drift*status + system*t**2/2 + constraint_residual*lam**2/2
constraints:
  - run**2 + status**2 = 1
initial:
  run: 0.5
  status: -0.8660254037844386
  t: 0.3
  lam: 0.1
  dot(run): 0
"""


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("hostile-names")
    (folder / "hostile.yaml").write_text(HOSTILE, encoding="utf-8")
    status, _, err, _ = holocon_run("check", "hostile.yaml", cwd=folder)
    assert status == 0, err  # every name below is one that check accepts
    return folder


def test_hostile_names_give_sweep_csv_and_parquet_with_distinct_correct_columns(hostile: Path) -> None:
    import csv
    import io

    import pyarrow.parquet as pq

    args = ["sweep", "hostile.yaml", "--set", "message=1,2", "--set", "energy_drift=9,10", "--t-end", "0.5", "--samples", "3"]
    status, out, err, _ = holocon_run(*args, cwd=hostile)
    assert status == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    header = rows[0]
    assert len(header) == len(set(header)), header
    assert header[:3] == ["run", "parameter.message", "parameter.energy_drift"], header
    for name in ("coordinate.run", "coordinate.status", "coordinate.t", "lam", "energy_drift", "status", "message"):
        assert name in header, (name, header)
    records = [dict(zip(header, row)) for row in rows[1:]]
    assert [r["run"] for r in records] == ["0", "1", "2", "3"]
    assert [r["status"] for r in records] == ["ok"] * 4
    assert [r["parameter.message"] for r in records] == ["1.0", "1.0", "2.0", "2.0"]
    assert [r["parameter.energy_drift"] for r in records] == ["9.0", "10.0", "9.0", "10.0"]
    for r in records:  # the coordinates' end state is on the circle run**2 + status**2 = 1
        assert abs(float(r["coordinate.run"]) ** 2 + float(r["coordinate.status"]) ** 2 - 1) < 1e-8, r
    assert "'run' is written as the column 'coordinate.run'" in err, err

    status, _, err, _ = holocon_run(*args, "-o", "rows.parquet", "--trajectories", "samples.parquet", cwd=hostile)
    assert status == 0, err
    table = pq.read_table(hostile / "rows.parquet").to_pydict()
    assert list(table) == header
    assert table["run"] == [0, 1, 2, 3] and table["status"] == ["ok"] * 4
    assert [f"{v!r}" for v in table["coordinate.run"]] == [r["coordinate.run"] for r in records]
    samples = pq.read_table(hostile / "samples.parquet")
    names = samples.column_names
    assert len(names) == len(set(names)) and names[:2] == ["run", "t"] and "coordinate.t" in names, names
    data = samples.to_pydict()
    assert data["t"][:3] == [0.0, 0.25, 0.5] and data["run"][:3] == [0, 0, 0]
    assert data["coordinate.t"][0] == pytest.approx(0.3)


def test_hostile_names_in_the_python_sweep_and_its_dataset(hostile: Path) -> None:
    result = holocon.sweep(str(hostile / "hostile.yaml"), parameters={"message": [1.0, 2.0]}, t_end=0.5, samples=3, trajectories=True)
    frame, dataset = result.runs, result.trajectories
    assert list(frame["run"]) == [0, 1] and list(frame["status"]) == ["ok", "ok"]
    assert list(frame["parameter.message"]) == [1.0, 2.0]
    assert list(dataset["t"].values) == [0.0, 0.25, 0.5]
    assert float(dataset["coordinate.t"].values[0, 0]) == pytest.approx(0.3)


def test_a_coordinate_named_t_keeps_the_time_axis_of_solve_json_and_csv(hostile: Path) -> None:
    status, out, err, _ = holocon_run("solve", "hostile.yaml", "--t-end", "1", "--samples", "3", "-f", "json", cwd=hostile)
    assert status == 0, err
    document = json.loads(out)
    samples = document["samples"]
    assert samples["t"] == [0.0, 0.5, 1.0]
    assert samples["coordinate.t"][0] == pytest.approx(0.3)
    assert {"run", "status", "lam", "dot(t)", "lambda_1"} <= set(samples)
    assert any("coordinate.t" in warning for warning in document["warnings"])
    status, out, err, _ = holocon_run("solve", "hostile.yaml", "--t-end", "1", "--samples", "3", "-f", "csv", cwd=hostile)
    assert status == 0, err
    header = out.splitlines()[0].split(",")
    assert header[:3] == ["system", "mu", "t"] and "coordinate.t" in header and len(header) == len(set(header)), header
    assert [line.split(",")[2] for line in out.splitlines()[1:]] == ["0.0", "0.5", "1.0"]
