"""Tests of railsim.sensors: noise densities, bias, anti-alias filter and decimation."""

import numpy as np
import pytest
from scipy import signal

from railsim.sensors import (
    SensorSpec,
    SensorSuite,
    StreamingAntiAlias,
    anti_alias_decimate,
    butterworth_sos,
    decimation_factor,
    filtered_noise,
    kind_of_channel,
    measure,
    sosfilt_zi,
)

ENBW_BUTTER4 = (np.pi / 8) / np.sin(np.pi / 8)  # equivalent noise bandwidth / f_c of a 4th-order Butterworth


@pytest.fixture(scope="module")
def suite():
    from pipeline.config import CONFIG_DIR, build_dataclass, read_yaml

    return build_dataclass(SensorSuite, read_yaml(CONFIG_DIR / "sensors.yaml"), "sensors.yaml")


def _tone_amplitude(y, f_Hz, fs_Hz):
    t = np.arange(y.shape[-1]) / fs_Hz
    basis = np.stack([np.cos(2 * np.pi * f_Hz * t), np.sin(2 * np.pi * f_Hz * t)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return np.hypot(*coef)


@pytest.mark.parametrize("fs_in", [1000.0, 2000.0])
def test_filtered_noise_level_is_rate_independent(suite, fs_in):
    # configs/sensors.yaml: density x sqrt(bandwidth): ~0.0064 m/s^2 (0.001 m/s^2/sqrt(Hz)) and
    # ~0.045 deg/s (0.007 deg/s/sqrt(Hz)) after the 40 Hz filter, within 10 %, at either input rate
    n_runs, duration_s = 16, 25.0
    n = int(duration_s * fs_in)
    t = np.arange(n) / fs_in
    truth = {"bogie1_lateral_acc_m_s2": np.sin(2 * np.pi * 1.5 * t) * np.ones((n_runs, 1)),
             "bogie1_yaw_rate_rad_s": 3e-3 * np.cos(2 * np.pi * 0.7 * t) * np.ones((n_runs, 1))}
    kinds = {k: kind_of_channel(k) for k in truth}
    measured, true = measure(truth, kinds, suite, fs_in, np.random.default_rng(42))
    for name, kind in kinds.items():
        err = measured[name] - true[name]
        err = err - err.mean(axis=-1, keepdims=True)  # the per-run bias
        rms = np.sqrt(np.mean(err[:, 100:] ** 2))     # after the first second
        assert rms == pytest.approx(suite[kind].noise_density * np.sqrt(40.0), rel=0.10)
        assert rms == pytest.approx(suite[kind].noise_density * np.sqrt(ENBW_BUTTER4 * 40.0), rel=0.03)
    acc_rms = np.sqrt(np.mean((measured["bogie1_lateral_acc_m_s2"] - true["bogie1_lateral_acc_m_s2"]
                               - (measured["bogie1_lateral_acc_m_s2"] - true["bogie1_lateral_acc_m_s2"])
                               .mean(axis=-1, keepdims=True)) ** 2))
    assert acc_rms == pytest.approx(0.007, rel=0.15)  # configs/sensors.yaml "roughly 0.007 m/s^2"


def test_bias_is_constant_per_run_with_configured_spread():
    spec = SensorSpec(noise_density=0.0, bias_std=0.5)
    suite = SensorSuite(spec, spec, spec, spec, spec)
    n_runs = 4000
    x = np.sin(np.linspace(0, 20, 200))[None] * np.ones((n_runs, 1))
    measured, true = measure({"ws1_yaw_rad": x}, {"ws1_yaw_rad": "yaw"}, suite, 1000.0, np.random.default_rng(1))
    diff = measured["ws1_yaw_rad"] - true["ws1_yaw_rad"]
    # linear filter started in steady state: the bias passes through exactly, from the first sample
    np.testing.assert_allclose(diff, diff[:, :1] * np.ones_like(diff), rtol=1e-10, atol=1e-12)
    assert diff[:, 0].std() == pytest.approx(0.5, rel=0.05)
    assert abs(diff[:, 0].mean()) < 4 * 0.5 / np.sqrt(n_runs)


def test_decimation_factor_and_shape():
    x = np.random.default_rng(2).standard_normal((3, 4, 1001))
    y = anti_alias_decimate(x, 1000.0, 100.0)
    assert y.shape == (3, 4, 101)
    # a batch axis elsewhere gives the same numbers
    y2 = anti_alias_decimate(np.moveaxis(x, -1, 1), 1000.0, 100.0, axis=1)
    np.testing.assert_allclose(np.moveaxis(y2, 1, -1), y, rtol=1e-13, atol=1e-15)
    assert decimation_factor(2000.0, 100.0) == 20
    with pytest.raises(ValueError, match="not an integer"):
        anti_alias_decimate(x, 1000.0, 300.0)
    with pytest.raises(ValueError, match="Nyquist"):
        anti_alias_decimate(x, 1000.0, 50.0, cutoff_Hz=40.0)


def test_filter_gain_pass_and_stop_band():
    fs_in, fs_out = 1000.0, 100.0
    t = np.arange(int(20 * fs_in)) / fs_in
    # 2 Hz passes with < 1 % gain error (|H| = 1/sqrt(1 + (2/40)^8) = 1 - 2e-11)
    y = anti_alias_decimate(np.sin(2 * np.pi * 2.0 * t), fs_in, fs_out)
    assert _tone_amplitude(y[200:], 2.0, fs_out) == pytest.approx(1.0, abs=0.01)
    # 80 Hz (it would alias to 20 Hz): the digital filter's response (sosfreqz, second route), and the
    # analogue Butterworth |H| = 1/sqrt(1 + 2^8) = 0.0624 within 10 % (bilinear warping above f_c)
    y = anti_alias_decimate(np.sin(2 * np.pi * 80.0 * t), fs_in, fs_out)
    gain = _tone_amplitude(y[200:], 20.0, fs_out)
    _, h = signal.sosfreqz(butterworth_sos(fs_in, 40.0), worN=[80.0], fs=fs_in)
    assert gain == pytest.approx(abs(h[0]), rel=0.01)
    assert gain == pytest.approx(1 / np.sqrt(1 + 2.0**8), rel=0.10)
    # a constant passes unchanged from the first sample (steady-state initial condition)
    np.testing.assert_allclose(anti_alias_decimate(np.full((2, 500), 3.5), fs_in, fs_out), 3.5, rtol=1e-12)


def test_measure_deterministic_order_independent(suite):
    rng_truth = np.random.default_rng(3)
    truth = {"ws1_lateral_disp_m": rng_truth.standard_normal((2, 1000)) * 1e-3,
             "body_lateral_acc_m_s2": rng_truth.standard_normal((2, 1000)) * 0.1}
    kinds = {k: kind_of_channel(k) for k in truth}
    m1, t1 = measure(truth, kinds, suite, 1000.0, np.random.default_rng(9))
    m2, t2 = measure(dict(reversed(truth.items())), kinds, suite, 1000.0, np.random.default_rng(9))
    for k in truth:
        np.testing.assert_array_equal(m1[k], m2[k])
        np.testing.assert_array_equal(t1[k], t2[k])
    # quantisation: the accelerometer output sits on its LSB grid
    lsb = suite.acc.quantisation
    np.testing.assert_allclose(np.round(m1["body_lateral_acc_m_s2"] / lsb) * lsb, m1["body_lateral_acc_m_s2"],
                               rtol=0, atol=1e-12)


def test_kinds_and_bad_input(suite):
    assert [kind_of_channel(c) for c in ("bogie1_lateral_acc_m_s2", "ws2_yaw_rate_rad_s", "ws3_lateral_vel_m_s",
                                         "bogie2_yaw_rad", "body_lateral_disp_m")] == \
        ["acc", "gyro", "vel", "yaw", "disp"]
    with pytest.raises(ValueError, match="unit suffix"):
        kind_of_channel("temperature_C")
    x = {"a_m": np.zeros((1, 100))}
    with pytest.raises(ValueError, match="no kind for"):
        measure(x, {}, suite, 1000.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown kind"):
        measure(x, {"a_m": "lidar"}, suite, 1000.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="finite"):
        measure({"a_m": np.full((1, 100), np.nan)}, {"a_m": "disp"}, suite, 1000.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="noise_density"):
        SensorSpec(noise_density=-1.0)
    with pytest.raises(KeyError, match="unknown sensor kind"):
        suite["lidar"]


@pytest.mark.parametrize("chunk", [1000, 337, 7])
def test_streaming_filter_equals_one_shot(rng, chunk):
    """Two routes: the filter fed chunk by chunk (any chunk length) against anti_alias_decimate on the whole record."""
    x = rng.normal(size=(2503, 3, 2)).cumsum(axis=0)  # (time, channels, runs), not settled at the start
    whole = anti_alias_decimate(x, 1000.0, 100.0, 40.0, axis=0)
    stream = StreamingAntiAlias(1000.0, 100.0, 40.0)
    out = np.full_like(whole, np.nan)
    for c0 in range(0, len(x), chunk):
        k0, picked = stream.push(x[c0:c0 + chunk])
        out[k0:k0 + len(picked)] = picked
    np.testing.assert_allclose(out, whole, rtol=1e-12, atol=1e-12 * np.abs(whole).max())


def test_filtered_noise_is_measure_of_zero_truth(suite):
    """Two routes: filtered_noise alone against measure() of an all-zero truth with the same seed."""
    kinds = {"b_acc_m_s2": "acc", "a_rate_rad_s": "gyro", "c_disp_m": "disp"}
    n_in = 1234
    noise = filtered_noise(kinds, suite, 1000.0, np.random.default_rng(9), n_in)
    unquantised = SensorSuite(*(SensorSpec(suite[k].noise_density, suite[k].bias_std) for k in
                                ("acc", "gyro", "disp", "vel", "yaw")))
    measured, _ = measure({k: np.zeros((1, n_in)) for k in kinds}, kinds, unquantised, 1000.0,
                          np.random.default_rng(9))
    for name in kinds:
        assert noise[name].shape == (-(-n_in // 10),)
        assert np.std(noise[name]) > 0
        np.testing.assert_allclose(noise[name], measured[name][0], rtol=1e-12,
                                   atol=1e-12 * np.abs(measured[name]).max())


@pytest.mark.parametrize("fs_in, cutoff, order", [(1000.0, 40.0, 4), (500.0, 40.0, 4), (1000.0, 10.0, 6),
                                                  (200.0, 90.0, 8), (1000.0, 40.0, 2)])
def test_butterworth_sos_formula_equals_scipy_butter(fs_in, cutoff, order):
    """Two routes: the hand-computed design (no scipy.signal import on the CLI path, issue 11) and scipy's."""
    ours = butterworth_sos(fs_in, cutoff, order)
    ref = signal.butter(order, cutoff, btype="low", fs=fs_in, output="sos")
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)  # same sections, same order, same gain split
    np.testing.assert_allclose(sosfilt_zi(ours), signal.sosfilt_zi(ref), rtol=0, atol=1e-12)
    # invariant: unit gain at DC, 1/sqrt(2) at the corner (|H|^2 = 1 / (1 + (f / f_c)^2N))
    _, h = signal.sosfreqz(ours, worN=[0.0, cutoff], fs=fs_in)
    np.testing.assert_allclose(np.abs(h), [1.0, 1.0 / np.sqrt(2.0)], rtol=1e-9)


def test_butterworth_sos_bad_order():
    with pytest.raises(ValueError, match="order"):
        butterworth_sos(1000.0, 40.0, 3)


def test_anti_alias_decimate_equals_scipy_sosfilt(rng):
    """Two routes: the block state-space filter against scipy.signal.sosfilt started in the same steady state."""
    x = rng.standard_normal((3, 2, 4000))
    sos = signal.butter(4, 40.0, fs=1000.0, output="sos")
    zi = signal.sosfilt_zi(sos)[:, None, None, :] * x[..., 0][None, ..., None]
    ref = signal.sosfilt(sos, x, axis=-1, zi=zi)[0][..., ::10]
    np.testing.assert_allclose(anti_alias_decimate(x, 1000.0, 100.0), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_in", [1, 63, 64, 65, 1234])
def test_filtered_noise_one_fill_is_bit_identical_to_per_channel_draws(suite, n_in):
    """Two routes: one standard_normal fill scaled per channel (the fast path) against the channel-by-channel
    draws of measure() (railsim.sensors._filtered_noise_reference), bit for bit, and the same generator
    state afterwards (so the draws that follow in a run are unchanged too). n_in around the 64-sample
    transposition block."""
    from railsim.sensors import _filtered_noise_reference

    kinds = {"b_acc_m_s2": "acc", "a_rate_rad_s": "gyro", "c_disp_m": "disp"}
    assert all(suite[k].bias_std > 0 and suite[k].noise_density > 0 for k in kinds.values())
    rng_fast, rng_ref = np.random.default_rng(21), np.random.default_rng(21)
    fast = filtered_noise(kinds, suite, 1000.0, rng_fast, n_in)
    ref = _filtered_noise_reference(kinds, suite, 1000.0, rng_ref, n_in)
    for name in kinds:
        np.testing.assert_array_equal(fast[name], ref[name])
    assert rng_fast.standard_normal() == rng_ref.standard_normal()


def test_compiled_normal_stream_is_numpys_bit_for_bit():
    """Two routes: railsim.sensors._normal_noise_rows (PCG64 step and ziggurat, compiled) against numpy's
    Generator.standard_normal on the same seed, 2 x 500,001 draws, bit for bit, and the same generator state
    afterwards. 1e6 draws reach the ziggurat's slow paths (wedges about 1 %, the tail |z| > 3.654 about 260
    times), so the tables and both rejection loops are exercised."""
    from railsim.sensors import _ZIG_R, _normal_noise_rows, _pcg64_words, _set_pcg64_words

    rng_ref, rng = np.random.default_rng(20261222), np.random.default_rng(20261222)
    n_t, bias_std, sigma = 500_000, np.array([0.5, 2.0]), np.array([3.0, 0.25])
    z = rng_ref.standard_normal((2, n_t + 1))
    words = _pcg64_words(rng)
    bias, out = np.full(3, np.nan), np.full((n_t, 3), np.nan)
    _normal_noise_rows(words, bias_std, sigma, 1, bias, out, np.empty((2, n_t + 1)))  # into columns 1 and 2
    _set_pcg64_words(rng, words)
    np.testing.assert_array_equal(bias[1:], z[:, 0] * bias_std)
    np.testing.assert_array_equal(out[:, 1:], (z[:, 1:] * sigma[:, None] + bias[1:, None]).T)
    assert np.isnan(bias[0]) and np.isnan(out[:, 0]).all()
    assert np.count_nonzero(np.abs(z) > _ZIG_R) > 100
    assert rng.standard_normal() == rng_ref.standard_normal()
    assert _pcg64_words(np.random.Generator(np.random.MT19937(1))) is None


def test_filtered_noise_streams_equal_one_call_per_stream(suite):
    """Two routes: two (kinds, generator) streams filtered in one pass against one filtered_noise call per
    stream on the same seeds, bit for bit (the filter acts on each channel alone), and the generators' end
    states; a noiseless kind takes the reference route in both."""
    from railsim.sensors import SensorSpec, SensorSuite, filtered_noise_streams

    a, b = {"b_acc_m_s2": "acc", "a_disp_m": "disp"}, {"z_rate_rad_s": "gyro"}
    one = filtered_noise_streams([(a, np.random.default_rng(3)), (b, np.random.default_rng([3, 1]))], suite,
                                 1000.0, 777)
    ref = {**filtered_noise(a, suite, 1000.0, np.random.default_rng(3), 777),
           **filtered_noise(b, suite, 1000.0, np.random.default_rng([3, 1]), 777)}
    assert list(one) == ["a_disp_m", "b_acc_m_s2", "z_rate_rad_s"]
    for name in ref:
        np.testing.assert_array_equal(one[name], ref[name])
    quiet = SensorSuite(suite.acc, suite.gyro, SensorSpec(0.0, 0.0), suite.vel, suite.yaw)
    one = filtered_noise_streams([(a, np.random.default_rng(3)), (b, np.random.default_rng(4))], quiet, 1000.0, 50)
    ref = {**filtered_noise(a, quiet, 1000.0, np.random.default_rng(3), 50),
           **filtered_noise(b, quiet, 1000.0, np.random.default_rng(4), 50)}
    for name in ref:
        np.testing.assert_array_equal(one[name], ref[name])
    with pytest.raises(ValueError, match="more than one stream"):
        filtered_noise_streams([(a, np.random.default_rng(1)), (a, np.random.default_rng(2))], suite, 1000.0, 10)
