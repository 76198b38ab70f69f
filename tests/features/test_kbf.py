"""Kalman-Bucy estimator: model assembly, Riccati gains, discretisation, filter forms against each other."""

import numpy as np
import pytest
import scipy.signal as ssig
from filterpy.kalman import KalmanFilter

from features import kbf_model as km
from features.kbf import (LinearRecursion, SteadyStateFilter, SteadyStateSmoother, care_residual,
                          discrete_steady_state_gain, discretize, estimate_creep_forces, rts_smoother, scale_model,
                          steady_state_gain, time_varying_filter)
from features.sprague_geers import sprague_geers

DT_S = 0.01  # 100 Hz sensors (paper sec. IV)


@pytest.fixture(scope="module")
def paper_model(vehicle):
    return km.build_model(vehicle)


@pytest.fixture(scope="module")
def paper_discrete(paper_model):
    Ad, Qd = discretize(paper_model.A, paper_model.Q, DT_S)
    Rd = paper_model.R / DT_S
    Kd, P = discrete_steady_state_gain(Ad, paper_model.C, Qd, Rd, return_covariance=True)
    return Ad, Qd, Rd, Kd, P


def test_model_shapes_names_and_paper_noise(paper_model):
    assert paper_model.A.shape == (18, 18) and paper_model.C.shape == (14, 18)
    assert paper_model.measurement_names == km.STATE_NAMES[:14]
    np.testing.assert_array_equal(paper_model.C, np.eye(14, 18))  # eq. 11: the first 14 states
    # eqs. 14-15 of the paper
    assert np.diag(paper_model.Q)[km.F_FF] == 1e20 and np.diag(paper_model.Q)[km.Y_FF] == 1e-10
    assert np.diag(paper_model.Q)[km.PSI_BF] == 1e10 and np.diag(paper_model.R)[km.Y_V] == 1e10


def test_stiffness_is_symmetric_and_a_rigid_lateral_shift_is_free(vehicle, paper_model):
    # energy conservation: mass x (d velocity / d position) is minus a symmetric stiffness matrix
    A = paper_model.A
    pos = [km.Y_FF, km.PSI_FF, km.Y_FR, km.PSI_FR, km.Y_BF, km.PSI_BF, km.Y_V]
    vel = [km.DY_FF, km.DPSI_FF, km.DY_FR, km.DPSI_FR, km.DY_BF, km.DPSI_BF, km.DY_V]
    mass = np.array([vehicle.wheelset_mass_kg, vehicle.wheelset_yaw_inertia_kg_m2] * 2
                    + [vehicle.bogie_mass_kg, vehicle.bogie_yaw_inertia_kg_m2, 0.5 * vehicle.body_mass_kg])
    K = -mass[:, None] * A[np.ix_(vel, pos)]
    np.testing.assert_allclose(K, K.T, rtol=1e-12, atol=1e-6)
    Cd = -mass[:, None] * A[np.ix_(vel, vel)]
    np.testing.assert_allclose(Cd, Cd.T, rtol=1e-12, atol=1e-9)
    # a rigid lateral shift of all bodies strains no spring (no ground spring: F holds gravity)
    x = np.zeros(18)
    x[[km.Y_FF, km.Y_FR, km.Y_BF, km.Y_V]] = 1.0
    np.testing.assert_allclose(A @ x, 0.0, atol=1e-6)
    # primary yaw stiffness 2 k_x b1^2 with coil + bush in parallel (docs/design.md 3.1: about 32 MN m/rad)
    assert K[1, 1] == pytest.approx(vehicle.primary_yaw_stiffness_Nm_rad, rel=1e-12)
    assert 30e6 < vehicle.primary_yaw_stiffness_Nm_rad < 34e6


