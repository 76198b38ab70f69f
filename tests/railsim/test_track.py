"""Tests of railsim.track: ERRI B176 spectrum, realisations, interpolation, degradation."""

import numpy as np
import pytest
from scipy.integrate import quad

from railsim.track import (
    B176_HIGH_A,
    B176_LOW_A,
    OMEGA_C,
    OMEGA_R,
    TrackAlignment,
    TrackSpec,
    b176_alignment_psd,
    band_rms_m,
    degrade_alignment,
    from_measured,
    generate_alignment,
)


def _psd_band_rms(A_a, lo_m, hi_m):
    return np.sqrt(quad(b176_alignment_psd, 2 * np.pi / hi_m, 2 * np.pi / lo_m, args=(A_a,),
                        epsabs=0, epsrel=1e-10)[0])


def test_psd_closed_form_values():
    # S(0) = A_a / Omega_r^2; S(Omega_c) = A_a / (2 (Omega_c^2 + Omega_r^2))  (from the formula, ERRI B176)
    assert b176_alignment_psd(0.0, B176_LOW_A) == pytest.approx(B176_LOW_A / OMEGA_R**2, rel=1e-14)
    assert b176_alignment_psd(OMEGA_C, B176_HIGH_A) == pytest.approx(
        B176_HIGH_A / (2 * (OMEGA_C**2 + OMEGA_R**2)), rel=1e-14)
    # analytic variance over all Omega: A_a pi Omega_c / (2 Omega_r (Omega_r + Omega_c)) (partial fractions)
    total = quad(b176_alignment_psd, 0, np.inf, args=(B176_LOW_A,), epsrel=1e-10, limit=200)[0]
    assert total == pytest.approx(B176_LOW_A * np.pi * OMEGA_C / (2 * OMEGA_R * (OMEGA_R + OMEGA_C)), rel=1e-8)


def test_low_interference_band_rms_two_routes():
    # ERRI B176: low interference ~1.4 mm RMS over 3-70 m wavelengths.
    # route 1: integral of the PSD; route 2: periodogram of a long seeded realisation
    expected = _psd_band_rms(B176_LOW_A, 3.0, 70.0)
    assert expected == pytest.approx(1.4e-3, rel=0.03)
    track = generate_alignment(np.random.default_rng(3), 40_000.0, dx_m=0.5)
    assert band_rms_m(track, 3.0, 70.0) == pytest.approx(expected, rel=0.01)
    # the whole 2-150 m band, and the high-interference level scaling as sqrt(A_a)
    assert track.alignment_m.std() == pytest.approx(_psd_band_rms(B176_LOW_A, 2.0, 150.0), rel=0.01)
    high = generate_alignment(np.random.default_rng(3), 40_000.0, dx_m=0.5, interference="high")
    np.testing.assert_allclose(high.alignment_m, track.alignment_m * np.sqrt(B176_HIGH_A / B176_LOW_A),
                               rtol=1e-12, atol=1e-15)


