"""Atomic writes (issue 13, items 3 and 10): output files get the user's umask, and temporary
files belong to their process (a live process's temporary is never removed)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pipeline import ingestion as ingest
from pipeline.storage import atomic_path, remove_orphan_temps, write_json_atomic, write_parquet_atomic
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