def test_bogie_rigid_yaw_mode_on_the_secondary_yaw_stiffness(vehicle, paper_model):
    # closed form with a rigid primary: omega^2 = k_psi2 / (I_b + 2 I_w + 2 m_w a^2)
    v = vehicle
    inertia = v.bogie_yaw_inertia_kg_m2 + 2 * v.wheelset_yaw_inertia_kg_m2 + 2 * v.wheelset_mass_kg * v.bogie_semi_wheelbase_m**2
    expected = np.sqrt(v.secondary_yaw_stiffness_Nm_rad / inertia)
    freqs = np.abs(np.linalg.eigvals(paper_model.A[:14, :14]).imag)
    assert np.min(np.abs(freqs - expected)) / expected < 0.01


def test_scalar_care_closed_form():
    # x' = a x + w, y = x + v: 2 a P - P^2 / r + q = 0 -> P = a r + sqrt(a^2 r^2 + q r), K = P / r
    for a, q, r in [(-1.3, 2.0, 0.5), (0.7, 1e-10, 1e-3), (-4.0, 1e20, 1e5)]:
        K, P = steady_state_gain([[a]], [[1.0]], [[q]], [[r]], return_covariance=True)
        P_ref = a * r + np.sqrt(a * a * r * r + q * r)
        assert P[0, 0] == pytest.approx(P_ref, rel=1e-9)
        assert K[0, 0] == pytest.approx(P_ref / r, rel=1e-9)


def test_decoupled_states_with_thirty_decades_of_spread():
    # block-diagonal: each state must match its own scalar closed form although Q spans 1e-10..1e20
    a = np.array([-1.0, -2.0, 0.5, -0.1])
    q = np.array([1e-10, 1e5, 1e10, 1e20])
    r = np.array([1e-3, 1.0, 1e5, 1e10])
    K, P = steady_state_gain(np.diag(a), np.eye(4), np.diag(q), np.diag(r), return_covariance=True)
    P_ref = a * r + np.sqrt(a * a * r * r + q * r)
    np.testing.assert_allclose(np.diag(P), P_ref, rtol=1e-9)
    np.testing.assert_allclose(np.diag(K), P_ref / r, rtol=1e-9)


@pytest.mark.parametrize("which", ["paper", "reduced"])
def test_riccati_residual_of_the_half_vehicle_model(vehicle, which):
    if which == "paper":
        model = km.build_model(vehicle)
    else:
        model = km.build_model(vehicle, km.REDUCED_MEASUREMENTS, r_diag=[1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-6],
                               q_diag=[1e-10] * 14 + [1e8] * 4, accelerometer_offset_m=1.0,
                               force_time_constant_s=1.0)
    K, P = steady_state_gain(model.A, model.C, model.Q, model.R, return_covariance=True)
    assert care_residual(model.A, model.C, model.Q, model.R, P) < 1e-10
    assert np.all(np.linalg.eigvals(model.A - K @ model.C).real < 0)  # stabilising solution
    np.testing.assert_allclose(P, P.T, rtol=1e-12, atol=0)


def test_discretisation_scalar_closed_form():
    # ad = e^{a dt}, qd = q (e^{2 a dt} - 1) / (2 a)
    a, q, dt = -3.0, 2.5, 0.01
    for method in ("quadrature", "van_loan"):
        Ad, Qd = discretize([[a]], [[q]], dt, method=method)
        assert Ad[0, 0] == pytest.approx(np.exp(a * dt), rel=1e-14)
        assert Qd[0, 0] == pytest.approx(q * np.expm1(2 * a * dt) / (2 * a), rel=1e-12)


def test_quadrature_equals_van_loan_on_a_well_scaled_model(paper_model):
    Q = np.diag(np.ones(18))
    _, Qd_q = discretize(paper_model.A, Q, DT_S)
    _, Qd_v = discretize(paper_model.A, Q, DT_S, method="van_loan")
    np.testing.assert_allclose(Qd_q, Qd_v, rtol=1e-9, atol=1e-12 * np.abs(Qd_v).max())


def test_quadrature_keeps_the_paper_covariance_positive(paper_model, paper_discrete):
    _, Qd, *_ = paper_discrete
    d = np.sqrt(np.diag(Qd))
    assert np.all(np.diag(Qd) > 0)
    assert np.linalg.eigvalsh(Qd / np.outer(d, d)).min() > -1e-9
    # Van Loan agrees to the ~5 digits its F G product keeps on this model
    _, Qd_v = discretize(paper_model.A, paper_model.Q, DT_S, method="van_loan")
    np.testing.assert_allclose(Qd_v / np.outer(d, d), Qd / np.outer(d, d), rtol=0, atol=1e-4)


