"""Engines: serial, process pool and Dask LocalCluster give identical scoring outputs."""

import time

import pandas as pd
import pytest

from pipeline.engines import EngineError, SerialEngine, make_engine
from test_score_fakes import score_fake


def _square(x):
    return x * x


def _fail_on_three(x):
    if x == 3:
        raise ValueError("task 3 is bad")
    return x


@pytest.mark.parametrize("name", ["local", "dask"])
def test_map_unordered_covers_every_task_once(name):
    kwargs = {"processes": False} if name == "dask" else {}
    with make_engine(name, n_workers=2, **kwargs) as engine:
        got = dict(engine.map_unordered(_square, list(range(11))))
    assert got == {i: i * i for i in range(11)}


@pytest.mark.parametrize("name", ["serial", "local"])
def test_task_error_propagates_with_its_message(name):
    engine = SerialEngine() if name == "serial" else make_engine("local", n_workers=2)
    with engine, pytest.raises(ValueError, match="task 3 is bad"):
        list(engine.map_unordered(_fail_on_three, list(range(6))))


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
