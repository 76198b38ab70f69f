"""The maximum-likelihood adhesion factor: a bank of filters against filterpy, recovery on its own model."""

import numpy as np
import pytest

from features import creep_ml
from features.kbf import discretize
from pipeline.config import load_vehicle

DT = 0.01
#: the model the records are drawn from: the bogie intensities of the S11 200 km/h runs' joint fit
MODEL = creep_ml.CreepMLSettings(bogie_lateral_q=1.5e-3, bogie_yaw_q=4.0e-4)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


def _simulate(vehicle, kappa, speed_m_s, r_diag, n, seed, wheelset=1):
    """A record from the estimator's own model (seeded): x[k+1] = Ad x[k] + w, z = C x + v."""
    A, Q, C = creep_ml.continuous_model(vehicle, kappa, speed_m_s, wheelset, MODEL)
    Ad, Qd = creep_ml.van_loan(A, Q, DT)
    ev, evec = np.linalg.eigh(Qd)
    Lq = evec * np.sqrt(np.clip(ev, 0.0, None))
    rng = np.random.default_rng(seed)
    x, z = np.zeros(creep_ml.N_STATES), np.empty((n, C.shape[0]))
    sd = np.sqrt(np.asarray(r_diag) / DT)
    for k in range(n):
        z[k] = C @ x + sd * rng.standard_normal(C.shape[0])
        x = Ad @ x + Lq @ rng.standard_normal(creep_ml.N_STATES)
    return z


R_DIAG = np.array([5e-11, 5e-9, 5e-11, 7.5e-9] * 2)  # disp, vel, yaw, gyro: configs/sensors.yaml densities^2 / 2


