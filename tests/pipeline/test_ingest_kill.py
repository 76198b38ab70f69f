"""A killed ingest (SIGKILL part way) leaves no partial run, and rerunning gives the uninterrupted dataset."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import iter_runs, read_catalogue
from test_ingest_support import REPO, small_config, write_logger_csv, write_map, write_sim_run

VOLATILE = ["ingest_time"]  # differs between any two runs by construction


def _snapshot(dataset_dir):
    cat = read_catalogue(dataset_dir).drop(columns=VOLATILE).sort_values("run_id").reset_index(drop=True)
    runs = {(rid, meta["version"]): (df, {k: v for k, v in meta.items() if k not in VOLATILE})
            for rid, df, meta in iter_runs(dataset_dir, latest_only=False)}
    files = sorted(str(p.relative_to(dataset_dir)) for p in dataset_dir.rglob("*") if p.is_file())
    return cat, runs, files


def test_sigkill_then_rerun_equals_uninterrupted(tmp_path):
    rng = np.random.default_rng(5)
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(4):
        write_sim_run(inputs / f"r{i}.parquet", rng, run_id=f"r{i}")
    write_logger_csv(inputs / "log_2026-12-01.csv")
    map_path = write_map(tmp_path / "map.yaml")
    cfg = small_config()

    ref = tmp_path / "ref"
    ingest.run(cfg, [inputs], ref, channel_map=load_channel_map(map_path))

    killed = tmp_path / "killed"
    env = {**os.environ, "ADHESION_INGEST_SLEEP_S": "60"}  # test hook: pause after each committed input
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "ingest", str(inputs), "--dataset", str(killed),
                             "--channel-map", str(map_path)], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (killed / "catalogue.parquet").exists():  # the first input is committed
            assert proc.poll() is None, "ingest ended before it could be killed"
            assert time.monotonic() < deadline, "ingest did not commit a first input within 60 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert len(read_catalogue(killed)) == 1  # part way: one of five inputs
    # a write cut short leaves only a hidden temporary, never a file under a final name
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    orphan = killed / f"runs/source=sim/run_id=r3/version=1/.part-0.parquet.{int(dead.stdout)}.abc123.tmp"
    orphan.parent.mkdir(parents=True)
    orphan.write_bytes(b"PAR1 half a file")

    ingest.run(cfg, [inputs], killed, channel_map=load_channel_map(map_path))
    cat_a, runs_a, files_a = _snapshot(ref)
    cat_b, runs_b, files_b = _snapshot(killed)
    assert files_a == files_b
    assert len(cat_a) == 5
    pd.testing.assert_frame_equal(cat_a, cat_b)
    assert runs_a.keys() == runs_b.keys()
    for rid in runs_a:
        pd.testing.assert_frame_equal(runs_a[rid][0], runs_b[rid][0], check_exact=True)
        assert runs_a[rid][1] == runs_b[rid][1]
