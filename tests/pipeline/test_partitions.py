"""Partition planning by run count and sample budget, and the merge that runs while partitions finish."""

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.partitions import Merger, finalize, plan_partitions, prepare_work
from pipeline.scoring import ScoreConfig
from test_score_fakes import score_fake


def _catalogue(n_samples):
    n = len(n_samples)
    return pd.DataFrame({"run_id": [f"r{i:03d}" for i in range(n)], "section": ["S01"] * n,
                         "n_samples": n_samples})


def test_plan_partitions_without_a_sample_budget_is_by_run_count():
    cat = _catalogue([6000] * 7)
    assert plan_partitions(cat, 3) == plan_partitions(cat, 3, None) == [
        ("r000", "r001", "r002"), ("r003", "r004", "r005"), ("r006",)]


def test_plan_partitions_sample_budget_groups_short_runs_and_isolates_long_ones():
    # 60 s runs at 100 Hz (6000 samples) share a partition up to 8 runs; a 10 min run (60000) is alone
    cat = _catalogue([6000, 6000, 60000, 6000, 6000, 6000, 6000, 6000, 6000, 6000, 6000, 6000, 60000])
    parts = plan_partitions(cat, 8, 48_000)
    assert [r for p in parts for r in p] == list(cat["run_id"])  # every run once, in order
    assert parts == [("r000", "r001"), ("r002",), tuple(f"r{i:03d}" for i in range(3, 11)), ("r011",), ("r012",)]
    for p in parts:  # the budget holds except for a run that alone exceeds it
        n = cat.set_index("run_id").loc[list(p), "n_samples"].sum()
        assert len(p) <= 8 and (n <= 48_000 or len(p) == 1)


def test_plan_partitions_counts_a_run_without_a_sample_count_as_one():
    cat = _catalogue([np.nan, np.nan, np.nan])
    assert plan_partitions(cat, 2, 48_000) == [("r000", "r001"), ("r002",)]
    with pytest.raises(ValueError, match="samples_per_partition"):
        ScoreConfig(samples_per_partition=0)


def _parts(tmp_path):
    """Six finished partition files of the fake fleet (one run each) and the config that wrote them."""
    res = score_fake(tmp_path / "src", "serial", n_runs=6, report=False)
    paths = sorted((tmp_path / "src" / "work").glob("part-*.parquet"))
    assert len(paths) == 6
    return paths, ScoreConfig(bin_length_m=400.0, runs_per_partition=1), res


def test_merger_fed_out_of_order_writes_what_one_merge_after_the_run_writes(tmp_path):
    paths, cfg, _ = _parts(tmp_path)
    one = finalize(tmp_path / "one", paths, cfg)
    merger = Merger(tmp_path / "two", len(paths), cfg)
    for i in (3, 1, 0, 5, 2):
        merger.add(i, paths[i])
        assert not (tmp_path / "two" / "windows.parquet").exists()  # not before close
    merger.add(4, paths[4])
    two = merger.close()
    assert two.summary == one.summary
    pd.testing.assert_frame_equal(pd.read_parquet(two.windows_path), pd.read_parquet(one.windows_path))
    pd.testing.assert_frame_equal(two.sections, one.sections)
    pd.testing.assert_frame_equal(two.timeline, one.timeline)
    assert pq.read_metadata(two.windows_path).num_rows == one.summary["windows"] == 48


def test_merger_refuses_to_close_with_partitions_missing_and_abort_leaves_nothing(tmp_path):
    paths, cfg, _ = _parts(tmp_path)
    out = tmp_path / "out"
    merger = Merger(out, len(paths), cfg)
    merger.add(0, paths[0])
    merger.add(2, paths[2])
    with pytest.raises(RuntimeError, match=r"5 of 6 partitions not merged \(next 1, waiting \[2\]\)"):
        merger.close()
    merger.abort()
    assert sorted(p.name for p in out.iterdir()) == []  # no windows.parquet, no temporary file
    with pytest.raises(ZeroDivisionError):
        with Merger(out, len(paths), cfg) as m:
            m.add(0, paths[0])
            1 / 0
    assert sorted(p.name for p in out.iterdir()) == []


def test_prepare_work_removes_the_temporaries_of_a_killed_call(tmp_path):
    out = tmp_path / "out"
    (out / "work").mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)  # a process that has exited
    orphan = out / f".windows.parquet.{dead_pid}.abc.tmp"
    orphan_part = out / "work" / f".part-00000.parquet.{dead_pid}.def.tmp"
    live = out / f".windows.parquet.{os.getpid()}.ghi.tmp"
    for p in (orphan, orphan_part, live):
        p.write_bytes(b"half a file")
    prepare_work(out, [("r000",)], "fp")
    assert not orphan.exists() and not orphan_part.exists()
    assert live.exists()  # this process's own temporary is never taken