def test_van_loan_matches_the_quadrature_discretization(vehicle):
    # two routes to the sampled process noise: Van Loan's block exponential and features.kbf's quadrature
    A, Q, _ = creep_ml.continuous_model(vehicle, 0.2, 55.6, 1, MODEL)
    Ad1, Qd1 = creep_ml.van_loan(A, Q, DT)
    Ad2, Qd2 = discretize(A, Q, DT)
    np.testing.assert_allclose(Ad1, Ad2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(Qd1, Qd2, rtol=1e-6, atol=1e-12 * np.abs(Qd2).max())


def test_bank_log_likelihood_equals_filterpy(vehicle):
    # filterpy 2.0.0 KalmanFilter started at the steady prior covariance: its per-step log_likelihood is ours
    # plus the -p/2 log(2 pi) constant that the bank leaves out
    from filterpy.kalman import KalmanFilter

    from features.kbf import discrete_steady_state_gain

    settings = creep_ml.CreepMLSettings(kappa_min=0.1, kappa_max=0.4, n_kappa=3, bogie_lateral_q=1.5e-3, bogie_yaw_q=4.0e-4)
    z = _simulate(vehicle, 0.2, 55.6, R_DIAG, 300, seed=4)
    bank = creep_ml.filter_bank(vehicle, 55.6, 1, R_DIAG, DT, settings)
    ours = bank.sample_log_likelihood(z)
    for i, kappa in enumerate(settings.kappas):
        A, Q, C = creep_ml.continuous_model(vehicle, kappa, 55.6, 1, settings)
        Ad, Qd = creep_ml.van_loan(A, Q, DT)
        Rd = np.diag(R_DIAG) / DT
        _, P = discrete_steady_state_gain(Ad, C, Qd, Rd, return_covariance=True)
        kf = KalmanFilter(dim_x=creep_ml.N_STATES, dim_z=8)
        kf.F, kf.H, kf.Q, kf.R, kf.P, kf.x = Ad, C, Qd, Rd, P.copy(), np.zeros(creep_ml.N_STATES)
        ref = []
        for zk in z:
            kf.update(zk)
            ref.append(kf.log_likelihood)
            kf.predict()
        np.testing.assert_allclose(ours[i] - 4.0 * np.log(2.0 * np.pi), ref, rtol=1e-8, atol=1e-6)


@pytest.mark.parametrize("kappa", [0.05, 0.7])
def test_recovers_the_adhesion_factor_of_its_own_model(vehicle, kappa):
    # 60 s at 200 km/h from the model itself, the noise read from the record's own 30-38 Hz floor and the bogie's
    # intensities estimated from its own records (the features stage's settings): the whole-run
    # estimate within half a grid step of the truth (in its own world the likelihood peaks so sharply that the
    # parabola through three grid points is the error: -11 % at 0.05 with 16 points, -1 % with 31)
    settings = creep_ml.CreepMLSettings()
    half_step = 0.5 * np.log(settings.kappas[1] / settings.kappas[0])
    z = _simulate(vehicle, kappa, 55.6, R_DIAG, 6000, seed=7)
    nw = (6000 - 500) // 50 + 1
    per_window, whole = creep_ml.window_log_kappa(z, 55.6, vehicle, 1, 500, 50, nw, 100.0, settings)
    assert abs(whole - np.log(kappa)) < half_step, np.exp(whole)
    assert per_window.shape == (nw,)
    assert abs(np.median(per_window) - np.log(kappa)) < half_step
    # a record from another adhesion factor is told apart: 3x the factor reads > 2x the estimate
    other = creep_ml.window_log_kappa(_simulate(vehicle, 3 * kappa, 55.6, R_DIAG, 6000, seed=8), 55.6, vehicle, 1,
                                      500, 50, nw, 100.0, settings)[1]
    assert other - whole > np.log(2.0)


def test_noise_floor_of_white_noise():
    # white noise of variance s^2 at fs has the one-sided density 2 s^2 / fs: R = s^2 / fs
    rng = np.random.default_rng(0)
    s = np.array([1e-3, 2.0])
    z = rng.standard_normal((20000, 2)) * s
    r = creep_ml.noise_floor_r(z, 100.0, (30.0, 38.0))
    np.testing.assert_allclose(r, s**2 / 100.0, rtol=0.1)
    with pytest.raises(ValueError, match="noise band"):
        creep_ml.noise_floor_r(z, 50.0, (30.0, 38.0))


def test_parabola_vertex_and_grid_ends():
    k = np.geomspace(0.01, 3.0, 16)
    x = np.log(k)
    peaks = np.log([0.02, 0.3, 1.7])
    ll = -((x[:, None] - peaks[None, :]) ** 2)
    np.testing.assert_allclose(creep_ml.log_kappa_hat(ll, k), peaks, atol=1e-12)
    # monotone likelihoods give the grid's ends
    up = np.linspace(0.0, 1.0, 16)[:, None]
    assert creep_ml.log_kappa_hat(up, k)[0] == pytest.approx(x[-1])
    assert creep_ml.log_kappa_hat(-up, k)[0] == pytest.approx(x[0])


def test_settings_and_model_errors(vehicle):
    with pytest.raises(ValueError, match="kappa_min"):
        creep_ml.CreepMLSettings(kappa_min=1.0, kappa_max=0.5)
    with pytest.raises(ValueError, match="noise_band_Hz"):
        creep_ml.CreepMLSettings(noise_band_Hz=(38.0, 30.0))
    with pytest.raises(ValueError, match="wheelset"):
        creep_ml.continuous_model(vehicle, 0.2, 55.6, 3, MODEL)
    with pytest.raises(ValueError, match="speed_m_s"):
        creep_ml.continuous_model(vehicle, 0.2, 0.0, 1, MODEL)
    with pytest.raises(ValueError, match="intensities"):
        creep_ml.continuous_model(vehicle, 0.2, 55.6, 1)
    with pytest.raises(ValueError, match="q_min"):
        creep_ml.CreepMLSettings(q_min=1.0, q_max=0.1)
    assert creep_ml.measurement_names(2)[:2] == ("ws2_lateral_disp_m", "ws2_lateral_vel_m_s")


def test_records_it_cannot_filter_give_nan(vehicle):
    z = _simulate(vehicle, 0.2, 55.6, R_DIAG, 1200, seed=3)
    z[600, 2] = np.nan  # a gap
    per_window, whole = creep_ml.window_log_kappa(z, 55.6, vehicle, 1, 500, 50, 15, 100.0)
    assert np.isnan(per_window).all() and np.isnan(whole)
    # a noise-free record: the noise floor is held at a millionth of each channel's median density, and the
    # bank still gives an estimate
    clean = _simulate(vehicle, 0.2, 55.6, np.zeros(8), 1200, seed=3)
    from scipy.signal import welch
    S = welch(clean, fs=100.0, nperseg=512, axis=0)[1]
    assert (creep_ml.noise_floor_r(clean, 100.0, (30.0, 38.0)) >= 1e-6 * np.median(S, axis=0) / 2.0).all()
    per_window, whole = creep_ml.window_log_kappa(clean, 55.6, vehicle, 1, 500, 50, 15, 100.0)
    assert np.isfinite(per_window).all() and np.isfinite(whole)


@pytest.mark.parametrize("q", [3e-5, 2e-3])
def test_free_body_intensity_recovers_the_simulated_one(q):
    # a free body under white acceleration of intensity q, position and velocity measured (seeded, 60 s): the
    # maximum-likelihood intensity within half a step of the grid (the estimate the features stage makes for
    # the bogie before it builds the bank)
    rng = np.random.default_rng(11)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    Ad, Qd = creep_ml.van_loan(A, np.diag([0.0, q]), DT)
    L = np.linalg.cholesky(Qd + 1e-30 * np.eye(2))
    r = np.array([5e-11, 5e-9])
    x, z = np.zeros(2), np.empty((6000, 2))
    for k in range(6000):
        z[k] = x + np.sqrt(r / DT) * rng.standard_normal(2)
        x = Ad @ x + L @ rng.standard_normal(2)
    grid = np.geomspace(1e-7, 1e-1, 13)
    est = creep_ml.free_body_intensity(z, r, DT, grid)
    assert abs(np.log(est / q)) < 0.5 * np.log(grid[1] / grid[0]), est


def test_two_wheelsets_at_once_equal_each_alone(vehicle):
    # wheelsets_log_kappa estimates the bogie's intensities once for both wheelsets: the same numbers as one
    # window_log_kappa call per wheelset (which estimates them from the same bogie channels each time); a gap
    # in one wheelset's own channels makes only that wheelset NaN
    z1 = _simulate(vehicle, 0.2, 55.6, R_DIAG, 1500, seed=5, wheelset=1)
    z2 = z1.copy()
    z2[:, :4] = _simulate(vehicle, 0.2, 55.6, R_DIAG, 1500, seed=6, wheelset=2)[:, :4]  # the same bogie channels
    both = creep_ml.wheelsets_log_kappa({1: z1, 2: z2}, 55.6, vehicle, 500, 50, 21, 100.0)
    for k, z in ((1, z1), (2, z2)):
        alone = creep_ml.window_log_kappa(z, 55.6, vehicle, k, 500, 50, 21, 100.0)
        np.testing.assert_array_equal(both[k][0], alone[0])
        assert both[k][1] == alone[1]
    z2[700, 1] = np.nan
    gap = creep_ml.wheelsets_log_kappa({1: z1, 2: z2}, 55.6, vehicle, 500, 50, 21, 100.0)
    assert np.isnan(gap[2][0]).all() and np.isnan(gap[2][1])
    np.testing.assert_array_equal(gap[1][0], both[1][0])