def test_time_varying_filter_converges_to_the_steady_state_one(paper_model, paper_discrete, rng):
    Ad, Qd, Rd, Kd, P = paper_discrete
    z = rng.standard_normal((1500, 14)) * np.sqrt(np.diag(Rd))
    x_tv, _, K_tv = time_varying_filter(Ad, paper_model.C, Qd, Rd, z)
    np.testing.assert_allclose(K_tv, Kd, rtol=1e-6, atol=1e-9 * np.abs(Kd).max())
    x_ss = SteadyStateFilter(Ad, paper_model.C, Kd).run(z)
    scale = np.abs(x_ss).max(axis=0)
    # transients decay at the closed loop's slowest rate (|lambda| = 0.984 per step)
    assert np.max(np.abs(x_tv[1000:] - x_ss[1000:]) / scale) < 1e-5


def test_time_varying_filter_equals_filterpy(paper_model, paper_discrete, rng):
    # same discrete model in scaled coordinates (x = D xs, z = E zs) where both are well conditioned
    Ad, Qd, Rd, Kd, P = paper_discrete
    D, E = np.sqrt(np.diag(P)), np.sqrt(np.diag(Rd))
    As, Cs, Qs, Rs = scale_model(Ad, paper_model.C, Qd, Rd, D, E)
    zs = rng.standard_normal((200, 14))
    P0 = np.eye(18)
    ours, _, _ = time_varying_filter(As, Cs, Qs, Rs, zs, P0=P0)
    kf = KalmanFilter(dim_x=18, dim_z=14)
    kf.F, kf.H, kf.Q, kf.R, kf.P = As, Cs, Qs, Rs, P0.copy()
    kf.x = np.zeros(18)  # 1-D state: filterpy 2.0.0 does not reshape z, so a 2-D x would silently take a wrong shape
    theirs = []
    for z in zs:
        kf.predict()
        kf.update(z)
        theirs.append(np.array(kf.x, dtype=float).ravel())
    # Two float64 routes through the same recursion: they round differently, and by how much depends on the
    # CPU's BLAS kernels (max relative difference < 1e-9 where this was written; 1.1e-8 on an AMD EPYC,
    # 2026-12-22). 1e-7 is still six orders below the states' own spread, so a wrong gain or sign cannot pass.
    np.testing.assert_allclose(ours, np.array(theirs), rtol=1e-7, atol=1e-9)


def test_modal_steady_state_filter_equals_the_plain_loop(paper_model, paper_discrete, rng):
    Ad, Qd, Rd, Kd, P = paper_discrete
    f = SteadyStateFilter(Ad, paper_model.C, Kd, state_scale=np.sqrt(np.diag(P)))
    assert f.modal
    z = rng.standard_normal((3000, 14)) * np.sqrt(np.diag(Rd))
    x0 = rng.standard_normal(18) * np.sqrt(np.diag(P))
    fast = f.run(z, x0)
    slow = f._run_loop(z, x0)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-8 * np.abs(slow).max())
    # chunked run with the carried state = one run
    half = f.run(z[:1700], x0)
    rest = f.run(z[1700:], half[-1])
    np.testing.assert_allclose(np.vstack([half, rest]), fast, rtol=0, atol=1e-8 * np.abs(slow).max())
    np.testing.assert_allclose(f.run(z, x0, outputs=[km.M_FF]), fast[:, [km.M_FF]], rtol=1e-12, atol=1e-6)


