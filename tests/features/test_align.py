"""Alignment: distance resampling, lag recovery, and the paper's Fig. 7 effect on band-limited noise."""

import numpy as np
import pytest
import scipy.signal as ssig

from features.align import align_by_distance, estimate_lag, windowed_aligned, windowed_lags
from features.sprague_geers import windowed

FS_HZ = 100.0


def band_noise(rng, n, lo_Hz=0.5, hi_Hz=8.0):
    sos = ssig.butter(4, [lo_Hz, hi_Hz], btype="band", fs=FS_HZ, output="sos")
    return ssig.sosfilt(sos, rng.standard_normal(n))


def test_align_by_distance_reproduces_a_linear_field_and_marks_outside_nan():
    d_ref = np.linspace(0.0, 100.0, 1001)
    ref = np.column_stack([3.0 * d_ref + 1.0, -d_ref])
    d_cur = np.array([-1.0, 0.0, 12.345, 99.99, 100.5])
    out = align_by_distance(d_ref, ref, d_cur)
    assert out.shape == (5, 2)
    np.testing.assert_allclose(out[1:4, 0], 3.0 * d_cur[1:4] + 1.0, rtol=1e-12)  # exact for a linear field
    np.testing.assert_allclose(out[1:4, 1], -d_cur[1:4], rtol=1e-12)
    assert np.isnan(out[0]).all() and np.isnan(out[4]).all()


def test_align_by_distance_rejects_non_increasing_reference():
    with pytest.raises(ValueError, match="strictly increasing"):
        align_by_distance([0.0, 1.0, 1.0], [1.0, 2.0, 3.0], [0.5])
    with pytest.raises(ValueError, match="rows"):
        align_by_distance([0.0, 1.0, 2.0], [1.0, 2.0], [0.5])


def test_distance_alignment_undoes_a_speed_difference(rng):
    # same track signal x(s) sampled by two runs at different speeds: resampling by distance matches them
    wavelengths_m = np.array([10.0, 17.0, 31.0, 80.0])
    phases = rng.uniform(0, 2 * np.pi, 4)

    def field(s):
        return np.sum(np.sin(2 * np.pi * s[:, None] / wavelengths_m + phases), axis=1)

    d_ref = np.arange(0, 1900.0, 55.6 / FS_HZ)
    d_cur = np.arange(3.0, 1800.0, 50.0 / FS_HZ)
    aligned = align_by_distance(d_ref, field(d_ref), d_cur)
    # linear interpolation error bound h^2/8 max|f''| = (0.556 m)^2 / 8 x sum (2 pi / lambda)^2 = 0.0224
    bound = 0.556**2 / 8 * np.sum((2 * np.pi / wavelengths_m) ** 2)
    np.testing.assert_allclose(aligned, field(d_cur), rtol=0, atol=bound)
    assert np.max(np.abs(aligned - field(d_cur))) > 0.3 * bound  # the bound is tight, not vacuous


@pytest.mark.parametrize("delay", [0, 10, 37, -23, 100])
def test_known_shift_is_recovered(rng, delay):
    base = band_noise(rng, 8000)
    m = base[300:300 + 6000]
    c = 0.6 * base[300 - delay:300 - delay + 6000] + 0.05 * rng.standard_normal(6000)
    assert estimate_lag(m, c, 150) == delay
    lags = windowed_lags(m, c, 500, 250, 150)
    assert np.all(lags == delay)


def test_subsample_lag_of_a_fractional_delay(rng):
    # fractional delay of 0.3 samples by Fourier shift of a band-limited record
    m = band_noise(rng, 8192)
    f = np.fft.rfftfreq(m.size)
    c = np.fft.irfft(np.fft.rfft(m) * np.exp(-2j * np.pi * f * 12.3), m.size)
    assert estimate_lag(m, c, 50, subsample=True) == pytest.approx(12.3, abs=0.05)


def test_fig7_effect_of_misalignment_and_its_correction(rng):
    # paper Fig. 7: the reference delayed by 0 s, 0.1 s, 1 s. Current = 0.7 x reference (true M = -0.3).
    base = band_noise(rng, 7000)
    m = base[300:300 + 6000]
    results = {}
    for delay_s in (0.0, 0.1, 1.0):
        d = int(round(delay_s * FS_HZ))
        c = 0.7 * base[300 - d:300 - d + 6000]
        raw = windowed(m, c, 500, 100)
        fixed, lags = windowed_aligned(m, c, 500, 100, 150)
        results[delay_s] = (raw, fixed, lags)
        assert np.all(lags == d)
        ok = np.isfinite(fixed.magnitude)  # windows whose shifted reference starts before t = 0 are NaN
        assert np.sum(~ok) == int(np.ceil(d / 100))
        np.testing.assert_allclose(fixed.magnitude[ok], -0.3, atol=1e-9)   # corrected: exact
        np.testing.assert_allclose(fixed.phase[ok], 0.0, atol=1e-6)
    # without correction: the magnitude keeps its mean (energy is delay-invariant) but scatters,
    # and the phase error jumps to about 0.5 (decorrelated) already at 0.1 s
    spread = {k: np.std(v[0].magnitude) for k, v in results.items()}
    assert spread[0.0] < 1e-12 < spread[0.1] < spread[1.0]
    assert abs(np.mean(results[1.0][0].magnitude) + 0.3) < 0.05
    assert np.mean(results[0.1][0].phase) > 0.3 and np.mean(results[1.0][0].phase) > 0.3


def test_windowed_aligned_marks_windows_whose_shift_leaves_the_record(rng):
    base = band_noise(rng, 3000)
    m = base[100:2100]
    c = base[100 - 50:2100 - 50]  # c late by 50: the first window needs m before the start
    res, lags = windowed_aligned(m, c, 200, 200, 80)
    assert np.isnan(res.magnitude[0])
    np.testing.assert_allclose(res.phase[1:], 0.0, atol=1e-6)


def test_windowed_aligned_with_given_lags_equals_estimated(rng):
    # Two routes to one answer: passing the lags windowed_lags finds gives the same S&G.
    from features.align import windowed_aligned, windowed_lags

    n, shift = 4000, 7
    base = np.convolve(rng.standard_normal(n + 200), np.ones(5) / 5, mode="same")
    m, c = base[100:100 + n], 0.8 * base[100 - shift:100 - shift + n]
    lags = windowed_lags(m, c, 500, 100, 20)
    res_est, lags_est = windowed_aligned(m, c, 500, 100, 20)
    res_given, lags_given = windowed_aligned(m, c, 500, 100, 20, lags=lags)
    np.testing.assert_array_equal(lags_est, lags_given)
    for a, b in zip(res_est, res_given):
        np.testing.assert_allclose(a, b, rtol=0, atol=0, equal_nan=True)
    # c is m delayed by `shift` samples and scaled by 0.8: M = -0.2, P = 0 where the shift fits.
    inner = np.isfinite(res_given.magnitude)
    np.testing.assert_allclose(res_given.magnitude[inner], -0.2, atol=1e-9)
    with pytest.raises(ValueError, match="one value per window"):
        windowed_aligned(m, c, 500, 100, 20, lags=lags[:-1])
