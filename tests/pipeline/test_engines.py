"""Engines: serial, process pool and Dask LocalCluster give identical scoring outputs."""

import contextlib
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline.engines import MAX_CHUNK, EngineError, SerialEngine, guided_chunks, make_engine
from test_score_fakes import score_fake

REPO = Path(__file__).resolve().parents[2]


def _square(x):
    return x * x


def _fail_on_three(x):
    if x == 3:
        raise ValueError("task 3 is bad")
    return x


@pytest.mark.parametrize("name", ["local", "dask"])
@pytest.mark.parametrize("n", [11, 53])  # Dask: 7 and 15 chunks (guided_chunks)
def test_map_unordered_covers_every_task_once(name, n):
    kwargs = {"processes": False} if name == "dask" else {}
    with make_engine(name, n_workers=2, **kwargs) as engine:
        got = list(engine.map_unordered(_square, list(range(n))))
    assert sorted(i for i, _ in got) == list(range(n)) and dict(got) == {i: i * i for i in range(n)}


@pytest.mark.parametrize("name", ["serial", "local", "dask"])
def test_task_error_propagates_with_its_message(name):
    engine = (SerialEngine() if name == "serial" else
              make_engine(name, n_workers=2, **({"processes": False} if name == "dask" else {})))
    with engine, pytest.raises(ValueError, match="task 3 is bad"):
        list(engine.map_unordered(_fail_on_three, list(range(6))))


