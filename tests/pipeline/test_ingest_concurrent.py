"""Concurrent ingests into one dataset (issue 13, item 3): nothing lost, nothing orphaned.

Before the dataset lock, two ingests of 10 + 10 files ended with 10 or 11 catalogue rows,
orphaned run files and FileNotFoundError rejects that stayed after a rerun.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from pipeline import dataset_check as dataset_cli
from pipeline import ingestion as ingest
from pipeline.dataset import read_catalogue, read_rejects
from pipeline.locks import EXIT_LOCKED, FileLock
from pipeline.storage import file_sha256
from test_ingest_support import REPO, small_config, write_sim_run


def _inputs(folder, n, seed):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        write_sim_run(folder / f"{folder.name}{i:02d}.parquet", rng, run_id=f"{folder.name}{i:02d}")
    return sorted(folder.glob("*.parquet"))


def _ingest_proc(inputs, dataset, sleep_s=0.0, extra=()):
    env = {**os.environ, "ADHESION_INGEST_SLEEP_S": str(sleep_s)}
    return subprocess.Popen([sys.executable, "-m", "pipeline", "ingest", *map(str, inputs), "--dataset", str(dataset),
                             *extra], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _assert_nothing_lost(dataset, files):
    cat = read_catalogue(dataset)
    rep = dataset_cli.check(dataset)
    assert rep.ok, rep.lines()
    assert not cat.duplicated(["run_id", "version"]).any() and cat["content_sha256"].is_unique
    rejected = {r["content_sha256"] for r in read_rejects(dataset)}
    for f in files:  # every input is ingested or rejected with a reason
        assert file_sha256(f) in set(cat["content_sha256"]) | rejected, f
    leftovers = [p for p in dataset.rglob(".*.tmp")]
    assert leftovers == []


def test_two_concurrent_ingests_lose_nothing(tmp_path):
    a = _inputs(tmp_path / "a", 10, 1)
    b = _inputs(tmp_path / "b", 10, 2)
    ds = tmp_path / "ds"
    procs = [_ingest_proc(a, ds), _ingest_proc(b, ds)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert len(read_catalogue(ds)) == 20 and read_rejects(ds) == []
    assert (ds / ".lock").read_bytes() == b""  # idle: no pid or time left in the dataset
    _assert_nothing_lost(ds, a + b)


def test_a_second_ingest_waits_then_exits_75(tmp_path):
    files = _inputs(tmp_path / "a", 1, 3)
    ds = tmp_path / "ds"
    ds.mkdir()
    with FileLock(ds / ".lock"):
        proc = _ingest_proc(files, ds, extra=("--lock-timeout-s", "0.5"))
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_LOCKED, (out, err)
    assert "another process holds the lock" in err and f"pid {os.getpid()}" in err
    assert "Traceback" not in err
    assert ingest.run(small_config(), files, ds).ingested == ["a00"]  # the lock is free again


def test_concurrent_ingests_with_random_sigkills_then_rerun(tmp_path):
    rng = np.random.default_rng(13)  # which process dies, and when
    groups = [_inputs(tmp_path / name, 4, seed) for seed, name in enumerate("pqrs")]
    files = [f for g in groups for f in g]
    ds = tmp_path / "ds"
    # each process takes two groups, so inputs overlap between processes
    procs = [_ingest_proc(groups[i] + groups[(i + 1) % 4], ds, sleep_s=0.3) for i in range(4)]
    kill_at = time.monotonic() + rng.uniform(2.0, 8.0, size=len(procs))
    doomed = rng.random(len(procs)) < 0.75
    try:
        while any(p.poll() is None for p in procs):
            for p, t, d in zip(procs, kill_at, doomed):
                if d and p.poll() is None and time.monotonic() > t:
                    p.send_signal(signal.SIGKILL)
            time.sleep(0.05)
            assert time.monotonic() < kill_at.max() + 300, "ingests did not finish"
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
    codes = [p.returncode for p in procs]
    assert all(c in (0, -signal.SIGKILL) for c in codes), codes
    assert -signal.SIGKILL in codes  # the seed kills at least one
    # whatever was committed is consistent already; the rerun finishes the rest
    assert dataset_cli.check(ds).ok, dataset_cli.check(ds).lines()
    rerun = ingest.run(small_config(), files, ds)
    assert not rerun.rejected
    assert len(read_catalogue(ds)) == len(files)
    _assert_nothing_lost(ds, files)