def test_continuous_gain_is_the_small_step_limit_of_the_sampled_gain(vehicle):
    # two routes to one gain: K_d / dt -> K as dt -> 0 (moderate noise so the filter is slow enough)
    model = km.build_model(vehicle, km.FULL_MEASUREMENTS, q_diag=[1e-6] * 14 + [1e6] * 4, r_diag=[1e-2] * 14)
    K = steady_state_gain(model.A, model.C, model.Q, model.R)
    errs = []
    for dt in (1e-3, 1e-4):  # (below ~1e-5 the DARE with R / dt loses digits)
        Ad, Qd = discretize(model.A, model.Q, dt)
        Kd = discrete_steady_state_gain(Ad, model.C, Qd, model.R / dt)
        errs.append(np.abs(Kd / dt - K).max() / np.abs(K).max())
    assert errs[1] < 1e-3 and errs[1] < 0.2 * errs[0]  # first-order convergence in dt


def test_estimator_recovers_forces_on_its_own_model(vehicle, paper_model):
    # synthetic truth: the 14-DOF model driven by known F, M (sums of sines, 1-6 Hz), exact sensors
    t = np.arange(0, 20.0, DT_S)
    rng = np.random.default_rng(7)
    forces = np.zeros((t.size, 4))
    for j, amp in enumerate([1300.0, 1300.0, 2900.0, 2900.0]):
        for f_hz in (1.3, 2.9, 5.5):
            forces[:, j] += amp / 3 * np.sin(2 * np.pi * f_hz * t + rng.uniform(0, 2 * np.pi))
    A = paper_model.A
    sys = ssig.StateSpace(A[:14, :14], A[:14, 14:], np.eye(14), np.zeros((14, 4)))
    _, y, _ = ssig.lsim(sys, forces, t, interp=True)
    est = estimate_creep_forces(paper_model, y, DT_S)
    settled = slice(200, None)
    # measured: combined 0.015 (M_FF), 0.009 (M_FR), 0.052 (F_FF) with the paper's Q and R
    for key, j, limit in (("ws1_M_Nm", 2, 0.05), ("ws1_F_N", 0, 0.1), ("ws2_M_Nm", 3, 0.05)):
        r = sprague_geers(forces[settled, j], est[key][settled])
        assert r.combined < limit, (key, r)


def test_bad_inputs(vehicle):
    with pytest.raises(ValueError, match="unknown KBF measurement channel 'ws9_yaw_rad'"):
        km.build_model(vehicle, ["ws9_yaw_rad"], r_diag=[1.0])
    with pytest.raises(ValueError, match="r_diag is required"):
        km.build_model(vehicle, km.REDUCED_MEASUREMENTS)
    with pytest.raises(ValueError, match="q_diag must hold 18"):
        km.build_model(vehicle, q_diag=[1.0] * 3)
    with pytest.raises(ValueError, match="shape"):
        SteadyStateFilter(np.eye(2) * 0.5, np.eye(2), np.eye(2) * 0.1).run(np.zeros((5, 3)))


def test_measurement_noise_from_densities():
    # one-sided density N -> continuous intensity N^2 / 2 (configs/sensors.yaml densities)
    r = km.r_diag_from_noise_density(["ws1_yaw_rate_rad_s", "bogie1_lateral_acc_m_s2", "ws1_yaw_rad"],
                                     {"gyro": 1.2217e-4, "acc": 1.0e-3, "yaw": 1.0e-5})
    np.testing.assert_allclose(r, [1.2217e-4**2 / 2, 1e-6 / 2, 1e-10 / 2], rtol=1e-12)
    with pytest.raises(ValueError, match="no noise density for sensor kind 'disp'"):
        km.r_diag_from_noise_density(["ws1_lateral_disp_m"], {"gyro": 1.0})
    with pytest.raises(ValueError, match="sensor kind of channel 'speed'"):
        km.sensor_kind("speed")


def test_accelerometer_row_reads_bogie_acceleration_at_its_offset(vehicle, rng):
    # the accelerometer row is d/dt of (lateral velocity + offset x yaw rate) of the bogie
    model = km.build_model(vehicle, ["bogie1_lateral_acc_m_s2"], r_diag=[1.0], accelerometer_offset_m=1.0)
    x = rng.standard_normal(18)
    xdot = model.A @ x
    assert (model.C @ x)[0] == pytest.approx(xdot[km.DY_BF] + 1.0 * xdot[km.DPSI_BF], rel=1e-12)


