"""Fleet variation (issue 10): per-vehicle draws, the model-structure families in both paths, track spectra."""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from pipeline.config import CONFIG_DIR, load_config
from railsim.contact import contact_patch
from railsim.dynamics import (DAMPER_FORCE, N_STATES, PSI_BOGIE, VEL, PlanViewModel, saturated_kalker_weight,
                              she_weight)
from railsim.linear import creep_slope_factor, critical_speed_m_s, state_matrix
from railsim.params import CREEP_MODELS, DAMPER_MODELS
from railsim.scenarios import AdhesionProfile
from railsim.simulator import SENSOR_CHANNELS, RunSpec, Simulator, SimulatorSettings
from railsim.track import (FRA_ALIGNMENT_A_CM2, FRA_OMEGA_C, TRACK_SPECTRA, band_rms_m, fra_alignment_psd,
                           generate_alignment, spectrum_psd)
from railsim.variants import VariantRanges, draw_vehicle, nominal_variant

FAMILIES = list(itertools.product(DAMPER_MODELS, CREEP_MODELS))


@pytest.fixture(scope="module")
def ranges():
    return load_config(VariantRanges, CONFIG_DIR / "variants.yaml")


def test_draw_is_deterministic_within_its_ranges(vehicle, levels, ranges):
    a, b = draw_vehicle(vehicle, ranges, 7, levels), draw_vehicle(vehicle, ranges, 7, levels)
    assert a.params == b.params and a.params_json() == b.params_json() and a.variant_seed == 7007
    assert draw_vehicle(vehicle, ranges, 8, levels).params != a.params
    assert a.vehicle_id == "mk3-007" and draw_vehicle(vehicle, ranges, 0).params == vehicle
    for n in range(1, 13):
        v = draw_vehicle(vehicle, ranges, n, levels)
        p = v.params
        for name in ("body_mass_kg", "wheelset_yaw_inertia_kg_m2"):
            assert abs(getattr(p, name) / getattr(vehicle, name) - 1) <= 0.10 + 1e-12
        for name in ("bush_longitudinal_stiffness_N_m", "secondary_lateral_stiffness_N_m"):
            assert abs(getattr(p, name) / getattr(vehicle, name) - 1) <= 0.30 + 1e-12
        assert abs(p.yaw_damper_breakout_N / vehicle.yaw_damper_breakout_N - 1) <= 0.50 + 1e-12
        assert 0.05 <= p.conicity <= 0.40 and 0.420 <= p.wheel_radius_m <= 0.457
        # gravitational stiffness consistent with the conicity: the nominal K_gy / lambda ratio
        assert p.gravitational_stiffness_N_m / p.conicity == pytest.approx(
            vehicle.gravitational_stiffness_N_m / vehicle.conicity, rel=1e-12)
        assert abs(p.bogie_accelerometer_offset_m - vehicle.bogie_accelerometer_offset_m) <= 0.5
        assert all(0.5 <= f <= 3.0 for f in v.noise_density_factor.values())
        assert v.drawn["critical_speed_dry_kmh"] >= ranges.min_critical_speed_kmh
        drawn = json.loads(v.params_json())
        assert drawn["conicity"] == p.conicity and drawn["damper_model"] == p.damper_model
    # vehicles 1-12 hold every damper x creep combination once (family_assignment: cycle)
    combos = {(draw_vehicle(vehicle, ranges, n).damper_model, draw_vehicle(vehicle, ranges, n).creep_model)
              for n in range(1, 1 + len(FAMILIES))}
    assert combos == set(FAMILIES)


def test_sensor_suite_scaled_per_vehicle(vehicle, levels, ranges):
    from railsim.sensors import SensorSuite

    base = load_config(SensorSuite, CONFIG_DIR / "sensors.yaml")
    v = draw_vehicle(vehicle, ranges, 3, levels)
    suite = v.sensor_suite(base)
    for kind in ("acc", "gyro"):
        assert suite[kind].noise_density == pytest.approx(base[kind].noise_density * v.noise_density_factor[kind])
        assert suite[kind].bias_std == pytest.approx(base[kind].bias_std * v.bias_std_factor[kind])
        assert suite[kind].quantisation == base[kind].quantisation
    assert nominal_variant(vehicle).sensor_suite(base) is base


