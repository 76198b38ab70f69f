"""Tests of the linearised 14-DOF model (railsim.linear): docs/simulator.md checks."""

import numpy as np
import pytest

from railsim import linear as L
from railsim.contact import contact_patch
from railsim.dynamics import N_STATES, CreepInputs, PlanViewModel


@pytest.fixture(scope="module")
def model(vehicle):
    return PlanViewModel(vehicle, contact_patch(vehicle))


def test_klingel_wavelength_from_free_wheelset_eigenvalues(vehicle, model):
    # closed form 2 pi sqrt(r0 l / lambda) = 10.16 m (docs/simulator.md, Klingel 1883) with r0 = 0.457 m,
    # l = 0.75 m, lambda = 0.131; suspension removed, linear (Kalker) creep, low speed
    expected_m = 10.16
    wl = L.kinematic_wavelength_from_eigen_m(vehicle, model.patch.f11_N, model.patch.f22_N, speed_m_s=2.0)
    assert wl == pytest.approx(expected_m, rel=0.02)
    assert vehicle.kinematic_wavelength_m == pytest.approx(expected_m, rel=1e-3)


@pytest.mark.parametrize("damper", ["stuck", "slipping"])
def test_body_lateral_mode_in_design_band(model, levels, damper):
    # docs/simulator.md: body lateral and yaw modes on the secondary suspension in 0.55-0.8 Hz
    A = L.state_matrix(model, 200 / 3.6, L.creep_slope_factor(levels.dry), damper=damper)
    body = [m for m in L.modes(A) if m.dominant_dof in ("body_lateral", "body_yaw") and m.frequency_Hz < 2]
    lateral = min(body, key=lambda m: m.frequency_Hz)
    assert 0.55 <= lateral.frequency_Hz <= 0.8


def test_body_yaw_mode_in_design_band_with_damper_sliding(model, levels):
    # docs/simulator.md band 0.55-0.8 Hz; holds with the friction damper sliding (no series stiffness).
    # With the damper stuck its 2.9 MN m/rad series stiffness raises it to ~0.83 Hz (docs/simulator.md).
    A = L.state_matrix(model, 200 / 3.6, L.creep_slope_factor(levels.dry), damper="slipping")
    yaw = [m for m in L.modes(A) if m.dominant_dof == "body_yaw" and m.frequency_Hz < 2]
    assert len(yaw) == 1
    assert 0.55 <= yaw[0].frequency_Hz <= 0.8


@pytest.mark.parametrize("name", ["dry", "wet", "low", "very_low"])
@pytest.mark.parametrize("damper", ["stuck", "slipping"])
def test_stable_at_200_kmh_in_every_level(model, levels, name, damper):
    # docs/simulator.md / issue 2: a 200 km/h coach is stable in all four adhesion levels
    A = L.state_matrix(model, 200 / 3.6, L.creep_slope_factor(levels[name]), damper=damper)
    assert L.max_growth_rate(A) < -0.1


def test_critical_speeds_above_200_kmh(model, levels):
    # docs/simulator.md: a linear check with K_gy = 0.65 MN/m gives ~280 km/h dry, ~390 km/h very low
    # (ours, damper sliding: ~261 and ~388 km/h; stuck: ~302 km/h and none below 720 km/h)
    dry = 3.6 * L.critical_speed_m_s(model, L.creep_slope_factor(levels.dry), 30, 150, tol_m_s=0.5,
                                     damper="slipping")
    vlow = 3.6 * L.critical_speed_m_s(model, L.creep_slope_factor(levels.very_low), 30, 150, tol_m_s=0.5,
                                      damper="slipping")
    assert 200 < dry < 350
    assert 300 < vlow < 480
    assert vlow > dry


@pytest.mark.parametrize("name", ["dry", "very_low"])
def test_linear_matrix_equals_finite_difference_jacobian_of_nonlinear_rhs(model, levels, name):
    """Two routes: the analytic linear model and a central-difference Jacobian of the Polach RHS at 0."""
    lev = levels[name]
    V = 200 / 3.6
    inp = CreepInputs(np.array([V]), *(np.full((4, 1), getattr(lev, k)) for k in ("mu0", "kA", "kS", "A", "B_s_m")))
    zeros = np.zeros((4, 1))

    def f(x):
        return model.rhs_batch(x.reshape(N_STATES, 1), zeros, inp)[:, 0]

    J = L.finite_difference_jacobian(f, np.zeros(N_STATES), step=1e-9)
    A = L.state_matrix(model, V, L.creep_slope_factor(lev))
    scale = np.abs(A).max(axis=1, keepdims=True) + 1.0
    np.testing.assert_allclose(J / scale, A / scale, rtol=0, atol=1e-6)
    ev_J = np.sort_complex(np.linalg.eigvals(J))
    ev_A = np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(ev_J, ev_A, rtol=1e-4, atol=1e-4)
