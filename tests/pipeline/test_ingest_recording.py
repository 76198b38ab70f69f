"""The `recording` layout (issue 12 item 3): one folder per recording, one CSV per sensor at its own
rate and clock, side files skipped, run identity from the folder. Fixtures in the public Sensor Logger
shape (epoch-ns `time`, `seconds_elapsed`, columns z, y, x; Location.csv at 1 Hz, speed -1 = invalid),
generated here with a seeded generator."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.cli import main
from pipeline.dataset import read_catalogue, read_rejects, read_run
from test_ingest_support import small_config

T0_NS = pd.Timestamp("2026-12-01T08:00:00Z").value
DEG_M = np.pi * 6_371_008.8 / 180  # metres per degree of latitude on the haversine sphere
SPEED = 15.0


def write_phone_recording(folder, rng, duration_s=20.0, acc_Hz=50.0, gyro_Hz=98.0, start_s=0.0):
    """A Sensor-Logger-shaped folder: Accelerometer (z, y, x), Gyroscope, Location, Metadata, Annotation."""
    folder.mkdir(parents=True)

    def clock(rate, offset_s):
        n = int(duration_s * rate)
        t = start_s + offset_s + np.arange(n) / rate + rng.uniform(-2e-4, 2e-4, n)
        return (T0_NS + np.round(t * 1e9)).astype(np.int64), t

    ns, t = clock(acc_Hz, 0.013)
    pd.DataFrame({"time": ns, "seconds_elapsed": t - start_s, "z": 0.02 * rng.standard_normal(len(t)),
                  "y": 0.3 * np.sin(2 * np.pi * 1.5 * t), "x": 0.05}).to_csv(folder / "Accelerometer.csv", index=False)
    ns, t = clock(gyro_Hz, 0.004)
    pd.DataFrame({"time": ns, "seconds_elapsed": t - start_s, "z": 0.01 * np.cos(2 * np.pi * 0.5 * t),
                  "y": 0.0, "x": 0.0}).to_csv(folder / "Gyroscope.csv", index=False)
    ns, t = clock(1.0, 0.5)
    speed = np.full(len(t), SPEED)
    speed[3] = -1.0  # invalid fix
    pd.DataFrame({"time": ns, "seconds_elapsed": t - start_s, "latitude": 47.0 + SPEED * t / DEG_M,
                  "longitude": 8.5, "speed": speed, "horizontalAccuracy": 3.0}).to_csv(folder / "Location.csv", index=False)
    (folder / "Metadata.csv").write_text("version,device name,recording time\n1.30,Pixel,2026-12-01_08-00-00\n")
    (folder / "Annotation.csv").write_text("time,seconds_elapsed,text\n")


PHONE_MAP = {
    "format": "recording", "vehicle": "phone-7",
    "recording": {
        "files": [
            {"file": "Gyroscope.csv", "time": {"source": "time", "unit": "ns", "epoch": True},
             "channels": [{"source": "z", "name": "body_yaw_rate_rad_s", "unit": "rad_s"}]},
            {"file": "Accelerometer.csv", "time": {"source": "time", "unit": "ns", "epoch": True},
             "channels": [{"source": "y", "name": "body_lateral_acc_m_s2", "unit": "m_s2"}]},
            {"file": "Location.csv", "slow": True, "time": {"source": "time", "unit": "ns", "epoch": True},
             "speed": {"source": "speed", "unit": "m_s"},
             "channels": [{"source": "latitude", "name": "gnss_lat_deg", "unit": "deg"},
                          {"source": "longitude", "name": "gnss_lon_deg", "unit": "deg"}]},
        ],
        "ignore": ["Metadata.csv", "Annotation.csv"],
    },
}


def _map(tmp_path, data):
    path = tmp_path / "phone.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_channel_map(path)


def test_three_recordings_with_generic_file_names_are_three_runs(tmp_path, rng):
    for i, name in enumerate(("2026-12-01_08-00-00", "2026-12-01_09-00-00", "2026-12-01_10-00-00")):
        write_phone_recording(tmp_path / "phone" / name, rng, start_s=3600.0 * i)
    s = ingest.run(small_config(), [tmp_path / "phone"], tmp_path / "ds", channel_map=_map(tmp_path, PHONE_MAP))
    assert s.rejected == [] and len(s.ingested) == 3
    assert len(s.skipped) == 6 and all(p.endswith(("Metadata.csv", "Annotation.csv")) for p in s.skipped)
    cat = read_catalogue(tmp_path / "ds")
    assert sorted(cat["run_id"]) == ["phone-7_2026-12-01_08-00-00", "phone-7_2026-12-01_09-00-00",
                                     "phone-7_2026-12-01_10-00-00"]
    assert (cat["version"] == 1).all() and cat["is_latest"].all()
    assert read_rejects(tmp_path / "ds") == []


def test_sensors_are_joined_on_their_clocks_and_gnss_is_the_slow_stream(tmp_path, rng):
    write_phone_recording(tmp_path / "rec" / "2026-12-01_08-00-00", rng)
    s = ingest.run(small_config(), [tmp_path / "rec"], tmp_path / "ds", channel_map=_map(tmp_path, PHONE_MAP))
    assert len(s.ingested) == 1, s.rejected
    df, meta = read_run(tmp_path / "ds", s.ingested[0])
    assert meta["date"] == "2026-12-01" and meta["recording_files"] == ["Gyroscope.csv", "Accelerometer.csv",
                                                                         "Location.csv"]
    t = df["time_s"].to_numpy()
    assert t[0] == pytest.approx(8 * 3600.0, abs=0.03)  # 08:00 UTC (+ the sensors' start offsets), from midnight
    inner = df.iloc[50:-50]
    ti = inner["time_s"].to_numpy() - 8 * 3600.0
    np.testing.assert_allclose(inner["body_lateral_acc_m_s2"], 0.3 * np.sin(2 * np.pi * 1.5 * ti), rtol=0, atol=0.01)
    np.testing.assert_allclose(inner["body_yaw_rate_rad_s"], 0.01 * np.cos(2 * np.pi * 0.5 * ti), rtol=0, atol=2e-4)
    np.testing.assert_allclose(df["speed_m_s"], SPEED, rtol=1e-12)  # the -1 fix was dropped, not interpolated
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert row["input_rate_Hz"] == pytest.approx(98.0, rel=5e-3)  # the first (fastest) file is the clock
    assert '"speed_m_s": 0.4' in row["bandwidth_Hz"]  # 1 Hz GNSS: 0.8 x 0.5 Hz


def test_speed_from_positions_when_location_has_no_valid_speed(tmp_path, rng):
    write_phone_recording(tmp_path / "rec" / "r1", rng)
    data = yaml.safe_load(yaml.safe_dump(PHONE_MAP))
    data["date"] = "2026-12-01"
    data["speed_from_positions"] = True
    del data["recording"]["files"][2]["speed"]
    s = ingest.run(small_config(), [tmp_path / "rec"], tmp_path / "ds", channel_map=_map(tmp_path, data))
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    np.testing.assert_allclose(df["speed_m_s"].iloc[100:-100], SPEED, rtol=1e-3)  # 2e-4 s clock jitter


def test_a_missing_sensor_file_and_a_stray_file_are_rejected_by_name(tmp_path, rng):
    write_phone_recording(tmp_path / "rec" / "r1", rng)
    (tmp_path / "rec" / "r1" / "Gyroscope.csv").unlink()
    (tmp_path / "rec" / "r1" / "Magnetometer.csv").write_text("time,x\n1,2\n")
    s = ingest.run(small_config(), [tmp_path / "rec"], tmp_path / "ds", channel_map=_map(tmp_path, PHONE_MAP))
    recs = {r["file"].rsplit("/", 1)[-1]: r for r in s.rejected}
    assert recs["r1"]["error_class"] == "MissingColumnError" and recs["r1"]["column"] == "Gyroscope.csv"
    assert "not a sensor file of the recording map" in recs["Magnetometer.csv"]["message"]


def test_cli_lists_side_files_as_skipped_and_exits_0(tmp_path, rng, capsys):
    write_phone_recording(tmp_path / "rec" / "2026-12-01_08-00-00", rng)
    (tmp_path / "phone.yaml").write_text(yaml.safe_dump(PHONE_MAP, sort_keys=False))
    rc = main(["ingest", str(tmp_path / "rec"), "--dataset", str(tmp_path / "ds"),
               "--channel-map", str(tmp_path / "phone.yaml")])
    out = capsys.readouterr().out
    assert rc == 0 and "1 ingested, 0 skipped as duplicates, 0 rejected, 2 side file(s) skipped" in out
    assert "skipped side file" in out and "Metadata.csv" in out
    rc = main(["ingest", str(tmp_path / "rec"), "--dataset", str(tmp_path / "ds"),
               "--channel-map", str(tmp_path / "phone.yaml")])
    assert rc == 0 and "0 ingested, 1 skipped as duplicates" in capsys.readouterr().out  # the folder's hash
