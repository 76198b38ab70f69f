"""Ingest stage: simulator runs, logger tables, idempotence, versions, gaps, two routes to one answer."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import scipy.io

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import open_runs, read_catalogue, read_rejects, read_run
from test_ingest_support import logger_frame, small_config, write_logger_csv, write_map, write_sim_run

DATE_NAME = "log_2026-12-01.csv"


def test_sim_run_keeps_every_column_and_value(tmp_path, rng):
    src = tmp_path / "in" / "r001.parquet"
    df_in = write_sim_run(src, rng, run_id="001")
    summary = ingest.run(small_config(), [tmp_path / "in"], tmp_path / "ds")
    assert summary.ingested == ["001"] and not summary.rejected
    df, meta = read_run(tmp_path / "ds", "001")
    # every input column, bit for bit, plus run_id
    pd.testing.assert_frame_equal(df.drop(columns="run_id"), df_in, check_exact=True)
    assert (df["run_id"] == "001").all()
    assert meta["section"] == "S01" and meta["scenario"] == "step_dry_to_very_low"
    assert (tmp_path / "ds/runs/source=sim/run_id=001/version=1/part-0.parquet").exists()
    cat = read_catalogue(tmp_path / "ds")
    row = cat.iloc[0]
    assert row["source"] == "sim" and row["vehicle"] == "mk3" and row["n_samples"] == 300
    assert row["duration_s"] == pytest.approx(3.0, abs=1e-9)
    assert row["speed_m_s"] == pytest.approx(44.4)
    assert list(row["channels"]) == list(df_in.columns)
    # explicit string partitioning: "001" stays "001", not the integer 1 (pyarrow infers integer partition keys)
    table = open_runs(tmp_path / "ds", "sim").to_table()
    assert set(table.column("run_id").to_pylist()) == {"001"}


def test_ingest_is_idempotent_and_a_changed_file_is_a_new_version(tmp_path, rng):
    src = tmp_path / "r001.parquet"
    write_sim_run(src, rng, run_id="r001")
    cfg = small_config()
    ingest.run(cfg, [src], tmp_path / "ds")
    cat1 = read_catalogue(tmp_path / "ds")
    again = ingest.run(cfg, [src], tmp_path / "ds")
    assert again.ingested == [] and again.duplicates == [str(src)]
    pd.testing.assert_frame_equal(read_catalogue(tmp_path / "ds"), cat1)
    # same name, new content -> version 2; version 1 kept
    df2 = write_sim_run(src, np.random.default_rng(7), run_id="r001")
    s3 = ingest.run(cfg, [src], tmp_path / "ds")
    assert s3.ingested == ["r001"]  # same run, version 2: the version is a column and a path level
    cat = read_catalogue(tmp_path / "ds").set_index("version")
    assert (cat["run_id"] == "r001").all() and sorted(cat.index) == [1, 2]
    assert not cat.loc[1, "is_latest"] and cat.loc[2, "is_latest"]
    assert cat.loc[2, "path"] == "runs/source=sim/run_id=r001/version=2/part-0.parquet"
    old, _ = read_run(tmp_path / "ds", "r001", version=1)
    new, meta = read_run(tmp_path / "ds", "r001")  # the latest by default
    assert meta["base_run_id"] == "r001" and meta["version"] == 2
    np.testing.assert_array_equal(new["bogie1_lateral_acc_m_s2"], df2["bogie1_lateral_acc_m_s2"])
    assert not np.array_equal(old["bogie1_lateral_acc_m_s2"], new["bogie1_lateral_acc_m_s2"])


def test_csv_logger_units_antialias_distance_and_labels(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    write_logger_csv(tmp_path / DATE_NAME, rate_Hz=500.0, duration_s=4.0, speed_kmh=72.0)
    s = ingest.run(small_config(), [tmp_path / DATE_NAME], tmp_path / "ds", channel_map=cmap)
    assert s.ingested == ["mk3-42107_log_2026-12-01"], s.rejected
    df, meta = read_run(tmp_path / "ds", s.ingested[0])
    assert (tmp_path / "ds/runs/source=vehicle/vehicle=mk3-42107/date=2026-12-01").is_dir()
    t = df["time_s"].to_numpy()
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=0, atol=1e-9)  # 100 Hz grid
    assert len(df) == 400  # 0 .. 3.99 s (last input sample at 3.998 s)
    # units: 72 km/h = 20 m/s; distance from speed = 20 t exactly (trapezoid of a constant)
    np.testing.assert_allclose(df["speed_m_s"], 20.0, rtol=1e-12)
    np.testing.assert_allclose(df["distance_m"], 20.0 * (t - t[0]), rtol=0, atol=1e-9)
    # 0.5 deg/s cos(2 pi t) -> rad/s; FIR pass band gain at 1 Hz is 1 within 0.1 %
    inner = slice(20, -20)  # away from the record's edges (edge padding)
    np.testing.assert_allclose(df["bogie1_yaw_rate_rad_s"].to_numpy()[inner],
                               np.deg2rad(0.5) * np.cos(2 * np.pi * t[inner]), rtol=0, atol=1e-3 * np.deg2rad(0.5))
    # acc: 0.1 g at 2 Hz passes, 0.05 g at 120 Hz (would alias to 20 Hz) is removed (< 1e-3 of it left)
    expect = 0.1 * 9.80665 * np.sin(2 * np.pi * 2.0 * t[inner])
    resid = df["bogie1_lateral_acc_m_s2"].to_numpy()[inner] - expect
    assert np.max(np.abs(resid)) < 1e-3 * 0.05 * 9.80665 + 1e-3 * 0.1 * 9.80665
    # labels: dry then wet by zero-order hold
    assert df["adhesion_level"].dtype == np.int8
    assert set(df.loc[df["time_s"] < 1.99, "adhesion_level"]) == {0}
    assert set(df.loc[df["time_s"] > 2.01, "adhesion_level"]) == {1}
    assert not df["flag_gap"].any() and not df["flag_interpolated"].any()
    assert meta["date"] == "2026-12-01" and meta["vehicle"] == "mk3-42107"


def _dataset_frame(dataset_dir, run_id):
    df, _ = read_run(dataset_dir, run_id)
    return df.drop(columns="run_id")


def test_streamed_chunks_equal_one_chunk_exactly(tmp_path, rng):
    """Two routes: 1000-row chunks (with halos) against the whole file as one chunk."""
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    raw = logger_frame(rate_Hz=730.0, duration_s=6.0, rng=rng)
    raw["t"] += rng.uniform(-0.2, 0.2, len(raw))  # jittered sampling (ms)
    raw = raw.drop(index=range(2000, 2030)).drop(index=range(3000, 3500))  # a short and a long gap
    write_logger_csv(tmp_path / DATE_NAME, raw)
    a = ingest.run(small_config(1000), [tmp_path / DATE_NAME], tmp_path / "a", channel_map=cmap)
    b = ingest.run(small_config(10_000_000), [tmp_path / DATE_NAME], tmp_path / "b", channel_map=cmap)
    fa, fb = _dataset_frame(tmp_path / "a", a.ingested[0]), _dataset_frame(tmp_path / "b", b.ingested[0])
    pd.testing.assert_frame_equal(fa, fb, check_exact=True)


def test_gaps_short_interpolated_and_flagged_long_nan_and_flagged(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    raw = logger_frame(rate_Hz=500.0, duration_s=6.0)
    t_s = raw["t"] / 1000.0
    short = (t_s > 1.0) & (t_s < 1.05)   # 0.05 s < max_gap_s = 0.1 s
    long_ = (t_s > 3.0) & (t_s < 3.5)    # 0.5 s > max_gap_s
    write_logger_csv(tmp_path / DATE_NAME, raw[~short & ~long_])
    s = ingest.run(small_config(), [tmp_path / DATE_NAME], tmp_path / "ds", channel_map=cmap)
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    t = df["time_s"].to_numpy()
    in_short = (t > 1.0 + 1e-9) & (t < 1.05 - 1e-9)
    in_long = (t > 3.0 + 1e-9) & (t < 3.5 - 1e-9)
    assert df.loc[in_short, "flag_interpolated"].all() and np.isfinite(df.loc[in_short, "bogie1_lateral_acc_m_s2"]).all()
    assert df.loc[in_long, "flag_gap"].all() and df.loc[in_long, "bogie1_lateral_acc_m_s2"].isna().all()
    assert not df.loc[~in_short & ~in_long, ["flag_gap", "flag_interpolated"]].to_numpy().any()
    assert read_catalogue(tmp_path / "ds").iloc[0]["n_gap_samples"] == in_long.sum() == 49
    # distance keeps integrating the held speed across the gap (speed is constant here)
    np.testing.assert_allclose(df["distance_m"], 20.0 * (t - t[0]), atol=1e-9)


def test_parquet_and_mat_give_the_csv_result(tmp_path):
    """Three routes to one run: CSV, Parquet, MAT v5 and MAT v7.3 of the same table."""
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    raw = logger_frame(rate_Hz=400.0, duration_s=3.0)
    (tmp_path / "csv").mkdir()
    write_logger_csv(tmp_path / "csv" / DATE_NAME, raw)
    (tmp_path / "pq").mkdir()
    raw.to_parquet(tmp_path / "pq" / "log_2026-12-01.parquet")
    (tmp_path / "m5").mkdir()
    mat = {c: raw[c].to_numpy() for c in raw.columns if c != "adhesion"}
    mat["adhesion"] = np.where(raw["adhesion"] == "dry", 0, 1)
    scipy.io.savemat(tmp_path / "m5" / "log_2026-12-01.mat", mat)
    (tmp_path / "m73").mkdir()
    _savemat73(tmp_path / "m73" / "log_2026-12-01.mat", mat)
    frames = {}
    for kind in ("csv", "pq", "m5", "m73"):
        s = ingest.run(small_config(), [tmp_path / kind], tmp_path / f"ds_{kind}", channel_map=cmap)
        assert len(s.ingested) == 1, s.rejected
        frames[kind] = _dataset_frame(tmp_path / f"ds_{kind}", s.ingested[0])
    for kind in ("pq", "m5", "m73"):
        pd.testing.assert_frame_equal(frames[kind], frames["csv"], check_exact=False, rtol=1e-12, atol=1e-12)


def _savemat73(path, variables):
    """A MATLAB v7.3 file: HDF5 with a 512-byte user block holding the MATLAB header text."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        for k, v in variables.items():
            f.create_dataset(k, data=np.asarray(v, dtype=float)[None, :])  # MATLAB stores row vectors 1 x n
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .".ljust(116))


