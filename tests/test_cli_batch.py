"""Batches of files: input order, a bad file among good ones, --jobs, standard input, progress, --output."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO, run_holocon
from holocon.cli.app import run_batch, worker_count

pytestmark = pytest.mark.slow  # real CLI batches in worker processes, on terminals and in pipes

BATCH = ["systems/rotating-wire.yaml", "caldirola-kanai", "systems/disk.yaml"]  # cheap ones
BROKEN = "name: broken\ncoordinates: [x]\nparameters: {m: 1}\nkinetic: m*dot(x)**2/2 +\n"


def holocon(*args: str, cache: Path, stdin: bytes | None = None, cwd: Path = REPO) -> subprocess.CompletedProcess:
    """The installed command as a real subprocess, with its own cache directory."""
    return run_holocon(*args, cwd=cwd, cache=cache, env={"HOLOCON_CACHE_LOG": str(cache / "log")}, stdin=stdin or b"")


@pytest.fixture(scope="module")
def broken_batch(tmp_path_factory: pytest.TempPathFactory) -> dict[int, subprocess.CompletedProcess]:
    """The same batch with a broken file in the middle, run with --jobs 1 and --jobs 2 (fresh caches)."""
    folder = tmp_path_factory.mktemp("batch")
    (folder / "broken.yaml").write_text(BROKEN)
    files = [BATCH[0], BATCH[1], str(folder / "broken.yaml"), BATCH[2]]
    runs = {}
    for jobs in (1, 2):
        cache = folder / f"cache{jobs}"
        cache.mkdir()
        runs[jobs] = holocon("derive", *files, "--format", "jsonl", "--jobs", str(jobs), cache=cache)
    return runs


def test_a_broken_file_in_the_middle_fails_alone(broken_batch: dict[int, subprocess.CompletedProcess]) -> None:
    run = broken_batch[1]
    assert run.returncode == 1
    documents = [json.loads(line) for line in run.stdout.decode().splitlines()]
    assert [d["system"] for d in documents] == ["bead-on-rotating-wire", "caldirola-kanai", "disk-on-incline"]
    assert [d["source"] for d in documents] == [BATCH[0], BATCH[1], BATCH[2]]
    errors = run.stderr.decode().splitlines()
    assert re.search(r"broken\.yaml:4:\d+: error: in 'kinetic': ", errors[0]), errors  # named, with line and column
    assert "Traceback" not in run.stderr.decode()


def test_jobs_2_writes_the_same_bytes_as_jobs_1(broken_batch: dict[int, subprocess.CompletedProcess]) -> None:
    one, two = broken_batch[1], broken_batch[2]
    assert two.returncode == one.returncode == 1
    assert two.stdout == one.stdout
    assert two.stderr == one.stderr
    assert len(one.stdout.splitlines()) == 3


def test_jobs_0_and_text_format_match_sequential(tmp_path: Path) -> None:
    sequential = holocon("derive", *BATCH, "--no-cache", cache=tmp_path)
    parallel = holocon("derive", *BATCH, "--jobs", "0", cache=tmp_path)
    assert sequential.returncode == parallel.returncode == 0
    assert parallel.stdout == sequential.stdout
    assert b"\x1b" not in parallel.stdout  # a pipe gets no escape codes


def test_jq_pipeline_over_the_shipped_systems(tmp_path: Path) -> None:
    if shutil.which("jq") is None:
        pytest.fail("jq is part of the test environment")
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(tmp_path)}
    command = f"set -o pipefail; {sys.executable} -m holocon derive {' '.join(BATCH)} --format jsonl --jobs 2 | jq -r .system"
    run = subprocess.run(["bash", "-c", command], capture_output=True, cwd=REPO, env=env, timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.decode().split() == ["bead-on-rotating-wire", "caldirola-kanai", "disk-on-incline"]
    failing = subprocess.run(
        ["bash", "-c", command.replace("--jobs 2", "--jobs 2 missing.yaml")], capture_output=True, cwd=REPO, env=env, timeout=300,
        check=False,
    )
    assert failing.returncode == 2 and failing.stdout == b""


def test_standard_input_is_one_system_among_files(tmp_path: Path) -> None:
    text = (REPO / "systems" / "rotating-wire.yaml").read_bytes()
    run = holocon("derive", "caldirola-kanai", "-", "--format", "jsonl", "--jobs", "2", cache=tmp_path, stdin=text)
    assert run.returncode == 0, run.stderr
    documents = [json.loads(line) for line in run.stdout.splitlines()]
    assert [(d["system"], d["source"]) for d in documents] == [("caldirola-kanai", "caldirola-kanai"), ("bead-on-rotating-wire", "<stdin>")]
    broken = holocon("derive", "-", cache=tmp_path, stdin=BROKEN.encode())
    assert broken.returncode == 1
    assert re.match(r"<stdin>:4:\d+: error: in 'kinetic'", broken.stderr.decode())
    twice = holocon("derive", "-", "-", cache=tmp_path, stdin=text)
    assert twice.returncode == 2 and b"more than once" in twice.stderr


def test_a_missing_file_is_a_usage_error_before_any_work(tmp_path: Path) -> None:
    run = holocon("derive", BATCH[0], "no-such-file.yaml", cache=tmp_path)
    assert run.returncode == 2
    assert run.stdout == b""
    assert "no such file or built-in system: 'no-such-file.yaml'" in run.stderr.decode()
    assert not (tmp_path / "log").exists()  # nothing was derived


def test_output_file_gets_the_good_documents(tmp_path: Path) -> None:
    (tmp_path / "broken.yaml").write_text(BROKEN)
    target = tmp_path / "out.jsonl"
    run = holocon("derive", BATCH[1], str(tmp_path / "broken.yaml"), BATCH[0], "-f", "jsonl", "-o", str(target), "-j", "2", cache=tmp_path)
    assert run.returncode == 1
    assert run.stdout == b""
    assert [json.loads(line)["system"] for line in target.read_text().splitlines()] == ["caldirola-kanai", "bead-on-rotating-wire"]


def _with_terminal_stderr(args: list[str], cache: Path) -> tuple[int, bytes, bytes]:
    """Run holocon with stdout on a pipe and stderr on a pseudo-terminal; return status, stdout, terminal bytes."""
    master, slave = pty.openpty()
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache), "TERM": "xterm", "COLUMNS": "100"}
    env.pop("NO_COLOR", None)
    process = subprocess.Popen([sys.executable, "-m", "holocon", *args], stdout=subprocess.PIPE, stderr=slave, cwd=REPO, env=env)
    os.close(slave)
    terminal = b""
    while True:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            terminal += chunk
        elif process.poll() is not None:
            break
    stdout = process.stdout.read()
    process.wait(timeout=300)
    os.close(master)
    return process.returncode, stdout, terminal


def test_progress_bar_only_on_a_terminal_stderr(tmp_path: Path) -> None:
    status, stdout, terminal = _with_terminal_stderr(["derive", *BATCH, "-f", "jsonl"], tmp_path)
    assert status == 0
    assert b"\x1b" not in stdout and len(stdout.splitlines()) == 3
    assert b"\x1b" in terminal  # the live bar drew (and erased itself) on the terminal
    status, quiet_stdout, quiet_terminal = _with_terminal_stderr(["derive", *BATCH, "-f", "jsonl", "--quiet"], tmp_path)
    assert status == 0 and quiet_stdout == stdout
    assert quiet_terminal == b""


def test_worker_count() -> None:
    cores = len(os.sched_getaffinity(0))
    assert worker_count(0, 100) == min(cores, 100)
    assert worker_count(8, 3) == min(cores, 3)
    assert worker_count(10_000, 10_000) == cores  # never more processes than cores
    assert worker_count(2, 0) == 1


def test_parallel_batches_need_a_picklable_process() -> None:
    with pytest.raises(TypeError, match="picklable"):
        run_batch(BATCH[:2], lambda name: name, output=None, timeout=0, debug=False, jobs=2)