def test_scale_amplitude_factor_and_determinism():
    full = generate_alignment(np.random.default_rng(5), 3000.0)
    half = generate_alignment(np.random.default_rng(5), 3000.0, scale=0.5)
    cal = generate_alignment(np.random.default_rng(5), 3000.0, scale=0.5, amplitude_factor=0.8)
    again = generate_alignment(np.random.default_rng(5), 3000.0)
    other = generate_alignment(np.random.default_rng(6), 3000.0)
    np.testing.assert_allclose(half.alignment_m, 0.5 * full.alignment_m, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(cal.alignment_m, 0.4 * full.alignment_m, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(again.alignment_m, full.alignment_m)
    assert np.corrcoef(other.alignment_m, full.alignment_m)[0, 1] < 0.2
    assert full.distance_m[0] == 0.0 and full.distance_m[-1] >= 3000.0
    assert full.dx_m == pytest.approx(0.25, rel=1e-12)


def test_band_limits_respected():
    track = generate_alignment(np.random.default_rng(8), 6000.0, wavelength_min_m=5.0, wavelength_max_m=50.0)
    assert band_rms_m(track, 1.0, 4.9) < 1e-6 * band_rms_m(track, 5.0, 50.0)
    assert band_rms_m(track, 51.0, 3000.0) < 1e-6 * band_rms_m(track, 5.0, 50.0)


def test_at_interpolates_and_checks_bounds():
    x = np.arange(5) * 0.5
    tr = TrackAlignment(distance_m=x, alignment_m=np.array([0.0, 1.0, 3.0, 2.0, 2.0]))
    q = np.array([[0.0, 0.25, 0.75], [1.9, 2.0, 1.0]])
    np.testing.assert_allclose(tr.at(q), np.interp(q, x, tr.alignment_m), rtol=1e-14)
    with pytest.raises(ValueError, match="outside the track"):
        tr.at([2.5])
    np.testing.assert_allclose(tr.at([-1.0, 9.0], outside="clamp"), [0.0, 2.0], rtol=0)
    # random points on a realisation against np.interp
    big = generate_alignment(np.random.default_rng(9), 500.0)
    pts = np.random.default_rng(10).uniform(0, 500.0, (4, 64))
    np.testing.assert_allclose(big.at(pts), np.interp(pts, big.distance_m, big.alignment_m),
                               rtol=1e-12, atol=1e-15)


def test_degrade_keeps_rms_and_changes_a_little():
    track = generate_alignment(np.random.default_rng(12), 20_000.0, dx_m=0.5)
    d1 = degrade_alignment(track, np.random.default_rng(13), 0.05)
    d1b = degrade_alignment(track, np.random.default_rng(13), 0.05)
    np.testing.assert_array_equal(d1.alignment_m, d1b.alignment_m)
    rms0 = track.alignment_m.std()
    assert d1.alignment_m.std() == pytest.approx(rms0, rel=0.01)
    # the change is ~ fraction x RMS, and the correlation ~ sqrt(1 - f^2)
    assert (d1.alignment_m - track.alignment_m).std() == pytest.approx(0.05 * rms0, rel=0.1)
    assert np.corrcoef(d1.alignment_m, track.alignment_m)[0, 1] == pytest.approx(np.sqrt(1 - 0.05**2), abs=2e-4)
    assert degrade_alignment(track, np.random.default_rng(1), 0.0) is track
    with pytest.raises(ValueError, match="fraction"):
        degrade_alignment(track, np.random.default_rng(1), 1.5)


def test_from_measured_validates_and_resamples():
    x = np.array([0.0, 0.5, 1.0, 1.5])
    tr = from_measured(x, [0.0, 1.0, 0.0, -1.0])
    np.testing.assert_array_equal(tr.distance_m, x)
    with pytest.raises(ValueError, match=r"strictly increasing; distance_m\[2\]"):
        from_measured([0.0, 1.0, 1.0, 2.0], [0, 0, 0, 0])
    with pytest.raises(ValueError, match="equal length"):
        from_measured([0.0, 1.0], [0.0])
    with pytest.raises(ValueError, match="finite"):
        from_measured([0.0, 1.0], [0.0, np.nan])
    uneven = from_measured([0.0, 1.0, 1.5, 3.0], [0.0, 1.0, 1.5, 3.0])  # a straight line survives resampling
    np.testing.assert_allclose(uneven.alignment_m, uneven.distance_m, rtol=1e-14)
    with pytest.raises(ValueError, match="uniform"):
        TrackAlignment(distance_m=np.array([0.0, 1.0, 3.0]), alignment_m=np.zeros(3))


def test_track_config_builds(tmp_path):
    from pipeline.config import CONFIG_DIR, ConfigError, build_dataclass, read_yaml

    spec = build_dataclass(TrackSpec, read_yaml(CONFIG_DIR / "track.yaml"), "track.yaml")
    assert spec.interference == "low" and spec.wavelength_min_m == 2.0 and spec.wavelength_max_m == 150.0
    tr = spec.generate(np.random.default_rng(1), 100.0)
    assert tr.length_m >= 100.0 + spec.margin_m
    with pytest.raises(ConfigError, match="interference"):
        build_dataclass(TrackSpec, {"interference": "medium"}, "track.yaml")
    with pytest.raises(ValueError, match="dx_m"):
        generate_alignment(np.random.default_rng(1), 100.0, dx_m=1.0)


def test_track_stack_equals_each_tracks_own_interpolation():
    """Two routes: one batched TrackStack.at call against TrackAlignment.at run by run (exact)."""
    from railsim.track import TrackStack

    tracks = [generate_alignment(np.random.default_rng(s), L, dx_m=0.25) for s, L in ((1, 300.0), (2, 520.0), (3, 410.0))]
    tracks[1] = degrade_alignment(tracks[1], np.random.default_rng(9), 0.05)
    x = np.random.default_rng(4).uniform(0.0, 300.0, size=(50, 4, 3))
    got = TrackStack(tracks).at(x)
    for r, t in enumerate(tracks):
        np.testing.assert_array_equal(got[..., r], t.at(x[..., r]))
    with pytest.raises(ValueError, match="run 0"):
        TrackStack(tracks).at(np.full((1, 3), 400.0))
