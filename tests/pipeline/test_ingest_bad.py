"""Bad inputs: each is rejected with a machine-readable reason naming the file, column and problem."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from pipeline import ingestion as ingest
from pipeline.adapters import ChannelMapError, load_channel_map
from pipeline.dataset import read_catalogue, read_rejects
from test_ingest_support import logger_frame, small_config, write_logger_csv, write_map, write_sim_run

NAME = "log_2026-12-01"


@pytest.fixture
def cmap(tmp_path):
    return load_channel_map(write_map(tmp_path / "map.yaml"))


def _reject(tmp_path, path, cmap=None, source=None):
    """Ingest one bad file; return its single reject record (and check nothing was catalogued)."""
    s = ingest.run(small_config(), [path], tmp_path / "ds", source=source, channel_map=cmap)
    assert s.ingested == [] and len(s.rejected) == 1
    assert len(read_catalogue(tmp_path / "ds")) == 0
    assert not list((tmp_path / "ds").rglob("*.parquet.*"))  # no temporary left behind
    rec = read_rejects(tmp_path / "ds")
    assert rec == s.rejected
    assert rec[0]["file"] == str(path) and rec[0]["message"]
    return rec[0]


def test_empty_file(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    path.write_bytes(b"")
    assert _reject(tmp_path, path, cmap)["error_class"] == "EmptyFileError"


def test_header_only_csv(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    logger_frame().iloc[:0].to_csv(path, index=False)
    assert _reject(tmp_path, path, cmap)["error_class"] == "EmptyFileError"


def test_truncated_parquet(tmp_path, rng):
    good = tmp_path / "good.parquet"
    write_sim_run(good, rng)
    bad = tmp_path / "r_trunc.parquet"
    bad.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    rec = _reject(tmp_path, bad, source="sim")
    assert rec["error_class"] == "CorruptFileError" and "Parquet" in rec["message"]


def test_csv_missing_required_column(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, logger_frame().drop(columns="gyro_bogie1_z"))
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "MissingColumnError" and rec["column"] == "gyro_bogie1_z"
    assert "map.yaml" in rec["message"]  # names the channel map that asked for it


def test_non_numeric_value(tmp_path, cmap):
    df = logger_frame().astype({"acc_bogie1_y": object})
    df.loc[1234, "acc_bogie1_y"] = "n/a?"
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "NonNumericError" and rec["column"] == "acc_bogie1_y"
    assert "'n/a?'" in rec["message"] and "data row 1235" in rec["message"]


def test_all_nan_channel(tmp_path, cmap):
    df = logger_frame()
    df["gyro_bogie1_z"] = np.nan
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "AllNaNChannelError" and rec["column"] == "gyro_bogie1_z"  # the file's column
    assert "bogie1_yaw_rate_rad_s (column 'gyro_bogie1_z')" in rec["message"]


def test_every_all_nan_channel_is_named_with_its_source_column(tmp_path, cmap):
    df = logger_frame()
    df["gyro_bogie1_z"] = np.nan
    df["acc_bogie1_y"] = "NaN"  # the text NaN is a missing value too
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "AllNaNChannelError" and rec["column"] == "acc_bogie1_y"
    assert rec["message"].startswith("2 channel(s) have no finite value")
    assert "bogie1_lateral_acc_m_s2 (column 'acc_bogie1_y')" in rec["message"]
    assert "bogie1_yaw_rate_rad_s (column 'gyro_bogie1_z')" in rec["message"]


@pytest.mark.parametrize("kind", ["backwards", "repeat"])
def test_timestamps_backwards_or_repeating(tmp_path, cmap, kind):
    df = logger_frame()
    if kind == "backwards":
        df.loc[1500, "t"] = df.loc[1400, "t"]
    else:
        df.loc[1500, "t"] = df.loc[1499, "t"]  # same time, different values
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "TimeOrderError" and rec["column"] == "time_s"
    assert ("goes backwards" if kind == "backwards" else "repeats") in rec["message"]
    assert "data row 1501" in rec["message"]


def test_exact_duplicate_rows_are_dropped_not_rejected(tmp_path, cmap):
    df = logger_frame()
    dup = df.iloc[np.r_[0:1000, 999, 1000:len(df)]].reset_index(drop=True)  # row 999 twice
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, dup)
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1
    assert read_catalogue(tmp_path / "ds").iloc[0]["n_duplicate_rows_dropped"] == 1


def test_unknown_unit_in_channel_map(tmp_path):
    bad = write_map(tmp_path / "bad.yaml", channels=[
        {"source": "acc_bogie1_y", "name": "bogie1_lateral_acc_m_s2", "unit": "furlong_per_fortnight2"}])
    with pytest.raises(ChannelMapError, match=r"bad\.yaml.*channels\[0\].*unknown unit 'furlong_per_fortnight2'"):
        load_channel_map(bad)


def test_unit_of_the_wrong_kind_in_channel_map(tmp_path):
    bad = write_map(tmp_path / "bad.yaml", channels=[
        {"source": "acc_bogie1_y", "name": "bogie1_lateral_acc_m_s2", "unit": "deg_s"}])
    with pytest.raises(ChannelMapError, match=r"bad\.yaml.*'deg_s' is a angular_rate, but bogie1_lateral_acc_m_s2 needs a acceleration"):
        load_channel_map(bad)


def test_unknown_key_in_channel_map(tmp_path):
    bad = write_map(tmp_path / "bad.yaml", sample_rate=500)
    with pytest.raises(ChannelMapError, match=r"bad\.yaml: unknown key\(s\) sample_rate"):
        load_channel_map(bad)


def test_unknown_key_in_channel_spec(tmp_path):
    bad = write_map(tmp_path / "bad.yaml", channels=[
        {"source": "acc_bogie1_y", "name": "bogie1_lateral_acc_m_s2", "unit": "g", "gain": 2}])
    with pytest.raises(ChannelMapError, match=r"unknown key\(s\) channels\[0\]\.gain"):
        load_channel_map(bad)


def test_sample_rate_too_low(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, rate_Hz=30.0)  # below min_input_rate_Hz (40 Hz in configs/ingest.yaml)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "SampleRateError" and "30.000 Hz is too low" in rec["message"]
    assert "min_input_rate_Hz = 40 Hz" in rec["message"]


def test_mat_without_expected_variables(tmp_path, cmap):
    raw = logger_frame()
    path = tmp_path / f"{NAME}.mat"
    scipy.io.savemat(path, {"t": raw["t"].to_numpy(), "v_kmh": raw["v_kmh"].to_numpy()})
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "MissingVariableError" and rec["column"] == "acc_bogie1_y"


@pytest.mark.parametrize("suffix,content,says", [
    (".parquet", b"t,v_kmh\n0,1\n", "text"),
    (".mat", b"t,v_kmh\n0,1\n", "text"),
    (".csv", b"PAR1\x00\x00\x15\x04binary", "parquet"),
])
def test_file_not_what_its_extension_says(tmp_path, cmap, suffix, content, says):
    path = tmp_path / f"{NAME}{suffix}"
    path.write_bytes(content)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "FormatMismatchError" and f"looks like {says}" in rec["message"]


def test_channel_map_names_a_column_the_file_lacks(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml", channels=[
        {"source": "acc_bogie2_y", "name": "bogie2_lateral_acc_m_s2", "unit": "g"}]))
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "MissingColumnError" and rec["column"] == "acc_bogie2_y"
    assert "'acc_bogie2_y'" in rec["message"] and "it has:" in rec["message"]


def test_out_of_physical_range(tmp_path, cmap):
    df = logger_frame()
    df.loc[777, "acc_bogie1_y"] = 50.0  # 50 g
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "RangeError" and rec["column"] == "bogie1_lateral_acc_m_s2"
    assert "data row 778" in rec["message"]


def test_a_bad_file_does_not_stop_the_others(tmp_path, cmap, rng):
    (tmp_path / "in").mkdir()
    write_logger_csv(tmp_path / "in" / f"{NAME}.csv")
    (tmp_path / "in" / "log_2026-12-02.csv").write_text("t,v_kmh\n")
    s = ingest.run(small_config(), [tmp_path / "in"], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1 and len(s.rejected) == 1
    # rerun: the good one is a duplicate, the bad one is rejected again but listed once
    s2 = ingest.run(small_config(), [tmp_path / "in"], tmp_path / "ds", channel_map=cmap)
    assert s2.duplicates and len(read_rejects(tmp_path / "ds")) == 1
