"""holocon.io.files: atomic replacement of output files, plots and cache entries."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from holocon.errors import UsageError
from holocon.io.files import OutputError, check_output, output_problem, replacing, temporaries


def test_the_new_file_replaces_the_old_with_the_mode_open_would_give(tmp_path: Path) -> None:
    target, fresh, plain = tmp_path / "out.json", tmp_path / "fresh.json", tmp_path / "plain.json"
    target.write_text("old")
    target.chmod(0o604)
    umask = os.umask(0o027)
    try:
        with replacing(target) as temporary:
            assert temporary.parent == tmp_path and temporary != target
            temporary.write_text("new")
            assert target.read_text() == "old"  # readers see the old file until the rename
        with replacing(fresh) as temporary:
            temporary.write_text("new")
        with open(plain, "w"):
            pass
    finally:
        os.umask(umask)
    assert target.read_text() == "new"
    assert target.stat().st_mode & 0o777 == 0o604  # an existing file keeps its mode, as open() keeps it
    assert fresh.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == 0o640
    assert sorted(path.name for path in tmp_path.iterdir()) == ["fresh.json", "out.json", "plain.json"]


def test_the_temporary_keeps_the_suffix_for_writers_that_choose_the_format_by_it(tmp_path: Path) -> None:
    with replacing(tmp_path / "movie.mp4") as temporary:
        assert temporary.name.startswith(".movie.mp4.") and temporary.name.endswith(".tmp.mp4")
        assert temporaries(tmp_path) == [temporary]
        temporary.write_bytes(b"x")
    with replacing(tmp_path / "entry.entry", private=True) as temporary:
        assert temporary.suffix == ".tmp"  # the cache's clear removes .*.tmp; its entries end in .entry
        temporary.write_bytes(b"x")
    assert temporaries(tmp_path) == []


def test_a_symbolic_link_is_kept_and_the_file_it_names_replaced(tmp_path: Path) -> None:
    real = tmp_path / "real" / "out.txt"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with replacing(link) as temporary:
        assert temporary.parent == real.parent
        temporary.write_text("new")
    assert link.is_symlink() and real.read_text() == "new"


def test_a_device_is_written_in_place_not_replaced(tmp_path: Path) -> None:
    with replacing(Path("/dev/null")) as target:
        assert target == Path("/dev/null")
        target.write_text("discarded")
    assert Path("/dev/null").is_char_device()
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert output_problem(fifo) is None


def test_a_failed_write_names_the_file_and_a_private_one_stays_an_oserror(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"cannot write '.*missing/out.txt': No such file or directory"), \
            replacing(tmp_path / "missing" / "out.txt"):
        pass
    with pytest.raises(FileNotFoundError), replacing(tmp_path / "missing" / "entry", private=True):
        pass
    (tmp_path / "folder").mkdir()
    with pytest.raises(OutputError, match="Is a directory"), replacing(tmp_path / "folder") as temporary:
        temporary.write_text("x")
    assert temporaries(tmp_path) == []


def test_an_unrelated_oserror_inside_the_block_is_not_called_a_write_failure(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError), replacing(tmp_path / "out.txt"):
        (tmp_path / "no-such-input").read_text()
    assert list(tmp_path.iterdir()) == []


def test_interrupts_remove_the_temporary(tmp_path: Path) -> None:
    for interrupt in (KeyboardInterrupt, SystemExit):
        with pytest.raises(interrupt), replacing(tmp_path / "out.gif") as temporary:
            temporary.write_bytes(b"GIF89a")
            raise interrupt()
    assert list(tmp_path.iterdir()) == []


def test_output_problems_name_what_is_wrong_without_option_names(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    assert output_problem(tmp_path / "new.txt") is None
    assert output_problem(tmp_path / "file") is None  # an existing writable file is replaced
    cases = {
        tmp_path / "missing" / "out.txt": f"the folder '{tmp_path / 'missing'}' does not exist",
        tmp_path / "dir": f"'{tmp_path / 'dir'}' is a folder, not a file",
        tmp_path / "file" / "out.txt": f"'{tmp_path / 'file'}' is a file, not a folder",
        tmp_path / "file" / "a" / "b" / "out.txt": f"'{tmp_path / 'file'}' is a file, not a folder",
        Path("/proc/holocon-out.txt"): "the folder '/proc' is not writable",
    }
    for path, message in cases.items():
        problem = output_problem(path)
        assert problem is not None and problem[0].startswith(message) and "--" not in problem[0], (path, problem)
        with pytest.raises(UsageError):
            check_output(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "file"]  # the folder probe leaves nothing


def test_a_private_file_stays_readable_by_its_owner_only(tmp_path: Path) -> None:
    target = tmp_path / "entry"
    with replacing(target, private=True, prefix=".abc.") as temporary:
        assert temporary.name.startswith(".abc.")
        temporary.write_bytes(b"payload")
    assert target.read_bytes() == b"payload"
    assert target.stat().st_mode & 0o777 == 0o600


def test_a_failure_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), replacing(target) as temporary:
        temporary.write_text("half")
        raise RuntimeError("failed while writing")
    assert target.read_text() == "old"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out.txt"]
