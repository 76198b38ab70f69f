"""Atomic writes (issue 13, items 3 and 10): output files get the user's umask, and temporary
files belong to their process (a live process's temporary is never removed)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import ingestion as ingest
from pipeline.storage import (atomic_path, read_parquet_metadata, remove_orphan_temps, write_json_atomic,
                              write_parquet_atomic)
from test_ingest_support import small_config, write_sim_run


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


@pytest.mark.parametrize("mask, want", [(0o022, 0o644), (0o007, 0o660), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_follow_the_umask(tmp_path, umask, mask, want):
    umask(mask)
    # reference: what a plain open() gives under the same umask
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert _mode(plain) == want
    assert _mode(write_json_atomic({"a": 1}, tmp_path / "a.json")) == want
    assert _mode(write_parquet_atomic(pd.DataFrame({"a": [1]}), tmp_path / "a.parquet")) == want


def test_ingested_dataset_files_follow_the_umask(tmp_path, umask):
    umask(0o002)  # a team group that shares the dataset
    write_sim_run(tmp_path / "r.parquet", np.random.default_rng(0), run_id="r")
    ingest.run(small_config(), [tmp_path / "r.parquet"], tmp_path / "ds")
    files = [p for p in (tmp_path / "ds").rglob("*") if p.is_file() and p.name != ".lock"]
    assert len(files) == 2  # catalogue + one run file
    assert {_mode(p) for p in files} == {0o664}


def test_only_temporaries_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_tmp = tmp_path / f".x.parquet.{int(dead.stdout)}.abcd1234.tmp"
    dead_tmp.write_text("left by a killed writer")
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live_tmp = tmp_path / f".y.parquet.{live.pid}.abcd1234.tmp"
        live_tmp.write_text("being written")
        foreign = tmp_path / ".z.tmp"  # not ours: no pid in the name
        foreign.write_text("?")
        with atomic_path(tmp_path / "mine.txt") as mine:
            mine.write_text("in progress")
            assert remove_orphan_temps(tmp_path) == [dead_tmp]
            assert mine.exists() and live_tmp.exists() and foreign.exists() and not dead_tmp.exists()
        assert (tmp_path / "mine.txt").read_text() == "in progress"
    finally:
        live.kill()
        live.wait()


def test_float_split_reads_back_the_same_values(tmp_path, rng):
    """Two routes to one table: a DataFrame written plainly and the same columns as an Arrow table
    with float_split (the simulator's run files, issue 11) read back identical, metadata included."""
    cols = {"time_s": np.arange(500) / 100.0, "adhesion_level": rng.integers(0, 4, 500).astype(np.int8),
            "x_m": rng.standard_normal(500), "y_m_s": rng.standard_normal(500).astype(np.float32)}
    plain = write_parquet_atomic(pd.DataFrame(cols), tmp_path / "plain.parquet", {"run_id": "r1"})
    split = write_parquet_atomic(pa.Table.from_pydict(cols), tmp_path / "split.parquet", {"run_id": "r1"},
                                 float_split=True)
    pd.testing.assert_frame_equal(pd.read_parquet(split), pd.read_parquet(plain), check_exact=True)
    assert read_parquet_metadata(split) == read_parquet_metadata(plain) == {"run_id": "r1"}
    col = pq.ParquetFile(split).metadata.row_group(0)
    enc = {col.column(i).path_in_schema: col.column(i).encodings for i in range(col.num_columns)}
    assert "BYTE_STREAM_SPLIT" in enc["x_m"] and "BYTE_STREAM_SPLIT" in enc["y_m_s"]
    assert "BYTE_STREAM_SPLIT" not in enc["adhesion_level"]