def test_she_saturation_is_its_source_curve():
    """Shen, Hedrick & Elkins (1983): |F| / (mu Q) = beta - beta^2/3 + beta^3/27 below beta = 3, 1 above."""
    kA, kS = 0.6, 0.2                      # any level: k = (kA + kS)/2 = 0.4
    k = 0.5 * (kA + kS)
    beta = np.array([1e-9, 0.1, 0.5, 1.0, 2.0, 2.999, 3.0, 4.0, 10.0])
    eps = beta * np.pi / (4 * k)           # beta = (4/pi) k eps
    # she_weight = 2 k g(beta) with |F| = k G a b eta g(beta); mu Q = (pi/4) G a b eta / eps, so
    # |F| / (mu Q) = (4/pi) k eps g = beta g
    ratio = she_weight(eps, kA, kS) / (2 * k) * beta
    expected = np.where(beta < 3, beta - beta**2 / 3 + beta**3 / 27, 1.0)
    np.testing.assert_allclose(ratio, expected, rtol=1e-12)
    assert expected[3] == pytest.approx(19 / 27)   # beta = 1: 0.7037 (the source's curve)
    # small creepage: the Kalker force times k, the Polach level's initial slope
    assert she_weight(1e-12, kA, kS) == pytest.approx(kA + kS, rel=1e-9)


def test_carter_saturation_is_its_source_curve():
    """Carter (1926), 2-D rolling contact: creepage xi = (mu a / R)(1 - sqrt(1 - T/(mu N))), i.e.
    T / (mu N) = 1 - (1 - beta/2)^2 with beta = the linear force's ratio 2 xi R / (mu a); full slip at beta = 2
    (Johnson, Contact Mechanics (1985) sec. 8.2)."""
    kA, kS = 0.6, 0.2
    k = 0.5 * (kA + kS)
    beta = np.array([1e-9, 0.1, 0.5, 1.0, 1.5, 1.999, 2.0, 3.0, 10.0])
    eps = beta * np.pi / (4 * k)
    ratio = saturated_kalker_weight(eps, kA, kS, "kalker_carter") / (2 * k) * beta
    # Carter's creepage relation inverted: xi / xi_c = 1 - sqrt(1 - T/(mu N)), with beta = 2 xi / xi_c
    expected = np.where(beta < 2, beta - beta**2 / 4, 1.0)     # = 1 - (1 - beta/2)^2, without its cancellation
    np.testing.assert_allclose(ratio, expected, rtol=1e-12)
    np.testing.assert_allclose(ratio, np.where(beta < 2, 1 - (1 - beta / 2) ** 2, 1.0), rtol=1e-12, atol=1e-15)
    assert expected[3] == pytest.approx(0.75)             # beta = 1: 3/4, against SHE's 19/27 = 0.704
    xi_over_xic = 1 - np.sqrt(1 - ratio[beta < 2])        # the source's form, a second route
    np.testing.assert_allclose(xi_over_xic, beta[beta < 2] / 2, rtol=1e-6, atol=1e-12)  # 1 - sqrt(1 - r) cancels
    # the same initial slope as the Polach level and as Kalker-SHE; saturation sooner than SHE's everywhere
    assert saturated_kalker_weight(1e-12, kA, kS, "kalker_carter") == pytest.approx(kA + kS, rel=1e-9)
    mid = (beta > 0.01) & (beta < 3)
    assert np.all(saturated_kalker_weight(eps[mid], kA, kS, "kalker_carter") > she_weight(eps[mid], kA, kS))


