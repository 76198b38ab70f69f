"""Sensor orientation (issue 12 item 6): axis maps, rotation matrices, gravity removal, and the
automatic option (gravity from the mean, longitudinal axis from traction and braking)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline import ingestion as ingest
from pipeline.adapters import ChannelMapError, load_channel_map
from pipeline.adapters.orientation import (
    STANDARD_GRAVITY_M_S2, OrientationSpec, apply_orientation, auto_rotation, rotation_from_axes,
)
from pipeline.dataset import read_run
from test_ingest_recording import PHONE_MAP, T0_NS
from test_ingest_support import small_config


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _drive(n=6000, fs=50.0):
    """Accelerate, cruise, brake: longitudinal acceleration a(t) and speed v(t) = 5 + int a dt."""
    t = np.arange(n) / fs
    a = np.where(t < 30, 0.6, np.where(t < 80, 0.0, -0.5))
    v = 5.0 + np.cumsum(a) / fs
    return t, a, v


def test_axis_map_is_the_expected_permutation():
    R = rotation_from_axes({"longitudinal": "-y", "lateral": "x", "vertical": "z"})
    np.testing.assert_array_equal(R @ np.array([1.0, 2.0, 3.0]), [-2.0, 1.0, 3.0])
    with pytest.raises(ValueError, match="not a rotation"):
        rotation_from_axes({"longitudinal": "x", "lateral": "x", "vertical": "z"})
    with pytest.raises(ValueError, match="not a rotation"):  # a mirror (det -1)
        rotation_from_axes({"longitudinal": "x", "lateral": "-y", "vertical": "z"})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_rotation_recovers_a_random_mounting(seed):
    rng = np.random.default_rng(seed)
    t, a, v = _drive()
    n = len(t)
    body = np.column_stack([a + 0.05 * rng.standard_normal(n), 0.1 * rng.standard_normal(n),
                            STANDARD_GRAVITY_M_S2 + 0.1 * rng.standard_normal(n)])
    R_true = _random_rotation(rng)
    sensor = body @ R_true  # body = R sensor  ->  sensor = R^T body (rows)
    R = auto_rotation(sensor, v, 1 / 50.0)
    np.testing.assert_allclose(R, R_true, rtol=0, atol=0.02)


def test_auto_rotation_needs_speed_changes_and_gravity():
    t, a, v = _drive()
    acc = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, STANDARD_GRAVITY_M_S2)])
    with pytest.raises(ValueError, match="speed hardly changes"):
        auto_rotation(acc, np.full_like(t, 20.0), 0.02)
    with pytest.raises(ValueError, match="is not gravity"):
        auto_rotation(acc * 0, v, 0.02)


def test_matrix_rotation_and_gravity_removal_on_a_frame():
    R = rotation_from_axes({"longitudinal": "z", "lateral": "x", "vertical": "y"})
    frame = pd.DataFrame({"time_s": [0.0, 0.01], "sensor_acc_x_m_s2": [0.1, 0.2],
                          "sensor_acc_y_m_s2": [STANDARD_GRAVITY_M_S2, STANDARD_GRAVITY_M_S2],
                          "sensor_acc_z_m_s2": [0.5, 0.6]})
    out, _ = apply_orientation(frame, OrientationSpec(matrix=R.tolist()), 0.01)
    np.testing.assert_allclose(out["body_longitudinal_acc_m_s2"], [0.5, 0.6])
    np.testing.assert_allclose(out["body_lateral_acc_m_s2"], [0.1, 0.2])
    np.testing.assert_allclose(out["body_vertical_acc_m_s2"], [0.0, 0.0], atol=1e-12)
    assert not any(c.startswith("sensor_") for c in out)


def test_a_phone_in_a_bag_is_rotated_automatically_in_a_recording(tmp_path):
    rng = np.random.default_rng(11)
    t, a, v = _drive(n=5000)
    n = len(t)
    R_true = _random_rotation(rng)
    body = np.column_stack([a, 0.05 * rng.standard_normal(n), STANDARD_GRAVITY_M_S2 + 0.05 * rng.standard_normal(n)])
    sensor = body @ R_true
    rec = tmp_path / "rec" / "bag"
    rec.mkdir(parents=True)
    ns = T0_NS + np.round(t * 1e9).astype(np.int64)
    pd.DataFrame({"time": ns, "z": sensor[:, 2], "y": sensor[:, 1], "x": sensor[:, 0]}).to_csv(
        rec / "TotalAcceleration.csv", index=False)
    tl = np.arange(0, t[-1], 1.0)
    pd.DataFrame({"time": T0_NS + np.round(tl * 1e9).astype(np.int64), "speed": np.interp(tl, t, v),
                  "latitude": 47.0, "longitude": 8.5}).to_csv(rec / "Location.csv", index=False)
    data = yaml.safe_load(yaml.safe_dump(PHONE_MAP))
    data["orientation"] = {"auto": True}
    data["recording"]["files"] = [
        {"file": "TotalAcceleration.csv", "time": {"source": "time", "unit": "ns", "epoch": True},
         "channels": [{"source": s, "name": f"sensor_acc_{s}_m_s2", "unit": "m_s2"} for s in "xyz"]},
        data["recording"]["files"][2]]
    path = tmp_path / "bag.yaml"
    path.write_text(yaml.safe_dump(data))
    s = ingest.run(small_config(), [tmp_path / "rec"], tmp_path / "ds", channel_map=load_channel_map(path))
    assert len(s.ingested) == 1, s.rejected
    df, meta = read_run(tmp_path / "ds", s.ingested[0])
    np.testing.assert_allclose(meta["orientation_matrix"], R_true, atol=0.02)
    inner = df.iloc[200:-200]
    ti = inner["time_s"].to_numpy() - 8 * 3600.0
    far = (np.abs(ti - 30) > 1) & (np.abs(ti - 80) > 1)  # away from the FIR-smoothed steps
    np.testing.assert_allclose(inner["body_longitudinal_acc_m_s2"].to_numpy()[far],
                               np.interp(ti, t, a)[far], rtol=0, atol=0.1)
    assert abs(inner["body_vertical_acc_m_s2"].mean()) < 0.01  # gravity removed


def test_auto_orientation_is_refused_in_a_streamed_table_map(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"format": "table", "vehicle": "v", "time": {"source": "t", "unit": "s"},
                                    "speed": {"source": "v", "unit": "m_s"}, "orientation": {"auto": True},
                                    "channels": [{"source": "x", "name": "sensor_acc_x_m_s2", "unit": "m_s2"}]}))
    with pytest.raises(ChannelMapError, match="auto needs the whole record"):
        load_channel_map(path)
