"""pipeline.adapters.normalise: filter design, resampling, streaming equivalence, time order, distance."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import integrate, signal

from pipeline.adapters.base import TimeOrderError
from pipeline.adapters.normalise import (
    DistanceIntegrator, NormaliseConfig, StreamResampler, check_time_order, design_antialias, output_grid,
    resample_block, sort_dedupe,
)

CFG = NormaliseConfig()  # 100 Hz target, 40 Hz cut-off, 0.1 s max gap


def test_no_filter_at_or_below_the_target_rate():
    assert design_antialias(100.0, CFG) is None
    assert design_antialias(100.5, CFG) is None  # within the 1 % tolerance
    assert design_antialias(80.0, CFG) is None   # below: band-limited interpolation, no FIR


@pytest.mark.parametrize("fs", [200.0, 500.0, 1776.0])
def test_antialias_response(fs):
    h = design_antialias(fs, CFG)
    assert len(h) % 2 == 1
    np.testing.assert_allclose(h, h[::-1], rtol=0, atol=1e-15)  # linear phase: symmetric taps
    np.testing.assert_allclose(h.sum(), 1.0, rtol=0, atol=1e-12)  # unit DC gain (firwin scale=True)
    f, H = signal.freqz(h, worN=8192, fs=fs)
    gain = np.abs(H)
    assert np.all(np.abs(gain[f <= 10.0] - 1.0) < 0.01)     # pass band: <1 % ripple up to 10 Hz
    assert np.interp(40.0, f, gain) == pytest.approx(0.5, abs=0.02)  # firwin's cut-off is the -6 dB point
    assert np.all(gain[f >= 70.0] < 0.01)                    # what would alias onto 0-30 Hz is 40 dB down


def test_plain_interpolation_is_exact_on_a_straight_line(rng):
    t = np.sort(rng.uniform(0, 2, 300))
    X = np.column_stack([3.0 * t - 1.0, -2.0 * t])
    t_out = output_grid(t[0], t[-1], 100.0)
    Y, _, _, gap = resample_block(t, X, t_out, 150.0, None, 0.1)
    np.testing.assert_allclose(Y, np.column_stack([3.0 * t_out - 1.0, -2.0 * t_out]), rtol=0, atol=1e-12)
    assert not gap.any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stream_resampler_equals_one_shot(seed):
    rng = np.random.default_rng(seed)
    fs = 1776.0
    t = 5.0 + np.cumsum(rng.uniform(0.5, 1.5, 9000) / fs)  # jittered clock
    t = np.delete(t, np.r_[3000:3100, 6000:6400])            # a short (56 ms) and a long (225 ms) gap
    X = np.column_stack([np.sin(2 * np.pi * 3 * t), rng.standard_normal(len(t))])
    H = np.where(t < 7.0, 0.0, 2.0)[:, None]
    h = design_antialias(fs, CFG)
    t_out = output_grid(t[0], t[-1], 100.0)
    ref = resample_block(t, X, t_out, fs, h, CFG.max_gap_s, t_origin=t[0], H=H)
    sr = StreamResampler(fs, CFG, t_origin=t[0])
    pieces, edges = [], np.sort(rng.choice(np.arange(1, len(t)), 12, replace=False))
    for a, b in zip(np.r_[0, edges], np.r_[edges, len(t)]):
        out = sr.push(t[a:b], X[a:b], H[a:b])
        if out is not None:
            pieces.append(out)
    pieces.append(sr.finish())
    got = [np.concatenate([p[i] for p in pieces if p is not None]) for i in range(5)]
    np.testing.assert_array_equal(got[0], t_out)
    for g, r in zip(got[1:], ref):
        np.testing.assert_array_equal(g, r)
    assert got[4].sum() > 10 and got[3].sum() > 0  # the long gap is flagged, the short one interpolated


def test_time_order_errors_name_the_row():
    check_time_order(np.array([0.0, 0.1, 0.2]), None, 0, "f.csv")
    with pytest.raises(TimeOrderError, match=r"f\.csv: column 'time_s': time goes backwards at data row 3"):
        check_time_order(np.array([0.0, 0.2, 0.1]), None, 0, "f.csv")
    with pytest.raises(TimeOrderError, match=r"repeats at data row 11"):  # across a chunk boundary
        check_time_order(np.array([0.5, 0.6]), 0.5, 10, "f.csv")


def test_sort_dedupe():
    df = pd.DataFrame({"time_s": [0.2, 0.1, 0.1, 0.3], "x": [2.0, 1.0, 1.0, 3.0]})
    out, n = sort_dedupe(df)
    assert n == 1 and out["time_s"].tolist() == [0.1, 0.2, 0.3] and out["x"].tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(TimeOrderError, match="repeats with different values"):
        sort_dedupe(pd.DataFrame({"time_s": [0.1, 0.1], "x": [1.0, 2.0]}))


def test_distance_integrator_chunked_equals_cumulative_trapezoid(rng):
    v = 20.0 + rng.standard_normal(1000)
    ref = integrate.cumulative_trapezoid(v, dx=0.01, initial=0.0)
    integ = DistanceIntegrator(100.0)
    got = np.concatenate([integ(v[a:b]) for a, b in [(0, 1), (1, 400), (400, 1000)]])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-9)