@pytest.mark.parametrize("creep", ["kalker_she", "kalker_carter"])
def test_kalker_she_wheelset_forces_match_the_per_wheel_law(vehicle, levels, creep):
    """Two routes: the model's per-wheelset creep (F_c, M_c) against the law applied to each wheel."""
    v = dataclasses.replace(vehicle, creep_model=creep)
    patch = contact_patch(v)
    model = PlanViewModel(v, patch)
    lev = levels["low"]
    rng = np.random.default_rng(3)
    X = np.zeros((30, 5))
    X[6:10] = rng.normal(0, 3e-3, (4, 5))
    X[10:14] = rng.normal(0, 2e-3, (4, 5))
    X[14 + 6:14 + 14] = rng.normal(0, 0.05, (8, 5))
    yt = rng.normal(0, 1e-3, (4, 5))
    V = np.full(5, 40.0)
    ones = np.ones((4, 5))
    packed = model.pack_inputs(V, lev.mu0 * ones, lev.A * ones, lev.B_s_m * ones, lev.kA * ones, lev.kS * ones)
    Fc, Mc = model.creep(X, yt, packed)
    Q, k = v.wheel_load_N, creep_slope_factor(lev)
    for w in range(4):
        xi_y = X[20 + w] / V - X[10 + w]
        for side in (+1, -1):
            xi_x = side * (v.conicity * (X[6 + w] - yt[w]) / v.wheel_radius_m + v.contact_semi_distance_m * X[24 + w] / V)
            fx, fy = k * patch.f11_N * xi_x, k * patch.f22_N * xi_y   # Kalker, reduced to the level's slope
            f_lin = np.hypot(fx, fy)
            beta = f_lin / (lev.mu0 * Q)
            if creep == "kalker_she":      # Shen, Hedrick & Elkins (1983)
                sat = np.where(beta < 3, 1 - beta / 3 + beta**2 / 27, 1 / beta)
            else:                          # Carter (1926): 1 - (1 - beta/2)^2 over beta
                sat = np.where(beta < 2, (1 - (1 - beta / 2) ** 2) / beta, 1 / beta)
            if side == 1:
                Fy, Fx_r = -fy * sat, -fx * sat
            else:
                Fy = Fy - fy * sat
                Fx_l = -fx * sat
        np.testing.assert_allclose(Fc[w], Fy, rtol=1e-10)
        np.testing.assert_allclose(Mc[w], v.contact_semi_distance_m * (Fx_r - Fx_l), rtol=1e-10)


@pytest.mark.parametrize("damper,creep", FAMILIES)
def test_every_family_kernel_matches_numpy_reference(vehicle, levels, damper, creep):
    """Two routes for every family: kernel and numpy path, 4 runs over four track spectra, 1.5 s.

    Bound as tests/railsim/test_kernel.py: states within 1e-11 of their scale (measured <= 7e-14).
    """
    v = dataclasses.replace(vehicle, damper_model=damper, creep_model=creep)
    base = SimulatorSettings(settle_s=0.5)
    sims = {e: Simulator(v, levels, dataclasses.replace(base, engine=e)) for e in ("numpy", "numba")}
    specs = [RunSpec(f"f{i}", kmh / 3.6, 1.0, AdhesionProfile.constant(lev), track_seed=1001 + i, track_spectrum=sp)
             for i, (kmh, lev, sp) in enumerate([(60, "dry", "fra4"), (120, "wet", "b176_high"),
                                                 (200, "low", "fra6"), (220, "very_low", "b176_low")])]
    X = {e: s.simulate_batch(specs, record=False) for e, s in sims.items()}
    scale = np.abs(X["numpy"]).max(axis=1, keepdims=True) + 1e-30
    assert np.all(np.isfinite(X["numba"]))
    assert np.max(np.abs(X["numba"] - X["numpy"]) / scale) < 1e-11
    if damper == "viscous":
        assert np.all(X["numba"][list(DAMPER_FORCE)] == 0.0)  # viscous: no damper force state


