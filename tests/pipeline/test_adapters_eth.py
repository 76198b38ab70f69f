"""The ETH-PBL IMU + GNSS logger adapter on the real sample files (tests/data/eth-modena-imu-gnss)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.adapters.eth_logger import IMU_FIELDS, decode_imu, decode_nav_pvt, open_eth
from pipeline.dataset import read_catalogue, read_run
from test_ingest_support import ETH_DIR, ETH_MAP, small_config

G = 9.80665
MG_PER_LSB, MDPS_PER_LSB = 0.061, 4.375  # ASM330LHH at +-2 g / +-125 dps (README)

# "Checked values" table of tests/data/eth-modena-imu-gnss/README.md (2 decimals there):
# file: (IMU rows, duration s, acc mean x,y,z m/s2, gyro mean x,y,z deg/s)
README_TABLE = {
    "20221020_1030_R90117_Modena_SN1_sample.csv": (1997, 1.184, (-0.30, -0.18, 9.92), (1.40, -1.74, -0.83)),
    "20221020_1030_R90117_Modena_SN2_sample.csv": (1990, 1.173, (0.03, 0.06, 10.00), (0.48, -1.03, -0.56)),
    "20221019_1252_R90120_Formigine_SN1_sample.csv": (1995, 1.182, (-0.28, -0.07, 9.91), (1.39, -1.72, -0.79)),
}


def _raw(name):
    """The file split by plain Python (NMEA rows have more commas: split twice only)."""
    lines = (ETH_DIR / name).read_text().splitlines()
    return pd.DataFrame([line.split(",", 2) for line in lines], columns=["ts", "kind", "data"])


@pytest.mark.parametrize("name", sorted(README_TABLE))
def test_decoded_imu_matches_the_readme_table(name):
    n_rows, _, acc_mean, gyro_mean = README_TABLE[name]
    raw = _raw(name)
    counts = decode_imu(raw.loc[raw["kind"] == "I", "data"], ETH_DIR / name).astype(float)
    assert counts.shape == (n_rows, 6)
    acc = counts[:, 3:] * MG_PER_LSB * 1e-3 * G
    gyro = counts[:, :3] * MDPS_PER_LSB * 1e-3
    np.testing.assert_allclose(acc.mean(axis=0), acc_mean, atol=0.005 + 1e-9)
    np.testing.assert_allclose(gyro.mean(axis=0), gyro_mean, atol=0.005 + 1e-9)


def test_big_endian_reading_is_the_documented_trap():
    """The vendor README says big-endian; then acc Z at rest is not +1 g (the data README's finding)."""
    raw = _raw("20221020_1030_R90117_Modena_SN1_sample.csv")
    hexes = raw.loc[raw["kind"] == "I", "data"]
    big = np.frombuffer(bytes.fromhex("".join(hexes)), dtype=">i2").reshape(-1, 6).astype(float)
    acc_z_big = big[:, 5].mean() * MG_PER_LSB * 1e-3 * G
    assert abs(acc_z_big - G) > 1.0  # far from 1 g
    little = decode_imu(hexes, ETH_DIR / "x").astype(float)
    assert little[:, 5].mean() * MG_PER_LSB * 1e-3 * G == pytest.approx(G, abs=0.3)


def test_nav_pvt_decodes_date_position_speed_and_checks_the_checksum():
    raw = _raw("20221020_1030_R90117_Modena_SN1_sample.csv")
    msgs = raw.loc[(raw["kind"] == "U") & raw["data"].str.startswith("b5620107"), "data"].tolist()
    fix = decode_nav_pvt(msgs[0])
    assert fix["date"] == "2022-10-20"  # the file name's date
    assert 44.5 < fix["gnss_lat_deg"] < 44.7 and 10.8 < fix["gnss_lon_deg"] < 11.0  # Modena
    assert 0 <= fix["gnss_ground_speed"] <= 30.0  # README: standing, <= 0.03 m/s [mm/s]
    broken = msgs[0][:-2] + ("00" if msgs[0][-2:] != "00" else "01")
    assert decode_nav_pvt(broken) is None


# backward steps between consecutive rows, counted with a plain-Python loop over the files (the
# README says "2-3 backward steps per file"; the Modena SN1 sample has none)
BACKWARD_STEPS = {"20221019_1252_R90120_Formigine_SN1_sample.csv": 2,
                  "20221020_1030_R90117_Modena_SN1_sample.csv": 0,
                  "20221020_1030_R90117_Modena_SN2_sample.csv": 3}


@pytest.mark.parametrize("name", sorted(BACKWARD_STEPS))
def test_out_of_order_rows_are_sorted(name):
    run = open_eth(ETH_DIR / name, load_channel_map(ETH_MAP))
    chunk = next(run.chunks)
    assert np.all(np.diff(chunk["time_s"]) > 0)
    assert run.metadata["n_backward_timestamps"] == BACKWARD_STEPS[name]


def test_ingested_eth_runs_on_the_100_Hz_grid(tmp_path):
    s = ingest.run(small_config(), [ETH_DIR], tmp_path / "ds", channel_map=load_channel_map(ETH_MAP))
    assert len(s.ingested) == 3 and not s.rejected  # README.md and LICENSE are not inputs
    cat = read_catalogue(tmp_path / "ds").set_index("input_name")
    for name, (_, duration, acc_mean, gyro_mean) in README_TABLE.items():
        row = cat.loc[name]
        assert row["vehicle"] == "ETR103" and row["date"] == ("2022-10-19" if "1019" in name else "2022-10-20")
        assert row["input_rate_Hz"] == pytest.approx(1776, rel=0.01)  # README: ~1776 Hz
        df, meta = read_run(tmp_path / "ds", row["run_id"])
        np.testing.assert_allclose(np.diff(df["time_s"]), 0.01, atol=1e-9)
        assert abs(len(df) - duration * 100) <= 2
        # the anti-alias filter has unit DC gain: means survive decimation (README table, 2 decimals)
        assert df["body_lateral_acc_m_s2"].mean() == pytest.approx(acc_mean[1], abs=0.006)
        assert df["body_vertical_acc_m_s2"].mean() == pytest.approx(acc_mean[2], abs=0.006)
        assert np.rad2deg(df["body_yaw_rate_rad_s"].mean()) == pytest.approx(gyro_mean[2], abs=0.006)
        # 0.2 deg/s white gyro noise at 1.8 kHz drops by about sqrt(900/40) after the 40 Hz filter
        raw_std = 0.16  # README gyro std z, deg/s
        assert np.rad2deg(df["body_yaw_rate_rad_s"].std()) < raw_std / 2
        assert (df["speed_m_s"].abs() <= 0.03).all() and df["distance_m"].max() < 0.05  # standing
        assert meta["logger"] == "eth_imu_gnss"


def test_imu_fields_order_is_gyro_then_acc():
    assert IMU_FIELDS == ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
