"""Issue 22, class 4: every output option refuses a path it cannot write before any work, and signals leave no temporary.

The table runs every command's every output option against paths that cannot be written; the signal tests run
real `python -m holocon` processes and interrupt them while their temporary file exists.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner
from holocon.cli import main

from holocon.io.files import temporaries

# (command line before the option, the option, the output's suffix): every output option of every command.
OUTPUT_OPTIONS = [
    (["derive", "pendulum"], "--output", ".txt"),
    (["solve", "pendulum"], "--output", ".txt"),
    (["solve", "pendulum"], "--plot", ".png"),
    (["solve", "pendulum"], "--animate", ".gif"),
    (["export", "pendulum", "--lang", "c"], "--output", ".c"),
    (["linearize", "pendulum"], "--output", ".txt"),
    (["linearize", "shaken-pendulum", "--floquet", "--sweep-param", "nu=20:150:3"], "--plot", ".png"),
    (["report", "pendulum"], "--output", ".pdf"),
    (["sweep", "pendulum", "--mu", "0,1"], "--output", ".csv"),
    (["sweep", "pendulum", "--mu", "0,1"], "--trajectories", ".parquet"),
    (["sweep", "pendulum", "--mu", "0,1"], "--plot", ".png"),
]
OPTION_IDS = [f"{line[0]}{option}" for line, option, _ in OUTPUT_OPTIONS]
SHORT = {"--output": "-o"}  # the short spelling is refused under the long name all the same


def _immutable(path: Path) -> bool:
    """Make `path` immutable (chattr +i), which stops even root from writing; False where that is not possible."""
    chattr = shutil.which("chattr")
    return chattr is not None and subprocess.run([chattr, "+i", str(path)], capture_output=True, check=False).returncode == 0


def _mutable(path: Path) -> None:
    subprocess.run(["chattr", "-i", str(path)], capture_output=True, check=False)


@pytest.fixture
def locked() -> Iterator[list[Path]]:
    """Paths made immutable by a case, made mutable again afterwards (so that tmp_path can be removed)."""
    paths: list[Path] = []
    yield paths
    for path in paths:
        _mutable(path)


def _unwritable_folder(folder: Path, locked: list[Path]) -> Path:
    """A folder where creating a file really fails, also as root (where chmod does not stop writes)."""
    target = folder / "locked"
    target.mkdir()
    if os.geteuid() != 0:
        target.chmod(0o500)
        locked.append(target)  # chmod back not needed: tmp_path removal handles 0o500 folders owned by us
        return target
    if _immutable(target):
        locked.append(target)
        return target
    return Path("/proc")  # procfs takes no new files, whoever asks


def _unwritable_file(folder: Path, suffix: str, locked: list[Path]) -> Path:
    """An existing file that a plain open() for writing refuses, also as root."""
    target = folder / f"readonly{suffix}"
    target.write_text("keep me")
    if os.geteuid() != 0:
        target.chmod(0o444)
        return target
    if _immutable(target):
        locked.append(target)
        return target
    return Path("/proc/version")


# name -> (make the hostile path in a folder, what the message says about it)
CASES: dict[str, Callable[[Path, str, list[Path]], tuple[Path, str]]] = {
    "missing folder": lambda d, s, _: (d / "missing" / f"out{s}", f"the folder '{d / 'missing'}' does not exist"),
    "path is a folder": lambda d, s, _: ((d / f"out{s}").mkdir() or d / f"out{s}", "is a folder, not a file"),
    "folder is a file": lambda d, s, _: ((d / "plain").write_text("x") and d / "plain" / f"out{s}", f"'{d / 'plain'}' is a file, not a folder"),
    "deeper under a file": lambda d, s, _: ((d / "plain").write_text("x") and d / "plain" / "sub" / f"out{s}", f"'{d / 'plain'}' is a file, not a folder"),
    "unwritable folder": lambda d, s, locked: (_unwritable_folder(d, locked) / f"out{s}", "is not writable"),
    "unwritable existing file": lambda d, s, locked: (_unwritable_file(d, s, locked), "not writable"),
}


def _listing(folder: Path) -> list[str]:
    return sorted(str(path.relative_to(folder)) for path in folder.rglob("*"))


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize(("line", "option", "suffix"), OUTPUT_OPTIONS, ids=OPTION_IDS)
def test_an_unwritable_output_is_refused_before_any_work(
    tmp_path: Path, locked: list[Path], monkeypatch: pytest.MonkeyPatch, line: list[str], option: str, suffix: str, case: str,
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    cache = tmp_path / "cache"
    monkeypatch.setenv("HOLOCON_CACHE_DIR", str(cache))  # empty afterwards: nothing was derived or solved
    monkeypatch.chdir(work)
    path, said = CASES[case](work, suffix, locked)
    before = _listing(tmp_path)
    spelled = SHORT.get(option, option) if case == "missing folder" else option
    started = time.monotonic()
    result = CliRunner().invoke(main, [*line, spelled, str(path)])
    elapsed = time.monotonic() - started
    assert result.exit_code == 2, result.output
    assert f"error: {option} {path}: " in result.output and said in result.output, result.output
    assert "Traceback" not in result.output and "internal error" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert _listing(tmp_path) == before  # no output, no probe, no temporary, no cache entry
    assert not cache.exists() or not any(cache.iterdir())
    assert elapsed < 20, f"refused only after {elapsed:.1f} s: the check must come before the work"


@pytest.mark.slow
def test_the_refusal_comes_before_the_work_in_a_real_process(tmp_path: Path) -> None:
    """`derive` of a system whose derivation alone takes seconds refuses a missing folder in start-up time."""
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-m", "holocon", "derive", "double-pendulum", "--no-cache", "-o", "missing/out.txt"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False,
    )
    assert result.returncode == 2
    assert result.stderr == "error: --output missing/out.txt: the folder 'missing' does not exist\n  hint: create it first, or choose another folder\n"
    assert result.stdout == "" and list(tmp_path.iterdir()) == []
    assert time.monotonic() - started < 30


def test_a_file_name_with_escape_codes_is_shown_harmless(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["solve", "pendulum", "-o", str(tmp_path / "no\x1b]52;c;x\x07" / "out.txt")])
    assert result.exit_code == 2
    assert "\x1b" not in result.output and "\x07" not in result.output and "\\x1b" in result.output


def test_a_tex_report_refuses_when_its_plot_beside_it_cannot_be_written(tmp_path: Path) -> None:
    (tmp_path / "r-solve.png").mkdir()
    result = CliRunner().invoke(main, ["report", "pendulum", "-o", str(tmp_path / "r.tex")])
    assert result.exit_code == 2, result.output
    assert f"--output {tmp_path / 'r-solve.png'}: " in result.output and "is a folder, not a file" in result.output
    assert _listing(tmp_path) == ["r-solve.png"]


def test_the_default_report_name_is_checked_too(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pendulum-cartesian.pdf").mkdir()  # where `holocon report pendulum` writes by default
    result = CliRunner().invoke(main, ["report", "pendulum"])
    assert result.exit_code == 2, result.output
    assert "pendulum-cartesian.pdf' is a folder, not a file" in result.output and "Traceback" not in result.output


@pytest.mark.slow
def test_several_files_check_each_derived_plot_name(tmp_path: Path) -> None:
    (tmp_path / "out-disk-on-incline.png").mkdir()
    result = CliRunner().invoke(main, ["solve", "disk", "--plot", str(tmp_path / "out.png")])
    assert result.exit_code == 0  # one file: out.png itself
    result = CliRunner().invoke(main, ["solve", "pendulum", "disk", "--plot", str(tmp_path / "out.png")])
    assert result.exit_code == 2, result.output
    assert "--plot" in result.output and "out-disk-on-incline.png' is a folder, not a file" in result.output


def test_written_outputs_get_the_mode_a_plain_open_gives(tmp_path: Path) -> None:
    umask = os.umask(0o027)
    try:
        fresh, kept = tmp_path / "fresh.txt", tmp_path / "kept.txt"
        kept.write_text("old")
        kept.chmod(0o600)
        for target in (fresh, kept):
            result = CliRunner().invoke(main, ["solve", "pendulum", "--samples", "3", "-o", str(target)])
            assert result.exit_code == 0, result.output
        probe = tmp_path / "plain.txt"
        with open(probe, "w"):
            pass
    finally:
        os.umask(umask)
    assert fresh.stat().st_mode & 0o777 == probe.stat().st_mode & 0o777 == 0o640
    assert kept.stat().st_mode & 0o777 == 0o600 and "t" in kept.read_text()  # replaced, mode kept as open() keeps it


def test_writing_to_dev_null_leaves_the_device(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["solve", "pendulum", "--samples", "3", "-o", "/dev/null"])
    assert result.exit_code == 0, result.output
    assert Path("/dev/null").is_char_device()


# ------------------------------------------------------------------------------------------- signals


def _interrupt_while_writing(
    folder: Path, arguments: list[str], signum: int, temporaries_seen: int = 1, settle: float = 0.3,
) -> subprocess.CompletedProcess:
    """Start `python -m holocon ARGUMENTS` in folder, send `signum` `settle` s after its temporaries exist, and wait for it."""
    environment = {**os.environ, "HOLOCON_CACHE_DIR": str(folder.parent / "cache")}
    # `python -m holocon`, with the SIGINT handling a shell's foreground job gets: a test run started in the
    # background of a non-interactive shell inherits SIGINT ignored, which Python (rightly) keeps
    foreground = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler);"
        " sys.argv[0] = 'holocon'; runpy.run_module('holocon', run_name='__main__', alter_sys=True)"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", foreground, *arguments], cwd=folder, env=environment,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 240
        while len(temporaries(folder)) < temporaries_seen:
            assert process.poll() is None, f"finished before it was interrupted: {process.stderr.read()}"
            assert time.monotonic() < deadline, "no temporary file appeared"
            time.sleep(0.02)
        time.sleep(settle)  # well inside the write
        process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    work = tmp_path / "work"
    work.mkdir()
    return work


@pytest.mark.slow
@pytest.mark.parametrize("settle", [0.0, 0.3], ids=["before the first frame", "inside the frames"])
def test_sigterm_during_animate_removes_the_temporary(folder: Path, settle: float) -> None:
    result = _interrupt_while_writing(folder, ["solve", "pendulum", "--animate", "out.gif", "-q"], signal.SIGTERM, settle=settle)
    assert result.returncode == 128 + signal.SIGTERM
    assert "interrupted by SIGTERM" in result.stderr and "Traceback" not in result.stderr
    assert list(folder.iterdir()) == []


@pytest.mark.slow
def test_sigint_during_a_sweep_removes_its_temporaries(folder: Path) -> None:
    arguments = ["sweep", "pendulum", "--mu", "0:1:3000", "--batch-size", "50", "-o", "rows.csv", "--trajectories", "t.parquet", "-q"]
    # signalled as soon as both temporaries (the CSV's and the Parquet file's) exist: inside the write
    result = _interrupt_while_writing(folder, arguments, signal.SIGINT, temporaries_seen=2, settle=0.0)
    # 130, or death by SIGINT, which CPython chooses when a KeyboardInterrupt once went unhandled in exec'd code;
    # a shell shows both as $? = 130
    assert result.returncode in (128 + signal.SIGINT, -signal.SIGINT), result.stderr
    assert "interrupted" in result.stderr and "Traceback" not in result.stderr
    assert list(folder.iterdir()) == []


@pytest.mark.slow
def test_sigterm_stops_worker_processes_and_their_temporaries(folder: Path) -> None:
    """With -j 2 each worker writes its own animation; SIGTERM to the parent alone still leaves nothing."""
    arguments = ["solve", "pendulum", "disk", "--animate", "out.gif", "-q", "-j", "2"]
    result = _interrupt_while_writing(folder, arguments, signal.SIGTERM, temporaries_seen=2)
    assert result.returncode == 128 + signal.SIGTERM
    assert "Traceback" not in result.stderr, result.stderr
    assert list(folder.iterdir()) == []