def test_estimate_from_columns_names_missing_and_bad_columns(paper_model, rng):
    cols = {n: rng.standard_normal(300) * 1e-4 for n in paper_model.measurement_names}
    from features.kbf import estimate_from_columns
    out = estimate_from_columns(paper_model, cols, DT_S)
    # a constant bias on every channel changes nothing when the mean is removed (two routes)
    biased = {n: v + 0.02 for n, v in cols.items()}
    np.testing.assert_allclose(estimate_from_columns(paper_model, biased, DT_S)["ws1_M_Nm"], out["ws1_M_Nm"],
                               rtol=0, atol=1e-9 * np.abs(out["ws1_M_Nm"]).max())
    del cols["ws2_yaw_rad"]
    with pytest.raises(ValueError, match="missing from the run: ws2_yaw_rad"):
        estimate_from_columns(paper_model, cols, DT_S)
    biased["ws1_yaw_rad"][5] = np.nan
    with pytest.raises(ValueError, match="non-finite samples: ws1_yaw_rad"):
        estimate_from_columns(paper_model, biased, DT_S)


def test_reduced_defaults_match_the_sensor_config_and_leak_only_without_yaw_angles(vehicle):
    from pipeline.config import load_config
    from railsim.sensors import SensorSuite

    suite = load_config(SensorSuite, "configs/sensors.yaml")
    dens = {k: suite[k].noise_density for k in ("disp", "gyro", "acc")}
    np.testing.assert_allclose(km.REDUCED_R_DIAG, km.r_diag_from_noise_density(km.REDUCED_MEASUREMENTS, dens),
                               rtol=1e-4)
    reduced = km.build_model(vehicle, km.REDUCED_MEASUREMENTS, r_diag=km.REDUCED_R_DIAG, accelerometer_offset_m=1.0)
    assert reduced.A[km.M_FF, km.M_FF] == pytest.approx(-1.0 / km.REDUCED_FORCE_TIME_CONSTANT_S)
    assert km.build_model(vehicle).A[km.M_FF, km.M_FF] == 0.0  # eq. 13 when the yaw angles are measured
    K, P = steady_state_gain(reduced.A, reduced.C, reduced.Q, reduced.R, return_covariance=True)
    assert care_residual(reduced.A, reduced.C, reduced.Q, reduced.R, P) < 1e-8
    assert np.all(np.linalg.eigvals(reduced.A - K @ reduced.C).real < 0)


# ----------------------------------------------------------------------------- fixed-interval smoother
def _scaled_paper(paper_model, paper_discrete):
    """The paper model in the coordinates where it is well conditioned (x = D xs, z = E zs)."""
    Ad, Qd, Rd, Kd, P = paper_discrete
    D, E = np.sqrt(np.diag(P)), np.sqrt(np.diag(Rd))
    return scale_model(Ad, paper_model.C, Qd, Rd, D, E)


