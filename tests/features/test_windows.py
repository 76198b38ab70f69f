"""Window statistics: direct per-window routes, closed forms, and the eq.-4 creep coefficient."""

import numpy as np
import pytest

from features.windows import (band_power, creep_coefficient, frames, kinematic_frequency_Hz, lowpass,
                              window_labels, window_mean, window_rms, window_starts)


def test_frames_and_starts_follow_the_window_convention():
    x = np.arange(23.0)
    f = frames(x, 5, 4)
    np.testing.assert_array_equal(window_starts(23, 5, 4), [0, 4, 8, 12, 16])
    np.testing.assert_array_equal(f[:, 0], [0, 4, 8, 12, 16])
    np.testing.assert_array_equal(f[-1], [16, 17, 18, 19, 20])


def test_mean_and_rms_against_direct_per_window(rng):
    x = 50.0 + rng.standard_normal(10_007)
    f = frames(x, 300, 70)
    np.testing.assert_allclose(window_mean(x, 300, 70), f.mean(axis=1), rtol=1e-12)
    np.testing.assert_allclose(window_rms(x, 300, 70), np.sqrt((f**2).mean(axis=1)), rtol=1e-12)
    np.testing.assert_allclose(window_rms(x, 300, 70, remove_mean=True), f.std(axis=1), rtol=1e-9)


def test_nan_only_hits_its_windows(rng):
    x = rng.standard_normal(1000)
    x[555] = np.nan
    r = window_rms(x, 100, 50)
    starts = window_starts(1000, 100, 50)
    hit = (starts <= 555) & (555 < starts + 100)
    assert np.isnan(r[hit]).all() and np.isfinite(r[~hit]).all()


def test_kinematic_frequency_at_200_kmh(vehicle):
    # docs/design.md 3.8: Klingel wavelength 10.16 m; 200 km/h / 10.16 m = 5.47 Hz ("about 5.5 Hz")
    assert vehicle.kinematic_wavelength_m == pytest.approx(10.16, abs=0.01)
    assert kinematic_frequency_Hz(200 / 3.6, vehicle.kinematic_wavelength_m) == pytest.approx(5.47, abs=0.01)


def test_band_power_of_a_sine_and_parseval(rng):
    fs, n = 100.0, 5000
    t = np.arange(n) / fs
    a = 0.8
    x = a * np.sin(2 * np.pi * 5.5 * t) + 0.3 * np.sin(2 * np.pi * 20.0 * t)
    p = band_power(x, 500, 250, fs, 4.5, 6.5)
    np.testing.assert_allclose(p, a * a / 2, rtol=0.01)  # closed form: mean square a^2 / 2 of the in-band sine
    # whole band: Hann-tapered periodogram of white noise averages its variance (Parseval up to the taper)
    w = rng.standard_normal(200_000)
    full = band_power(w, 1000, 1000, fs, 0.0, fs / 2)
    assert np.mean(full) == pytest.approx(1.0, rel=0.02)
    np.testing.assert_allclose(band_power(x, 500, 250, fs, -1.0, 1.0), band_power(x, 500, 250, fs, 0.0, 1.0))
    with pytest.raises(ValueError, match="band"):
        band_power(x, 500, 250, fs, 6.0, 60.0)


def test_lowpass_is_zero_phase_and_rejects_nan():
    fs = 100.0
    t = np.arange(4000) / fs
    slow = np.sin(2 * np.pi * 0.5 * t)
    y = lowpass(slow + 0.5 * np.sin(2 * np.pi * 10 * t), fs, 2.0)
    # in the middle (away from edge transients): the 0.5 Hz part passes with no lag, 10 Hz is gone
    np.testing.assert_allclose(y[500:-500], slow[500:-500], atol=2e-3)
    with pytest.raises(ValueError, match="non-finite"):
        lowpass(np.array([1.0, np.nan] * 50), fs, 2.0)


def test_window_labels_majority_fraction_and_ties():
    lab = np.array([0] * 60 + [3] * 40 + [3] * 50 + [1] * 50, dtype=np.int8)
    label, frac = window_labels(lab, 100, 50)
    np.testing.assert_array_equal(label, [0, 3, 1])  # last window: 50 x level 3, 50 x level 1: tie -> 1
    np.testing.assert_allclose(frac, [0.6, 0.9, 0.5], rtol=1e-12)
    tie, _ = window_labels(np.array([2, 2, 1, 1]), 4, 4)
    assert tie[0] == 1  # ties go to the lowest level
    with pytest.raises(ValueError, match="integers"):
        window_labels(np.array([0.5, 1.0]), 2, 1)


def test_creep_coefficient_recovers_f11_from_eq4(rng, vehicle):
    # synthetic eq. 4 with known f11 per half (dry then very low), plus moment noise and a bias
    n, V = 6000, 200 / 3.6
    t = np.arange(n) / 100.0
    y = 1e-3 * np.sin(2 * np.pi * 5.5 * t) + 3e-4 * rng.standard_normal(n)
    yt = 5e-4 * np.sin(2 * np.pi * 1.1 * t)
    dpsi = 2e-3 * np.cos(2 * np.pi * 5.5 * t + 0.3) + 5e-4 * rng.standard_normal(n)
    f11 = np.where(t < 30.0, 5.77e6, 0.339e6)  # paper sec. III-A: dry / very low
    l, lam, r0 = vehicle.contact_semi_distance_m, vehicle.conicity, vehicle.wheel_radius_m
    M = -2 * f11 * l * (lam * (y - yt) / r0 + l * dpsi / V) + 20.0 * rng.standard_normal(n) + 150.0
    est = creep_coefficient(M, y, dpsi, V, 500, 500, conicity=lam, wheel_radius_m=r0,
                            contact_semi_distance_m=l, track_alignment_m=yt)
    np.testing.assert_allclose(est[:6], 5.77e6, rtol=0.01)
    np.testing.assert_allclose(est[6:], 0.339e6, rtol=0.05)
    with pytest.raises(ValueError, match="speed_m_s must be positive"):
        creep_coefficient(M, y, dpsi, 0.0, 500, 500, conicity=lam, wheel_radius_m=r0, contact_semi_distance_m=l)