def test_cli_summary_and_exit_codes(tmp_path, rng, capsys):
    from pipeline.cli import main

    write_sim_run(tmp_path / "in" / "a.parquet", rng, run_id="a")
    (tmp_path / "in" / "empty.parquet").write_bytes(b"")
    rc = main(["ingest", str(tmp_path / "in"), "--dataset", str(tmp_path / "ds")])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "1 ingested, 0 skipped as duplicates, 1 rejected" in out
    assert "empty.parquet: EmptyFileError" in err
    rc = main(["ingest", str(tmp_path / "in" / "a.parquet"), "--dataset", str(tmp_path / "ds")])
    assert rc == 0 and "0 ingested, 1 skipped as duplicates, 0 rejected" in capsys.readouterr().out
    rejects = read_rejects(tmp_path / "ds")
    assert len(rejects) == 1 and rejects[0]["error_class"] == "EmptyFileError"
    # rejects.jsonl is one JSON object a line with the four keys
    line = json.loads((tmp_path / "ds" / "rejects.jsonl").read_text().splitlines()[0])
    assert {"file", "error_class", "column", "message"} <= set(line)


def test_raw_inputs_are_only_read(tmp_path, rng):
    src = tmp_path / "r.parquet"
    write_sim_run(src, rng, run_id="r")
    before = (src.read_bytes(), src.stat().st_mtime_ns)
    ingest.run(small_config(), [src], tmp_path / "ds")
    assert (src.read_bytes(), src.stat().st_mtime_ns) == before
    assert pq.read_metadata(src).num_rows == 300


def test_the_dataset_folder_is_never_an_input(tmp_path, rng):
    write_sim_run(tmp_path / "r.parquet", rng, run_id="r")
    ingest.run(small_config(), [tmp_path], tmp_path / "ds")
    again = ingest.run(small_config(), [tmp_path], tmp_path / "ds")  # tmp_path contains ds/
    assert again.ingested == [] and again.duplicates == [str(tmp_path / "r.parquet")] and not again.rejected