@pytest.mark.parametrize("n, slots", [(0, 2), (1, 2), (3, 2), (4, 2), (53, 2), (212, 2), (1000, 7), (10, 1)])
def test_guided_chunks_cover_every_task_once_in_order_and_shrink_to_single_tasks(n, slots):
    chunks = guided_chunks(n, slots)
    assert [i for c in chunks for i in c] == list(range(n))
    sizes = [len(c) for c in chunks]
    assert all(1 <= s <= MAX_CHUNK for s in sizes) and sizes == sorted(sizes, reverse=True)
    done = 0
    for c in chunks:  # each chunk: 1 / (2 slots) of what was left (at least one task, at most MAX_CHUNK)
        assert len(c) == max(1, min(MAX_CHUNK, (n - done) // (2 * slots)))
        done += len(c)
    if n:
        assert sizes[-1] == 1 and sizes.count(1) < 4 * slots  # single tasks once fewer than 4 a slot are left
        # ~2 slots ln(n) after the capped ones: 15 for 53 tasks on 2 workers, not 53
        assert len(chunks) < n / MAX_CHUNK + 2 * slots * (2 + math.log(n))
    assert [len(c) for c in guided_chunks(53, 2)] == [13, 10, 7, 5, 4, 3, 2, 2, 1, 1, 1, 1, 1, 1, 1]
    assert [len(c) for c in guided_chunks(100, 1, max_size=30)][:3] == [30, 30, 20]


def test_local_engine_and_dask_localcluster_give_identical_outputs(tmp_path):
    serial = score_fake(tmp_path / "serial", "serial", n_runs=6, report=False)
    local = score_fake(tmp_path / "local", "local", n_runs=6, report=False)
    dask = score_fake(tmp_path / "dask", "dask", n_runs=6, report=False)
    ref_w = pd.read_parquet(serial.windows_path)
    ref_s = pd.read_parquet(serial.sections_path)
    ref_t = pd.read_parquet(serial.sections_path.parent / "timeline.parquet")
    assert len(ref_t) and ref_s["as_of"].notna().all()  # the fake fleet's runs are dated
    assert len(ref_w) == 48 and len(ref_s) > 0
    for res in (local, dask):
        pd.testing.assert_frame_equal(pd.read_parquet(res.windows_path), ref_w, check_exact=True)
        pd.testing.assert_frame_equal(pd.read_parquet(res.sections_path), ref_s, check_exact=True)
        pd.testing.assert_frame_equal(pd.read_parquet(res.sections_path.parent / "timeline.parquet"), ref_t,
                                      check_exact=True)
    assert local.summary["engine"] == "local" and dask.summary["engine"] == "dask"


def test_unreachable_scheduler_is_a_clear_error_within_the_timeout():
    t0 = time.perf_counter()
    with pytest.raises(EngineError, match=r"scheduler 'tcp://127\.0\.0\.1:9' unreachable within 1 s"):
        make_engine("dask", scheduler="tcp://127.0.0.1:9", timeout_s=1.0)
    assert time.perf_counter() - t0 < 10.0


def test_bad_engine_arguments():
    with pytest.raises(ValueError, match="unknown engine 'spark'"):
        make_engine("spark")
    with pytest.raises(ValueError, match="--scheduler only applies to --engine dask"):
        make_engine("local", scheduler="tcp://127.0.0.1:8786")


def test_dask_engine_connects_to_a_running_scheduler_address():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tcp",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        with make_engine("dask", scheduler=cluster.scheduler_address, timeout_s=5.0) as engine:
            assert engine.n_workers == 1
            assert dict(engine.map_unordered(_square, [2, 3])) == {0: 4, 1: 9}


# ----------------------------------------------------------------------------- Dask failures (issue 13, item 9)
@contextlib.contextmanager
def _listener(reply: bytes | None):
    """A TCP listener on 127.0.0.1 that is not Dask: it sends ``reply`` (or nothing) and keeps the connection."""
    srv = socket.create_server(("127.0.0.1", 0))
    conns, stop = [], threading.Event()

    def serve():
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except (socket.timeout, OSError):
                continue
            conns.append(conn)
            if reply is not None:
                conn.sendall(reply)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join()
        for c in conns:
            c.close()
        srv.close()


@pytest.mark.parametrize("reply, message", [
    (None, "sent no Dask handshake in time"),  # an HTTP server waiting for a request, say
    (b"HTTP/1.1 400 Bad Request\r\n\r\n" * 4, "not a Dask handshake"),  # junk: distributed read a 5 EB frame length
    (b"\x00" * 8, "not a Dask handshake"),
])
def test_a_non_dask_listener_is_a_one_line_error_within_the_timeout(reply, message):
    with _listener(reply) as address:
        t0 = time.monotonic()
        with pytest.raises(EngineError, match=message):
            make_engine("dask", scheduler=address, timeout_s=1.0)
        assert time.monotonic() - t0 < 10.0  # it hung past 120 s with a 10 s timeout


@pytest.mark.parametrize("address, message", [
    ("foo://127.0.0.1:8786", "unknown scheme 'foo'"),
    ("tcp://127.0.0.1:port", "port is not a number"),
    ("tcp://127.0.0.1", r"expected tcp://HOST:PORT"),
])
def test_bad_scheduler_addresses(address, message):
    with pytest.raises(EngineError, match=message):
        make_engine("dask", scheduler=address, timeout_s=1.0)


def test_a_scheduler_without_workers_is_a_clear_error():
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=None) as c:
        with pytest.raises(EngineError, match=r"no worker joined within 1 s"):
            make_engine("dask", scheduler=c.scheduler_address, timeout_s=1.0)


@pytest.mark.parametrize("address", ["foo://127.0.0.1:8786", "silent", "tcp://127.0.0.1:9"])
def test_no_traceback_on_exit_after_a_dask_error(address):
    code = ("import sys\nfrom pipeline.engines import make_engine\n"
            "try:\n    make_engine('dask', scheduler=sys.argv[1], timeout_s=1.0)\n"
            "except OSError as exc:\n    print(exc, file=sys.stderr)\n    sys.exit(1)\n")
    with _listener(None) as silent:
        proc = subprocess.run([sys.executable, "-c", code, silent if address == "silent" else address],
                              cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


def test_dask_engine_shuts_down_in_the_background_after_release():
    engine = make_engine("dask", n_workers=1, processes=False)
    assert dict(engine.map_unordered(_square, [3])) == {0: 9}
    engine.release()  # the stage merges its partitions meanwhile
    engine.close()
    assert engine._client.status == "closed" and engine._cluster.status.name == "closed"
    engine.close()  # closing again is harmless


def test_two_local_clusters_at_once_bind_free_loopback_ports():
    # two scoring calls at once each start a LocalCluster: neither may take the fixed dashboard port 8787
    # (the second warned "Port 8787 is already in use") nor listen beyond the loopback interface
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the port warning would fail here
        with make_engine("dask", n_workers=1, processes=False) as a, \
                make_engine("dask", n_workers=1, processes=False) as b:
            assert dict(a.map_unordered(_square, [2])) == dict(b.map_unordered(_square, [2])) == {0: 4}
            for engine in (a, b):
                http = engine._cluster.scheduler.http_server
                assert http.address == "127.0.0.1" and http.port != 8787
