"""Inputs between min_input_rate_Hz and 100 Hz: band-limited upsampling, bandwidth in the catalogue."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.adapters.upsample import lanczos_at, lanczos_kernel
from pipeline.bandwidth import BROADBAND_NEED_Hz, feature_needs, refuse_unsupported, unsupported_features
from pipeline.dataset import read_catalogue, read_run
from pipeline.feature_config import load_featurize_config
from pipeline.adapters.normalise import NormaliseConfig, StreamResampler, output_grid, resample_block
from test_ingest_support import small_config, write_map

CFG = NormaliseConfig()


def test_lanczos_kernel_interpolates_exactly_at_the_samples():
    k = lanczos_kernel(np.arange(-4, 5, dtype=float), 4)
    np.testing.assert_allclose(k, [0, 0, 0, 0, 1, 0, 0, 0, 0], rtol=0, atol=1e-15)  # sinc zeros at the integers
    xu = np.column_stack([np.full(50, 3.0), np.arange(50.0) ** 2])
    np.testing.assert_allclose(lanczos_at(xu, np.array([7.3, 20.5]), 4)[:, 0], 3.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lanczos_at(xu, np.array([10.0, 11.0]), 4)[:, 1], [100.0, 121.0], rtol=1e-14)


def test_band_limited_beats_linear_interpolation_below_the_bandwidth():
    """Two routes: Lanczos and straight lines on one 51.16 Hz sine at 15 Hz (below 0.8 x Nyquist)."""
    fs = 51.16
    t = np.arange(0, 4, 1 / fs)
    x = np.sin(2 * np.pi * 15.0 * t)[:, None]
    t_out = output_grid(t[0], t[-1], 100.0)
    y_bl, *_ = resample_block(t, x, t_out, fs, None, CFG.max_gap_s, t_origin=t[0], lobes=CFG.upsample_lobes)
    y_lin, *_ = resample_block(t, x, t_out, fs, None, CFG.max_gap_s, t_origin=t[0])
    inner = slice(30, -30)
    truth = np.sin(2 * np.pi * 15.0 * t_out[inner])
    err_bl = np.max(np.abs(y_bl[inner, 0] - truth))
    err_lin = np.max(np.abs(y_lin[inner, 0] - truth))
    assert err_lin > 0.3          # straight lines between samples 3.4 per period lose ~1/3 of the amplitude
    assert err_bl < 0.05          # Lanczos-4 keeps it within 5 %
    assert CFG.bandwidth_Hz(fs) == pytest.approx(0.8 * fs / 2)  # 20.46 Hz usable


def test_stream_resampler_upsampling_equals_one_shot():
    rng = np.random.default_rng(7)
    fs = 62.2
    t = 3.0 + np.cumsum(rng.uniform(0.8, 1.2, 2000) / fs)
    t = np.delete(t, np.r_[700:712])  # a long gap
    X = np.column_stack([np.sin(2 * np.pi * 5 * t), rng.standard_normal(len(t))])
    ref = resample_block(t, X, output_grid(t[0], t[-1], 100.0), fs, None, CFG.max_gap_s, t_origin=t[0],
                         lobes=CFG.upsample_lobes)
    sr = StreamResampler(fs, CFG, t_origin=t[0])
    pieces = [sr.push(t[a:b], X[a:b]) for a, b in zip(range(0, len(t), 97), range(97, len(t) + 97, 97))]
    pieces.append(sr.finish())
    got = np.concatenate([p[1] for p in pieces if p is not None])
    np.testing.assert_array_equal(got, ref[0])


def _low_rate_csv(path, fs, duration_s=8.0):
    t = np.arange(0, duration_s, 1 / fs)
    pd.DataFrame({"t": t * 1000.0, "v_kmh": np.full(len(t), 72.0),
                  "acc_bogie1_y": 0.1 * np.sin(2 * np.pi * 2.0 * t),
                  "gyro_bogie1_z": 0.5 * np.cos(2 * np.pi * 1.0 * t),
                  "adhesion": "dry"}).to_csv(path, index=False)


def test_a_51_Hz_logger_is_ingested_with_its_rate_and_bandwidth(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    path = tmp_path / "log_2026-12-01.csv"
    _low_rate_csv(path, 51.16)
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert row["input_rate_Hz"] == pytest.approx(51.16, rel=1e-6)
    bw = json.loads(row["bandwidth_Hz"])
    assert bw["bogie1_lateral_acc_m_s2"] == pytest.approx(0.8 * 51.16 / 2, abs=1e-3)
    assert set(bw) == {"distance_m", "speed_m_s", "bogie1_lateral_acc_m_s2", "bogie1_yaw_rate_rad_s"}
    df, _ = read_run(tmp_path / "ds", s.ingested[0])
    np.testing.assert_allclose(np.diff(df["time_s"]), 0.01, atol=1e-9)
    inner = slice(50, -50)
    t = df["time_s"].to_numpy()[inner]
    np.testing.assert_allclose(df["bogie1_lateral_acc_m_s2"].to_numpy()[inner],
                               0.1 * 9.80665 * np.sin(2 * np.pi * 2.0 * t), rtol=0, atol=5e-3 * 0.98)
    # (Lanczos-4 pass-band ripple: measured 0.3 % of the amplitude at 2 Hz / 51 Hz)


def test_rates_above_the_target_keep_the_filter_cut_off_as_bandwidth(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    path = tmp_path / "log_2026-12-01.csv"
    _low_rate_csv(path, 500.0, duration_s=2.0)
    ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    bw = json.loads(read_catalogue(tmp_path / "ds").iloc[0]["bandwidth_Hz"])
    assert set(bw.values()) == {40.0}  # anti_alias_cutoff_Hz


def test_unsupported_features_name_the_channel_and_both_bandwidths(vehicle):
    cfg = load_featurize_config()
    lk = vehicle.kinematic_wavelength_m
    full = {c: 40.0 for need in feature_needs(cfg, lk, 20.0) for c in need.channels}
    assert unsupported_features(cfg, lk, {"speed_m_s": 20.0, "bandwidth_Hz": json.dumps(full)}) == []
    assert unsupported_features(cfg, lk, {"speed_m_s": 20.0}) == []  # not recorded: full band (simulated runs)
    narrow = {**full, "bogie1_lateral_acc_m_s2": 2.5}
    got = {u.feature: u for u in unsupported_features(cfg, lk, {"speed_m_s": 20.0, "bandwidth_Hz": json.dumps(narrow)})}
    f_k = 20.0 / lk  # kinematic frequency V / L_k [Hz]
    # broadband features and the band power around f_k + 1 Hz are refused; S&G low-passed at 2 Hz is kept
    assert set(got) == {"sg__bogie1_lateral_acc_m_s2", "rms__bogie1_lateral_acc_m_s2",
                        "band_power__bogie1_lateral_acc_m_s2"}
    assert got["band_power__bogie1_lateral_acc_m_s2"].needed_Hz == pytest.approx(f_k + cfg.band_halfwidth_Hz)
    assert "2.5 Hz" in got["rms__bogie1_lateral_acc_m_s2"].reason
    # the full KBF set reads the wheelset gyros (features/kbf_model.py FULL_MEASUREMENTS)
    narrow = {**full, "ws2_yaw_rate_rad_s": 9.0}
    (kbf,) = unsupported_features(cfg, lk, {"speed_m_s": 20.0, "bandwidth_Hz": json.dumps(narrow)})
    assert kbf.feature == "kbf" and kbf.needed_Hz == BROADBAND_NEED_Hz and kbf.channel == "ws2_yaw_rate_rad_s"
    # the reference's bandwidth limits S&G too
    ref = {"run_id": "ref1", "bandwidth_Hz": json.dumps({"bogie1_yaw_rate_rad_s": 1.0})}
    got = {u.feature for u in unsupported_features(cfg, lk, {"speed_m_s": 20.0, "bandwidth_Hz": json.dumps(full)}, ref)}
    assert got == {"sg__bogie1_yaw_rate_rad_s", "sg__bogie1_yaw_rate_rad_s__lp2Hz"}


def test_refuse_unsupported_blanks_only_that_runs_columns(vehicle):
    cfg = load_featurize_config()
    lk = vehicle.kinematic_wavelength_m
    table = pd.DataFrame({"run_id": ["a", "a", "b"], "reference_run_id": ["", "", ""],
                          "rms__bogie1_lateral_acc_m_s2": [1.0, 2.0, 3.0],
                          "sg_magnitude__bogie1_lateral_acc_m_s2__lp2Hz": [4.0, 5.0, 6.0]})
    cat = pd.DataFrame({"run_id": ["a", "b"], "speed_m_s": [20.0, 20.0],
                        "bandwidth_Hz": [json.dumps({"bogie1_lateral_acc_m_s2": 5.0}), None]})
    out = refuse_unsupported(table, cat, cfg, lk)
    assert out["rms__bogie1_lateral_acc_m_s2"].isna().tolist() == [True, True, False]
    assert out["sg_magnitude__bogie1_lateral_acc_m_s2__lp2Hz"].tolist() == [4.0, 5.0, 6.0]
    assert table["rms__bogie1_lateral_acc_m_s2"].notna().all()  # input untouched
