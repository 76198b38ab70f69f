"""A scoring run killed with SIGKILL and restarted with the same arguments ends identical."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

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


def _children(pid: int) -> list[int]:
    """Direct child pids of ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; it only waits to be reaped


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; the death signal is Linux prctl")
def test_workers_die_with_a_sigkilled_scoring_parent(tmp_path):
    # issue 13 item 7: killing the scorer (not its process group) left its pool workers running forever
    out = tmp_path / "killed"
    proc = _start(out, delay_s=0.4)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while not list((out / "work").glob("part-*.parquet")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no partition written within 60 s"
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert len(workers) >= 2  # the pool of score_fake's two workers
        proc.send_signal(signal.SIGKILL)  # the parent only
        proc.wait(timeout=30)
        gone_by = time.monotonic() + 5.0
        while any(_alive(w) for w in workers) and time.monotonic() < gone_by:
            time.sleep(0.05)
        assert [w for w in workers if _alive(w)] == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # clean up whatever survived a failing run
            try:
                os.kill(w, signal.SIGKILL)
            except ProcessLookupError:
                pass
