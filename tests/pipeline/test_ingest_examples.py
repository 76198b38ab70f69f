"""The three worked examples of docs/ingest.md: each shipped map in configs/channels/ ingests an
unedited file generated here in the documented shape (seeded; no third-party data)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import read_catalogue, read_run
from test_ingest_orientation import _drive, _random_rotation
from test_ingest_support import REPO, small_config

MAPS = REPO / "configs" / "channels"
G = 9.80665


def write_measurement_car(path, rng, n=6000, step_m=0.25, speed_kmh=80.0):
    """Preamble, BOM, quoted header, 0.25 m rows without time, chainage, '60.97612362° N', '56;', NaN."""
    d = 130_663.25 + np.arange(n) * step_m
    lat = 60.97612362 + (d - d[0]) / 111_195.0
    rows = ['"Running Date","24/10/2022 1:35:38 PM"', '"Line","130","Vehicle","TKM-908"',
            '"Chainage","Speed [km/h]","Lateral acc [m/s2]","Vertical acc [m/s2]","Latitude","Longitude"']
    lateral = 0.3 * np.sin(2 * np.pi * d / 25.0) + 0.01 * rng.standard_normal(n)
    for i in range(n):
        km, m = divmod(d[i], 1000.0)
        lat_text = "NaN" if i == 1000 else f"{lat[i]:.8f}° N"
        rows.append(f"{int(km)}+{m:07.2f},{speed_kmh:.1f},{lateral[i]:.4f};,{0.05 * rng.standard_normal():.4f},"
                    f"{lat_text},24.94371° E")
    path.write_bytes(("\ufeff" + "\r\n".join(rows) + "\r\n").encode())


def write_phone_bag_recording(folder, rng, fs=50.0):
    """Sensor Logger shape, phone at a random angle in a bag; the train accelerates, cruises, brakes."""
    folder.mkdir(parents=True)
    t, a, v = _drive(n=5000, fs=fs)
    n = len(t)
    R = _random_rotation(rng)
    body = np.column_stack([a, 0.2 * np.sin(2 * np.pi * 1.2 * t), G + 0.05 * rng.standard_normal(n)])
    sensor = body @ R
    ns = pd.Timestamp("2026-12-01T07:00:00Z").value + np.round(t * 1e9).astype(np.int64)
    yaw = np.column_stack([0.0 * t, 0.0 * t, 0.02 * np.sin(2 * np.pi * 0.1 * t)]) @ R
    for name, values in (("TotalAcceleration.csv", sensor), ("Gyroscope.csv", yaw),
                         ("Accelerometer.csv", sensor - np.array([0, 0, G]) @ R)):
        pd.DataFrame({"time": ns, "seconds_elapsed": t, "z": values[:, 2], "y": values[:, 1],
                      "x": values[:, 0]}).to_csv(folder / name, index=False)
    tl = np.arange(0.3, t[-1], 1.0)
    pd.DataFrame({"time": pd.Timestamp("2026-12-01T07:00:00Z").value + np.round(tl * 1e9).astype(np.int64),
                  "seconds_elapsed": tl, "latitude": 47.37, "longitude": 8.54, "speed": np.interp(tl, t, v),
                  "horizontalAccuracy": 4.0}).to_csv(folder / "Location.csv", index=False)
    (folder / "Metadata.csv").write_text("version,device name\n1.30,Pixel 7\n")
    (folder / "Annotation.csv").write_text("time,seconds_elapsed,text\n")
    return t, a, R


def write_telematics(path, rng, n=3000, fs=50.0):
    stamps = pd.date_range("2026-12-01T06:30:00", periods=n, freq=f"{1000 / fs:g}ms")  # local (Europe/Zurich)
    t = np.arange(n) / fs
    pd.DataFrame({"timestamp": [s.isoformat(timespec="milliseconds") for s in stamps], "speed_kmh": 90.0,
                  "acc_lat_g": 0.02 * np.sin(2 * np.pi * 0.8 * t), "yaw_rate_dps": 0.5 + 0.01 * rng.standard_normal(n)
                  }).to_csv(path, sep=";", index=False)


def test_measurement_car_example(tmp_path, rng):
    path = tmp_path / "TKM908_export.csv"
    write_measurement_car(path, rng)
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=load_channel_map(MAPS / "measurement_car.yaml"))
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert (row["vehicle"], row["section"], row["date"]) == ("TKM-908", "130", "2022-10-24")
    assert row["input_rate_Hz"] == pytest.approx(80 / 3.6 / 0.25, rel=1e-9)  # 88.9 rows/s, upsampled
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    assert df["distance_m"].iloc[0] == pytest.approx(130_663.25, abs=0.3)


def test_phone_recording_example(tmp_path, rng):
    folder = tmp_path / "phone" / "2026-12-01_08-00-00"
    t, a, R = write_phone_bag_recording(folder, rng)
    s = ingest.run(small_config(), [tmp_path / "phone"], tmp_path / "ds",
                   channel_map=load_channel_map(MAPS / "phone_sensor_logger.yaml"))
    assert len(s.ingested) == 1 and s.rejected == [], s.rejected
    assert sorted(p.rsplit("/", 1)[-1] for p in s.skipped) == ["Accelerometer.csv", "Annotation.csv", "Metadata.csv"]
    df, meta = read_run(tmp_path / "ds", s.ingested[0])
    assert meta["date"] == "2026-12-01" and meta["run_id"] == "phone-01_2026-12-01_08-00-00"
    np.testing.assert_allclose(meta["orientation_matrix"], R, atol=0.02)
    inner = df.iloc[200:-200]
    ti = inner["time_s"].to_numpy() - 7 * 3600.0
    np.testing.assert_allclose(inner["body_lateral_acc_m_s2"], 0.2 * np.sin(2 * np.pi * 1.2 * ti), rtol=0, atol=0.05)
    np.testing.assert_allclose(inner["body_yaw_rate_rad_s"], 0.02 * np.sin(2 * np.pi * 0.1 * ti), rtol=0, atol=1e-3)


def test_telematics_example(tmp_path, rng):
    folder = tmp_path / "line-S12"
    folder.mkdir()
    write_telematics(folder / "2026-12-01.csv", rng)
    s = ingest.run(small_config(), [folder], tmp_path / "ds", channel_map=load_channel_map(MAPS / "telematics_iso.yaml"))
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert (row["section"], row["date"]) == ("S12", "2026-12-01")
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    assert df["time_s"].iloc[0] == pytest.approx(5.5 * 3600.0, abs=1e-6)  # 06:30 CET = 05:30 UTC