def test_smoother_variance_of_a_random_walk_in_white_noise_closed_form(rng):
    # x[k+1] = x[k] + w (var q), z = x + v (var r) (the "local level" model). Closed form of the steady
    # smoothed error variance, two derivations:
    # (a) frequency domain: the fixed-interval smoother far from the ends is the non-causal Wiener filter
    #     (Kailath, Sayed & Hassibi 2000, Linear Estimation), error variance (1/2pi) int S_x S_v / (S_x + S_v) dw
    #     with S_x = q / |1 - e^{-iw}|^2, S_v = r: (1/2pi) int q r / (q + 2 r (1 - cos w)) dw
    #     = q r / sqrt(q^2 + 4 q r), by int_0^2pi dw / (a - b cos w) = 2 pi / sqrt(a^2 - b^2) (a > |b|);
    # (b) the RTS fixed point: DARE P- = (q + sqrt(q^2 + 4 q r)) / 2, P+ = P- - q, G = P+ / P-,
    #     Ps = P+ + G^2 (Ps - P-) -> Ps = P+ / (1 + G) = P+ P- / (2 P- - q) = q r / sqrt(q^2 + 4 q r).
    for q, r in [(0.3, 2.0), (1.0, 1.0), (1e-6, 1e4), (50.0, 1e-3)]:
        Kd, Pm = discrete_steady_state_gain([[1.0]], [[1.0]], [[q]], [[r]], return_covariance=True)
        sm = SteadyStateSmoother(np.eye(1), np.eye(1), Kd, Pm)
        expected = q * r / np.sqrt(q * q + 4 * q * r)
        assert sm.covariance()[0, 0] == pytest.approx(expected, rel=1e-8)  # measured 3e-10 worst (q/r = 1e-10)
        assert sm.covariance()[0, 0] < sm.P_posterior[0, 0]  # the smoother beats the filter
    # and on a simulated record (seeded): the empirical error variance of the smoothed estimate
    q, r, n = 0.3, 2.0, 200_000
    x = np.cumsum(rng.standard_normal(n) * np.sqrt(q))
    z = x + rng.standard_normal(n) * np.sqrt(r)
    Kd, Pm = discrete_steady_state_gain([[1.0]], [[1.0]], [[q]], [[r]], return_covariance=True)
    sm = SteadyStateSmoother(np.eye(1), np.eye(1), Kd, Pm)
    err = sm.run(z[:, None])[:, 0] - x
    inner = slice(1000, n - 1000)  # away from the filter's start transient and the record's end
    assert np.var(err[inner]) == pytest.approx(q * r / np.sqrt(q * q + 4 * q * r), rel=0.03)


def test_steady_smoother_equals_the_time_varying_rts_smoother(paper_model, paper_discrete, rng):
    As, Cs, Qs, Rs = _scaled_paper(paper_model, paper_discrete)
    Ks, Pms = discrete_steady_state_gain(As, Cs, Qs, Rs, return_covariance=True)
    sm = SteadyStateSmoother(As, Cs, Ks, Pms)
    assert sm.modal
    # G = P+ Ad' (P-)^-1 is similar to (Ad (I - K C))': the filter's closed-loop eigenvalues
    lam_G, lam_Phi = np.linalg.eigvals(sm.G), np.linalg.eigvals(sm.filter.Phi)
    np.testing.assert_allclose(np.sort(np.abs(lam_G)), np.sort(np.abs(lam_Phi)), rtol=0, atol=1e-6)  # measured 9e-8
    zs = rng.standard_normal((1500, 14))
    fast = sm.run(zs)
    # started at the steady covariance the time-varying smoother has the steady gains from the first sample
    xs, Ps = rts_smoother(As, Cs, Qs, Rs, zs)
    np.testing.assert_allclose(fast, xs, rtol=0, atol=1e-6 * np.abs(xs).max())   # measured 5e-8
    np.testing.assert_allclose(Ps[750], sm.covariance(), rtol=0, atol=1e-7 * np.abs(Ps[750]).max())
    assert np.all(np.diag(sm.covariance()) <= np.diag(sm.P_posterior) * (1 + 1e-12))
    # started elsewhere (P0 = 10 I), they agree once the filter has converged
    xs10, _ = rts_smoother(As, Cs, Qs, Rs, zs, P0=10.0 * np.eye(18))
    scale = np.abs(xs).max()
    late, early = np.abs(xs10[1000:] - fast[1000:]).max() / scale, np.abs(xs10[:50] - fast[:50]).max() / scale
    assert late < 1e-6 and early > 1e-3, (late, early)  # the start transient is real: the check can fail
    np.testing.assert_allclose(sm.run(zs, outputs=[km.M_FF]), fast[:, [km.M_FF]], rtol=0, atol=1e-12 * scale)


