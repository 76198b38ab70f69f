"""A scoring run killed with SIGKILL and restarted with the same arguments ends identical."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from test_score_fakes import score_fake

DRIVER = Path(__file__).with_name("test_score_fakes.py")
REPO = Path(__file__).resolve().parents[2]


def _start(out: Path, delay_s: float) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, str(DRIVER), str(out), "local", str(delay_s), "8"], env=env,
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def test_sigkill_then_restart_matches_uninterrupted(tmp_path):
    out = tmp_path / "killed"
    work = out / "work"
    proc = _start(out, delay_s=0.4)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(work.glob("part-*.parquet"))) < 2:
        time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: driver and its pool workers
    proc.wait(timeout=30)
    done_before = len(list(work.glob("part-*.parquet")))
    assert 2 <= done_before < 8, "kill landed outside the scoring loop; the test proves nothing"
    assert not (out / "windows.parquet").exists()
    # No half-written partition file under a final name: every one reads.
    for p in work.glob("part-*.parquet"):
        pd.read_parquet(p)

    proc = _start(out, delay_s=0.0)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr.decode()[-2000:]

    clean = score_fake(tmp_path / "clean", "serial", n_runs=8, report=False)
    for name in ("windows.parquet", "sections.parquet", "timeline.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(out / name), pd.read_parquet(clean.windows_path.parent / name),
                                      check_exact=True)
