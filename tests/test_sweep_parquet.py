"""A Parquet sweep output assembled from its part files on disk (rows are not kept in memory for it): the same bytes
as writing all the rows at once, whatever the batches, the row groups and a resume from the finished file."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import SYSTEMS_DIR

from holocon.analysis.sweep import (
    Outputs,
    Settings,
    arrow_table,
    assemble_parquet,
    execute,
    fingerprint,
    make_plan,
    parts_directory,
    write_part,
)
from holocon.errors import HoloconError
from holocon.io.load import load_system

SHORT = Settings(t_end=0.5, samples=3)


@pytest.fixture(scope="module")
def swept():
    """The pendulum over 12 runs (one fails its initial state), its plan and its rows in memory."""
    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    plan = make_plan(system, mu="0,0.2", initial={"x": "0.1,0.3,0.5,2,0.7,0.9"}, settings=SHORT)
    return system, plan, execute(system, plan)


@pytest.mark.parametrize("group_rows", [1, 5, 12, 100])
def test_assembled_parts_are_the_bytes_of_one_write(swept, tmp_path: Path, group_rows: int) -> None:
    system, plan, result = swept
    key = fingerprint(system, plan)
    target = tmp_path / "rows.parquet"
    for batch in result.rows:  # execute's batches (512 runs: one), cut at uneven places
        for start, stop in ((0, 5), (5, 7), (7, 12)):
            write_part(target, result.columns, type(batch)(start, {c: v[start:stop] for c, v in batch.columns.items()}), key)
    assemble_parquet(target, result.columns, key, 12, group_rows)
    expected = tmp_path / "expected.parquet"
    pq.write_table(arrow_table(result.columns, result.rows, key), expected, row_group_size=group_rows)
    assert target.read_bytes() == expected.read_bytes()
    assert pq.ParquetFile(target).metadata.num_row_groups == -(-12 // group_rows)
    with pytest.raises(HoloconError, match="hold 12 runs, not 13"):
        assemble_parquet(target, result.columns, key, 13, group_rows)


def test_a_parquet_sweep_keeps_no_rows_and_resumes_from_its_finished_file(swept, tmp_path: Path) -> None:
    system, plan, result = swept
    target = tmp_path / "rows.parquet"
    written = execute(system, plan, outputs=Outputs(target, "parquet"), batch_size=5, keep=False)
    assert written.rows == () and written.failures == 2 and not parts_directory(target).exists()
    expected = tmp_path / "expected.parquet"
    pq.write_table(arrow_table(result.columns, result.rows, fingerprint(system, plan)), expected, row_group_size=65536)
    assert target.read_bytes() == expected.read_bytes()
    again = execute(system, plan, outputs=Outputs(target, "parquet", resume=True), keep=False)
    assert again.computed == 0 and target.read_bytes() == expected.read_bytes() and not parts_directory(target).exists()