def test_time_varying_rts_smoother_equals_filterpy(paper_model, paper_discrete, rng):
    As, Cs, Qs, Rs = _scaled_paper(paper_model, paper_discrete)
    zs = rng.standard_normal((300, 14))
    P0 = np.eye(18)
    ours, ours_P = rts_smoother(As, Cs, Qs, Rs, zs, P0=P0)
    kf = KalmanFilter(dim_x=18, dim_z=14)
    kf.F, kf.H, kf.Q, kf.R, kf.P = As, Cs, Qs, Rs, P0.copy()
    kf.x = np.zeros(18)  # 1-D state (see test_time_varying_filter_equals_filterpy)
    mu, cov, _, _ = kf.batch_filter(list(zs))
    theirs, theirs_P, _, _ = kf.rts_smoother(mu, cov)  # filterpy 2.0.0
    np.testing.assert_allclose(ours, np.asarray(theirs).reshape(ours.shape), rtol=0, atol=1e-8)
    np.testing.assert_allclose(ours_P, theirs_P, rtol=0, atol=1e-9)


def test_steady_smoother_in_physical_units_equals_the_scaled_one(paper_model, paper_discrete, rng):
    # two routes: the paper's model as it is (P spans ~30 decades) and in scaled coordinates, x = D xs
    Ad, Qd, Rd, Kd, P = paper_discrete
    D, E = np.sqrt(np.diag(P)), np.sqrt(np.diag(Rd))
    As, Cs, Qs, Rs = _scaled_paper(paper_model, paper_discrete)
    Ks, Pms = discrete_steady_state_gain(As, Cs, Qs, Rs, return_covariance=True)
    zs = rng.standard_normal((800, 14))
    scaled = SteadyStateSmoother(As, Cs, Ks, Pms).run(zs)
    physical = SteadyStateSmoother(Ad, paper_model.C, Kd, P).run(zs * E)
    np.testing.assert_allclose(physical / D, scaled, rtol=0, atol=1e-6 * np.abs(scaled).max())  # measured 1.6e-7


def test_smoother_beats_the_filter_on_its_own_model_with_sensor_noise(vehicle):
    # synthetic truth as in test_estimator_recovers_forces_on_its_own_model, plus white sensor noise of the
    # intensity R the model assumes (configs/sensors.yaml densities, the configured Q)
    from pipeline.config import CONFIG_DIR
    from pipeline.feature_config import load_featurize_config, with_noise_densities

    cfg = with_noise_densities(load_featurize_config(), CONFIG_DIR / "sensors.yaml")
    model = km.build_model(vehicle, km.FULL_MEASUREMENTS, q_diag=cfg.kbf_q_diag,
                           r_diag=km.r_diag_from_noise_density(km.FULL_MEASUREMENTS, cfg.noise_density))
    t = np.arange(0, 20.0, DT_S)
    rng = np.random.default_rng(11)
    forces = np.zeros((t.size, 4))
    for j, amp in enumerate([1300.0, 1300.0, 300.0, 300.0]):  # very-low-sized moments (~300 N m)
        for f_hz in (0.7, 1.9, 4.1):
            forces[:, j] += amp / 3 * np.sin(2 * np.pi * f_hz * t + rng.uniform(0, 2 * np.pi))
    A = model.A
    sys = ssig.StateSpace(A[:14, :14], A[:14, 14:], np.eye(14), np.zeros((14, 4)))
    _, y, _ = ssig.lsim(sys, forces, t, interp=True)
    y = y + rng.standard_normal(y.shape) * np.sqrt(np.diag(model.R) / DT_S)
    filt = estimate_creep_forces(model, y, DT_S)
    smooth = estimate_creep_forces(model, y, DT_S, smooth=True)
    inner = slice(200, -200)
    err_f = np.std(filt["ws1_M_Nm"][inner] - forces[inner, 2])
    err_s = np.std(smooth["ws1_M_Nm"][inner] - forces[inner, 2])
    assert err_s < 0.8 * err_f, (err_s, err_f)
    with pytest.raises(ValueError, match="x0 applies to the filter only"):
        estimate_creep_forces(model, y, DT_S, smooth=True, x0=np.zeros(18))


def test_unstable_recursion_is_refused():
    with pytest.raises(ValueError, match="smoother backward pass is unstable"):
        LinearRecursion(np.eye(2) * 1.01, np.eye(2), what="smoother backward pass")