@pytest.mark.parametrize("damper", DAMPER_MODELS)
def test_every_family_critical_speed_above_220_kmh_at_dry(vehicle, levels, damper):
    """docs/simulator.md: linear critical speed at dry per damper family (the creep families share the slope).

    Measured: friction 302, viscous 367, hydraulic 429 km/h; very low adhesion: none below 1080 km/h.
    """
    v = dataclasses.replace(vehicle, damper_model=damper)
    model = PlanViewModel(v, contact_patch(v))
    vc = 3.6 * critical_speed_m_s(model, creep_slope_factor(levels["dry"]), tol_m_s=0.5)
    assert vc > 220.0


def test_blowoff_damper_rate_is_the_bilinear_maxwell_law(vehicle):
    """Two routes: the RHS's damper-force rate against k_s (b_d u' - v(F)) written out, v the bilinear law."""
    v = dataclasses.replace(vehicle, damper_model="blowoff")
    model = PlanViewModel(v, contact_patch(v))
    c, r, Fb, ks, b = (v.yaw_damper_damping_N_s_m, v.yaw_damper_blowoff_ratio,
                       v.yaw_damper_damping_N_s_m * v.yaw_damper_blowoff_speed_m_s,
                       v.yaw_damper_series_stiffness_N_m, v.yaw_damper_arm_m)

    def valve(F):  # relative speed of the damper's ends that a force F needs [m/s]
        return F / c if abs(F) <= Fb else np.sign(F) * (Fb / c + (abs(F) - Fb) / (r * c))

    p4 = [np.full((4, 1), x) for x in (0.3, 0.4, 0.6, 1.0, 0.4)]  # mu0, A, B, kA, kS (any: no creepage here)
    packed = model.pack_inputs(np.array([50.0]), *p4)
    for F, dpsi in ((0.5 * Fb, 0.01), (1.5 * Fb, 0.03), (-3.0 * Fb, -0.02), (-0.9 * Fb, 0.05)):
        X = np.zeros((N_STATES, 1))
        X[DAMPER_FORCE[0], 0] = F
        X[VEL + PSI_BOGIE[0], 0] = dpsi
        dX = model.rhs_fast(X, np.zeros((4, 1)), np.zeros((4, 1)), packed)
        assert dX[DAMPER_FORCE[0], 0] == pytest.approx(ks * (b * dpsi - valve(F)), rel=1e-12)


def test_blowoff_valve_at_work_kernel_matches_numpy(vehicle, levels):
    """Two routes with the valve open for most of the run (blow-off at 300 N): kernel against numpy, and the
    run no longer the hydraulic damper's."""
    specs = [RunSpec(f"b{i}", kmh / 3.6, 1.0, AdhesionProfile.constant(lev), track_seed=1001 + i)
             for i, (kmh, lev) in enumerate([(120, "wet"), (220, "very_low")])]
    X = {}
    for damper in ("blowoff", "hydraulic"):
        v = dataclasses.replace(vehicle, damper_model=damper, yaw_damper_blowoff_speed_m_s=1e-3)  # F_o = 300 N
        for e in ("numpy", "numba"):
            sim = Simulator(v, levels, SimulatorSettings(settle_s=0.5, engine=e))
            X[damper, e] = sim.simulate_batch(specs, record=False)
    scale = np.abs(X["blowoff", "numpy"]).max(axis=1, keepdims=True) + 1e-30
    assert np.max(np.abs(X["blowoff", "numba"] - X["blowoff", "numpy"]) / scale) < 1e-11
    assert np.abs(X["hydraulic", "numpy"][list(DAMPER_FORCE)]).max() > 300.0  # the hydraulic damper exceeds it
    assert not np.allclose(X["blowoff", "numpy"], X["hydraulic", "numpy"], rtol=1e-3)


