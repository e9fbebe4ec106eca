"""holocon.files: atomic replacement of output files, plots and cache entries."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from holocon.files import replacing


def test_the_new_file_replaces_the_old_with_the_mode_open_would_give(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old")
    umask = os.umask(0o027)
    try:
        with replacing(target) as temporary:
            assert temporary.parent == tmp_path and temporary != target
            temporary.write_text("new")
            assert target.read_text() == "old"  # readers see the old file until the rename
    finally:
        os.umask(umask)
    assert target.read_text() == "new"
    assert target.stat().st_mode & 0o777 == 0o640
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out.json"]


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
