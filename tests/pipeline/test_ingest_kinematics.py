"""Distance-referenced rows, speed from GNSS positions, and speed/distance agreement (issue 12 items 2, 7)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.adapters.kinematics import DistanceClock, haversine_m, speed_from_positions
from pipeline.dataset import read_catalogue, read_rejects, read_run
from test_ingest_support import small_config


def _map(tmp_path, **data):
    path = tmp_path / "map.yaml"
    path.write_text(yaml.safe_dump({"format": "table", "vehicle": "car", "date": "2026-12-01", **data}, sort_keys=False))
    return load_channel_map(path)


def test_haversine_against_a_meridian_degree():
    # one degree of latitude on the 6 371 008.8 m sphere: pi R / 180 = 111 195.08 m
    assert haversine_m(60.0, 24.0, 61.0, 24.0) == pytest.approx(np.pi * 6_371_008.8 / 180, rel=1e-12)


def test_speed_from_positions_of_a_constant_speed_track():
    t = np.arange(0.0, 60.0, 1.0)
    lat = 60.0 + (20.0 * t) / (np.pi * 6_371_008.8 / 180)  # 20 m/s due north
    np.testing.assert_allclose(speed_from_positions(t, lat, np.full_like(t, 24.0)), 20.0, rtol=1e-9)


def test_distance_clock_two_routes_and_chunking():
    """Constant acceleration: t from the clock equals the closed form t = (v - v0) / a."""
    v0, a = 5.0, 0.5
    d = np.arange(0, 2000, 0.25)
    v = np.sqrt(v0 ** 2 + 2 * a * d)  # v^2 = v0^2 + 2 a d
    t = DistanceClock()(d, v)
    np.testing.assert_allclose(t, (v - v0) / a, rtol=1e-6, atol=1e-6)  # trapezoid in 1/v: second order
    clock = DistanceClock()
    np.testing.assert_allclose(np.concatenate([clock(d[:777], v[:777]), clock(d[777:], v[777:])]), t,
                               rtol=1e-14, atol=0)  # chunked: the same sums, added in another order


def _distance_rows(path, n=4000, step_m=0.25, speed_m_s=15.5, with_time=None):
    d = 1000.0 + np.arange(n) * step_m
    acc = 0.2 * np.sin(2 * np.pi * d / 20.0)  # a 20 m wavelength: 0.775 Hz at 15.5 m/s
    df = pd.DataFrame({"km": d / 1000.0, "v_kmh": speed_m_s * 3.6, "acc_g": acc / 9.80665})
    if with_time is not None:
        df.insert(0, "t_s", np.arange(n) / with_time)
    df.to_csv(path, index=False)
    return d, acc


def test_distance_referenced_rows_are_converted_with_the_speed_profile(tmp_path):
    path = tmp_path / "track.csv"
    _distance_rows(path)
    cmap = _map(tmp_path, speed={"source": "v_kmh", "unit": "km_h"}, distance={"source": "km", "unit": "km"},
                channels=[{"source": "acc_g", "name": "body_lateral_acc_m_s2", "unit": "g"}])
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert row["input_rate_Hz"] == pytest.approx(15.5 / 0.25, rel=1e-9)  # 62 rows per second
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    inner = df.iloc[20:-20]
    # 62 Hz input: the Lanczos upsampler bends a ramp by a few mm (measured 3.6 mm; 0.25 m rows)
    np.testing.assert_allclose(inner["distance_m"], 1000.0 + 15.5 * inner["time_s"], rtol=0, atol=5e-3)
    np.testing.assert_allclose(inner["body_lateral_acc_m_s2"], 0.2 * np.sin(2 * np.pi * inner["distance_m"] / 20.0),
                               rtol=0, atol=2e-3)  # the distance axis is kept: the signal is where it was


def test_fixed_distance_step_without_a_distance_column(tmp_path):
    path = tmp_path / "track.csv"
    _distance_rows(path)
    cmap = _map(tmp_path, speed={"source": "v_kmh", "unit": "km_h"}, distance_step_m=0.25,
                channels=[{"source": "acc_g", "name": "body_lateral_acc_m_s2", "unit": "g"}])
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    assert df["distance_m"].iloc[-1] == pytest.approx(3999 * 0.25, abs=0.2)


def test_a_made_up_rate_that_disagrees_with_speed_is_rejected_with_both_figures(tmp_path):
    """The issue's case: speed says 15.5 m/s, a 100 Hz rate over 0.25 m rows says 25 m/s."""
    path = tmp_path / "track.csv"
    _distance_rows(path)
    cmap = _map(tmp_path, sample_rate_Hz=100.0, speed={"source": "v_kmh", "unit": "km_h"},
                distance={"source": "km", "unit": "km"},
                channels=[{"source": "acc_g", "name": "body_lateral_acc_m_s2", "unit": "g"}])
    ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    (rec,) = read_rejects(tmp_path / "ds")
    assert rec["error_class"] == "SpeedDistanceError" and rec["column"] == "v_kmh"
    assert "averages 15.500 m/s, distance over time gives 25.000 m/s" in rec["message"]
    # with the right rate (62 Hz) the same file is accepted
    cmap = _map(tmp_path, sample_rate_Hz=62.0, speed={"source": "v_kmh", "unit": "km_h"},
                distance={"source": "km", "unit": "km"},
                channels=[{"source": "acc_g", "name": "body_lateral_acc_m_s2", "unit": "g"}])
    assert len(ingest.run(small_config(), [path], tmp_path / "ds2", channel_map=cmap).ingested) == 1


def test_speed_from_positions_when_the_file_has_no_speed(tmp_path):
    n, fs = 1000, 50.0
    t = np.arange(n) / fs
    lat = 60.0 + (12.0 * t) / (np.pi * 6_371_008.8 / 180)
    pd.DataFrame({"t": t, "lat": [f"{x:.9f}° N" for x in lat], "lon": "24.0° E", "acc": 0.01}).to_csv(
        tmp_path / "gps.csv", index=False)
    cmap = _map(tmp_path, time={"source": "t", "unit": "s"}, speed_from_positions=True,
                channels=[{"source": "lat", "name": "gnss_lat_deg", "unit": "deg", "format": "coordinate"},
                          {"source": "lon", "name": "gnss_lon_deg", "unit": "deg", "format": "coordinate"},
                          {"source": "acc", "name": "body_lateral_acc_m_s2", "unit": "m_s2"}])
    s = ingest.run(small_config(chunk_rows=1000), [tmp_path / "gps.csv"], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    np.testing.assert_allclose(df["speed_m_s"], 12.0, rtol=1e-3)  # 1e-9 deg rounding of the text positions