def test_hydraulic_damper_tends_to_viscous_for_a_stiff_mount(vehicle):
    """Two routes: the Maxwell element with a very stiff mount has the viscous damper's eigenvalues."""
    visc = dataclasses.replace(vehicle, damper_model="viscous")
    hyd = dataclasses.replace(vehicle, damper_model="hydraulic", yaw_damper_series_stiffness_N_m=1e11)
    ev = {}
    for name, v in (("viscous", visc), ("hydraulic", hyd)):
        A = state_matrix(PlanViewModel(v, contact_patch(v)), 50.0, 0.7)
        lam = np.linalg.eigvals(A)
        lam = lam[(np.abs(lam) > 1e-6) & (np.abs(lam) < 2000.0)]  # drop the mount's own fast pole
        ev[name] = np.sort_complex(lam[lam.imag > 1e-6])
    np.testing.assert_allclose(ev["hydraulic"], ev["viscous"], rtol=1e-3)


def test_track_spectra_psd_and_realisation():
    # FRA at Omega_c: k A / (2 Omega_c^2) cm^2/(rad/m) = 1e-4 that in m^2/(rad/m) (Hamid & Yang 1981 form)
    for name, a in FRA_ALIGNMENT_A_CM2.items():
        assert spectrum_psd(name, FRA_OMEGA_C) == pytest.approx(1e-4 * 0.25 * a / (2 * FRA_OMEGA_C**2), rel=1e-12)
    assert fra_alignment_psd(1.0, 0.3027) > fra_alignment_psd(1.0, 0.0762) > fra_alignment_psd(1.0, 0.0339)
    # two routes: the realisation's band variance against the integral of the PSD over the band
    omega = np.linspace(2 * np.pi / 70, 2 * np.pi / 3, 20001)
    for name in TRACK_SPECTRA:
        t = generate_alignment(np.random.default_rng(5), 30000.0, spectrum=name)
        var = np.trapezoid(spectrum_psd(name, omega), omega)
        assert band_rms_m(t) == pytest.approx(np.sqrt(var), rel=0.02)
    # the default spectrum is today's arithmetic, bit for bit
    a = generate_alignment(np.random.default_rng(9), 500.0)
    b = generate_alignment(np.random.default_rng(9), 500.0, spectrum="b176_low")
    assert np.array_equal(a.alignment_m, b.alignment_m)
    with pytest.raises(ValueError, match="unknown track spectrum 'fra9'"):
        generate_alignment(np.random.default_rng(9), 500.0, spectrum="fra9")


def test_fleet_runs_metadata_and_batch_independence(vehicle, levels, ranges):
    sim = Simulator(vehicle, levels, SimulatorSettings(settle_s=0.2))
    cars = [draw_vehicle(vehicle, ranges, n, levels) for n in (1, 2, 7)]
    specs = [RunSpec(f"v{i}", 150 / 3.6, 0.5, AdhesionProfile.constant("wet"), track_seed=1002, noise_seed=9 + i,
                     vehicle=car, track_spectrum=sp)
             for i, (car, sp) in enumerate(zip(cars + [None], ["fra5", "b176_low", "b176_high", None]))]
    mixed = sim.simulate(specs)
    alone = [sim.simulate([sp])[0] for sp in specs]
    for a, b in zip(mixed, alone):
        for name, col in a.columns.items():
            np.testing.assert_array_equal(b.columns[name], col, err_msg=name)
    m = mixed[0].metadata
    assert (m["vehicle_id"], m["damper_model"], m["creep_model"], m["track_spectrum"], m["variant_seed"]) == (
        "mk3-001", "friction", "polach", "fra5", 7001)
    assert json.loads(m["vehicle_params_json"])["conicity"] == cars[0].params.conicity
    assert m["accelerometer_offset_m"] == cars[0].params.bogie_accelerometer_offset_m
    assert mixed[2].metadata["damper_model"] == "hydraulic" and mixed[2].metadata["creep_model"] == "kalker_she"
    nom = mixed[3].metadata
    assert (nom["vehicle_id"], nom["damper_model"], nom["creep_model"], nom["track_spectrum"], nom["variant_seed"]) == (
        "mk3-000", "friction", "polach", "b176_low", 0)
    # the body-IMU gyro: a gyro channel with its truth, the body yaw velocity state
    assert SENSOR_CHANNELS["body_yaw_rate_rad_s"] == ("vpsi_body", "gyro")
    assert "body_yaw_rate_rad_s" in mixed[0].columns and np.abs(mixed[0].columns["true_body_yaw_rate_rad_s"]).max() > 0


