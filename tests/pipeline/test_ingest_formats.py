"""Real-export traits (issue 12 items 4, 5, 8): preamble lines, metadata from the path, epoch and
ISO times, chainage and coordinate text, stray characters. Fixtures are generated here, seeded."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline import ingestion as ingest
from pipeline.adapters import ChannelMapError, load_channel_map
from pipeline.adapters.textfields import parse_chainage, parse_coordinate, parse_iso_ns
from pipeline.dataset import read_catalogue, read_rejects, read_run
from test_ingest_support import small_config

G = 9.80665


def _map(tmp_path, **data):
    path = tmp_path / "map.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_channel_map(path)


def test_parsers_against_hand_computed_values():
    v, bad = parse_chainage(pd.Series(["130+0663.25", "0+000", "12+5", "x+1"]))
    np.testing.assert_array_equal(v[:3], [130_663.25, 0.0, 12_005.0])  # km * 1000 + m
    assert bad.tolist() == [False, False, False, True]
    v, bad = parse_coordinate(pd.Series(["60.97612362° N", "24.5° W", "-33.1 S", "7.25"]))
    np.testing.assert_array_equal(v, [60.97612362, -24.5, 33.1, 7.25])  # S of a negative flips back
    ns, bad = parse_iso_ns(pd.Series(["2026-12-01T13:35:38.250+01:00", "2026-12-01T12:35:38.25Z",
                                      "2026-12-01 13:35:38.25", "yesterday"]), "Europe/Zurich")
    # the same instant three ways: 2026-12-01 12:35:38.25 UTC (CET is UTC+1 in December)
    expect = pd.Timestamp("2026-12-01T12:35:38.25Z").value
    assert ns[:3].tolist() == [expect] * 3 and bad.tolist() == [False, False, False, True]


def _measurement_car(path, rng, rate_Hz=200.0, n=1000):
    """A measurement-car style export: two preamble lines, BOM, quoted header, chainage and
    coordinate text, a stray ';' after values, the text NaN."""
    t = np.arange(n) / rate_Hz
    dist = 130_663.25 + 25.0 * t
    lines = ['"Running Date","24/10/2022 1:35:38 PM"', '"Line","L130","Vehicle","RMV-7"',
             '"Time [s]","Chainage","Latitude","Speed [km/h]","Lateral acc [m/s2]"']
    acc = 0.2 * np.sin(2 * np.pi * 3 * t) + 0.01 * rng.standard_normal(n)
    for i in range(n):
        km, m = divmod(dist[i], 1000.0)
        value = "NaN" if i == 500 else f"{acc[i]:.5f};"
        lines.append(f"{t[i]:.4f},{int(km)}+{m:07.2f},{60.9 + 1e-6 * i:.8f}° N,90.0,{value}")
    path.write_bytes(("\ufeff" + "\n".join(lines) + "\n").encode())
    return t, dist, acc


CAR_MAP = {
    "format": "table", "vehicle": "unknown", "skip_rows": 2,
    "preamble": {"date": {"regex": '"Running Date","([^"]+)"', "format": "%d/%m/%Y %I:%M:%S %p"},
                 "section": {"regex": '"Line","([^"]+)"'}, "vehicle": {"regex": '"Vehicle","([^"]+)"'}},
    "time": {"source": "Time [s]", "unit": "s"},
    "speed": {"source": "Speed [km/h]", "unit": "km_h"},
    "distance": {"source": "Chainage", "unit": "m", "format": "chainage"},
    "value_strip": ";",
    "channels": [{"source": "Lateral acc [m/s2]", "name": "body_lateral_acc_m_s2", "unit": "m_s2"},
                 {"source": "Latitude", "name": "gnss_lat_deg", "unit": "deg", "format": "coordinate"}],
}


def test_measurement_car_export_with_preamble_chainage_and_stray_characters(tmp_path, rng):
    path = tmp_path / "export.csv"
    t, dist, acc = _measurement_car(path, rng)
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=_map(tmp_path, **CAR_MAP))
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert (row["date"], row["section"], row["vehicle"]) == ("2022-10-24", "L130", "RMV-7")  # from the preamble
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    inner = df.iloc[10:-10]  # the FIR's edge padding bends a ramp within 5 output samples of each end
    np.testing.assert_allclose(inner["distance_m"], 130_663.25 + 25.0 * inner["time_s"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(df["speed_m_s"], 25.0, rtol=1e-12)
    np.testing.assert_allclose(inner["gnss_lat_deg"], 60.9 + 1e-6 * 200.0 * inner["time_s"], rtol=0, atol=1e-8)
    assert df["flag_interpolated"].sum() >= 1  # the NaN row became a short interpolated gap


def test_header_found_by_regex_and_metadata_from_the_path(tmp_path, rng):
    folder = tmp_path / "S07" / "2026-11-30" / "unit-4711"
    folder.mkdir(parents=True)
    path = folder / "export.csv"
    _measurement_car(path, rng)
    cmap = {**CAR_MAP, "preamble": {}, "skip_rows": 0, "header_regex": '^"Time \\[s\\]"',
            "path_fields": {"section": {"regex": r"/(S\d+)/"}, "date": {"regex": r"/(\d{4}-\d{2}-\d{2})/"},
                            "vehicle": {"regex": r"/unit-(\d+)/"}}}
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=_map(tmp_path, **cmap))
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert (row["date"], row["section"], row["vehicle"]) == ("2026-11-30", "S07", "4711")


def test_epoch_nanoseconds_give_time_and_date(tmp_path):
    """A phone-style file: `time` in epoch ns, columns z, y, x, 50 Hz with jitter."""
    rng = np.random.default_rng(3)
    n, fs = 500, 50.0
    t0_ns = pd.Timestamp("2026-12-01T23:59:58Z").value  # crosses midnight: times keep counting
    time_ns = t0_ns + np.round(np.arange(n) / fs * 1e9 + rng.uniform(-1e6, 1e6, n)).astype(np.int64)
    y = 0.3 * np.sin(2 * np.pi * 1.0 * np.arange(n) / fs)
    pd.DataFrame({"time": time_ns, "seconds_elapsed": (time_ns - time_ns[0]) * 1e-9, "z": 0.0, "y": y, "x": 0.1,
                  "speed": 20.0}).to_csv(tmp_path / "Accelerometer.csv", index=False)
    cmap = _map(tmp_path, format="table", vehicle="phone", time={"source": "time", "unit": "ns", "epoch": True},
                speed={"source": "speed", "unit": "m_s"},
                channels=[{"source": "y", "name": "body_lateral_acc_m_s2", "unit": "m_s2"}])
    s = ingest.run(small_config(), [tmp_path / "Accelerometer.csv"], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    df, meta = read_run(tmp_path / "ds", s.ingested[0])
    assert meta["date"] == "2026-12-01" and meta["time_origin_utc"].startswith("2026-12-01T00:00:00")
    assert df["time_s"].iloc[0] == pytest.approx(86_398.0, abs=0.011)  # seconds since that midnight
    assert df["time_s"].iloc[-1] > 86_400.0
    assert read_catalogue(tmp_path / "ds").iloc[0]["input_rate_Hz"] == pytest.approx(50.0, rel=5e-3)  # median of +-1 ms jitter


def test_iso_times_with_a_zone_and_naive_ones_in_the_maps_timezone(tmp_path):
    n = 400
    stamps = pd.date_range("2026-12-01T08:00:00", periods=n, freq="10ms", tz="Europe/Zurich")
    text = [s.isoformat() for s in stamps]
    naive = [s.tz_localize(None).isoformat() for s in stamps]
    for name, col, tz in (("zoned_2026.csv", text, "UTC"), ("naive_2026.csv", naive, "Europe/Zurich")):
        pd.DataFrame({"ts": col, "v": 72.0, "acc": 0.1}).to_csv(tmp_path / name, index=False)
        cmap = _map(tmp_path, format="table", vehicle="bus", time={"source": "ts", "unit": "s", "format": "iso",
                                                                  "timezone": tz},
                    speed={"source": "v", "unit": "km_h"},
                    channels=[{"source": "acc", "name": "body_lateral_acc_m_s2", "unit": "g"}])
        s = ingest.run(small_config(), [tmp_path / name], tmp_path / "ds", channel_map=cmap)
        assert len(s.ingested) == 1, s.rejected
        df, meta = read_run(tmp_path / "ds", s.ingested[0])
        assert df["time_s"].iloc[0] == pytest.approx(7 * 3600.0, abs=1e-9)  # 08:00 CET = 07:00 UTC
        assert meta["date"] == "2026-12-01"


def test_bad_text_values_name_the_column_and_row(tmp_path, rng):
    path = tmp_path / "export.csv"
    _measurement_car(path, rng)
    text = path.read_text(encoding="utf-8").replace("130+0668.25", "130-0668.25")
    path.write_text(text, encoding="utf-8")
    ingest.run(small_config(), [path], tmp_path / "ds", channel_map=_map(tmp_path, **CAR_MAP))
    (rec,) = read_rejects(tmp_path / "ds")
    assert rec["error_class"] == "NonNumericError" and rec["column"] == "Chainage"
    assert "'130-0668.25' at data row 41 is not a chainage" in rec["message"]


def test_map_errors_for_the_new_keys(tmp_path):
    with pytest.raises(ChannelMapError, match="preamble: unknown field"):
        _map(tmp_path, **{**CAR_MAP, "preamble": {"colour": {"regex": "x"}}})
    with pytest.raises(ChannelMapError, match="format 'coordinate' does not fit body_lateral_acc_m_s2"):
        _map(tmp_path, **{**CAR_MAP, "channels": [{"source": "a", "name": "body_lateral_acc_m_s2",
                                                   "unit": "m_s2", "format": "coordinate"}]})
    with pytest.raises(ChannelMapError, match="speed: format 'iso' and epoch are for the time column"):
        _map(tmp_path, **{**CAR_MAP, "speed": {"source": "v", "unit": "m_s", "epoch": True}})