def _fleet_specs(vehicle, levels, ranges, duration_s):
    """Thirteen runs: the nominal vehicle and the twelve first drawn ones (every damper x creep family once)."""
    cars = [None] + [draw_vehicle(vehicle, ranges, n, levels) for n in range(1, 1 + len(FAMILIES))]
    cells = [(60, "dry"), (120, "wet"), (200, "low"), (220, "very_low"), (160, "dry"), (90, "low"), (180, "wet"),
             (140, "very_low"), (210, "dry"), (100, "wet"), (150, "low"), (190, "very_low"), (80, "dry")]
    return [RunSpec(f"m{i}", kmh / 3.6, duration_s, AdhesionProfile.constant(lev), track_seed=1001 + i,
                    noise_seed=3 + i, vehicle=car) for i, (car, (kmh, lev)) in enumerate(zip(cars, cells))]


def test_mixed_batch_in_one_kernel_pass_matches_numpy_reference(vehicle, levels, ranges):
    """Two routes: one kernel pass over ten vehicles (per-run parameters and family switches) against the
    numpy path (one pass per vehicle); states within 1e-11 of their scale, the bound of tests/railsim/test_kernel.py.
    """
    specs = _fleet_specs(vehicle, levels, ranges, 1.0)
    assert {(sp.vehicle.params.damper_model, sp.vehicle.params.creep_model) for sp in specs[1:]} == set(FAMILIES)
    base = SimulatorSettings(settle_s=0.5)
    sims = {e: Simulator(vehicle, levels, dataclasses.replace(base, engine=e)) for e in ("numpy", "numba")}
    X = {e: s.simulate_batch(specs, record=False) for e, s in sims.items()}
    scale = np.abs(X["numpy"]).max(axis=1, keepdims=True) + 1e-30
    assert np.all(np.isfinite(X["numba"]))
    assert np.max(np.abs(X["numba"] - X["numpy"]) / scale) < 1e-11


def test_mixed_batch_is_bit_identical_to_each_vehicle_alone(vehicle, levels, ranges):
    """A mixed batch's union sparsity pattern only adds exact zeros: every run's states and record bit for bit."""
    specs = _fleet_specs(vehicle, levels, ranges, 0.5)
    sim = Simulator(vehicle, levels, SimulatorSettings(settle_s=0.2))
    X = sim.simulate_batch(specs, record=False)
    for r, sp in enumerate(specs):
        assert np.array_equal(sim.simulate_batch([sp], record=False)[:, 0], X[:, r]), sp.run_id
    sim.simulate_batch(specs, keep_raw=True)
    raw = sim.last_raw_record
    for r, sp in enumerate(specs[::3]):
        sim.simulate_batch([sp], keep_raw=True)
        assert np.array_equal(sim.last_raw_record[:, :, 0], raw[:, :, 3 * r]), sp.run_id


def test_one_run_kernel_is_bit_identical_to_the_batch_kernel(vehicle, levels, ranges, monkeypatch):
    """Two routes: the small-batch path (railsim.kernel.rk4_chunk_one, scalar per run) against the batch kernel,
    every family: final states and the 1 kHz record bit for bit (same operations in the same order)."""
    import railsim.simulator as simulator_module

    specs = _fleet_specs(vehicle, levels, ranges, 0.5)
    sim = Simulator(vehicle, levels, SimulatorSettings(settle_s=0.2))
    X = sim.simulate_batch(specs, record=False)
    sim.simulate_batch(specs, keep_raw=True)
    raw = sim.last_raw_record
    monkeypatch.setattr(simulator_module, "SMALL_BATCH", len(specs) + 1)
    assert np.array_equal(sim.simulate_batch(specs, record=False), X)
    sim.simulate_batch(specs, keep_raw=True)
    assert np.array_equal(sim.last_raw_record, raw)
