"""Tests of the 14-DOF right-hand side and the RK4 integrator (railsim.dynamics, railsim.integrate)."""

import numpy as np
import pytest
from scipy.linalg import expm

from railsim.contact import contact_patch
from railsim.creep import polach_creep_forces
from railsim.dynamics import (DAMPER_FORCE, N_DOF, N_STATES, PSI_BODY, PSI_BOGIE, PSI_WS, VEL, Y_WS,
                              CreepInputs, PlanViewModel, suspension_matrices)
from railsim.integrate import rk4_integrate


@pytest.fixture(scope="module")
def model(vehicle):
    return PlanViewModel(vehicle, contact_patch(vehicle))


def _inputs(level, n, speed_m_s=55.0):
    return CreepInputs(np.full(n, speed_m_s), *(np.full((4, n), getattr(level, k))
                                                 for k in ("mu0", "kA", "kS", "A", "B_s_m")))


def test_state_layout_is_a_permutation():
    idx = [0, 1, *PSI_BOGIE, *Y_WS, *PSI_WS, 2, 3]
    assert sorted(idx) == list(range(N_DOF))
    assert N_STATES == 2 * N_DOF + len(DAMPER_FORCE)


def test_suspension_matrices_symmetric_positive_semidefinite(vehicle):
    K, C = suspension_matrices(vehicle)
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-6)
    np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-9)
    assert np.linalg.eigvalsh(K).min() > -1e-3 * np.abs(K).max() * 1e-6
    # rigid lateral translation of the whole vehicle stretches no suspension element
    q = np.zeros(N_DOF)
    q[[0, 2, 3, *Y_WS]] = 1.0
    np.testing.assert_allclose(K @ q, 0.0, atol=1e-6)


@pytest.mark.parametrize("name", ["dry", "very_low"])
def test_symmetric_polach_kernel_matches_per_wheel_library(model, levels, rng, name):
    """Two routes: the simulator's one-resultant-per-wheelset kernel and railsim.creep per wheel."""
    n = 16
    lev = levels[name]
    X = np.zeros((N_STATES, n))
    X[list(Y_WS)] = rng.normal(0, 3e-3, (4, n))
    X[list(PSI_WS)] = rng.normal(0, 1e-3, (4, n))
    X[[VEL + i for i in Y_WS]] = rng.normal(0, 0.05, (4, n))
    X[[VEL + i for i in PSI_WS]] = rng.normal(0, 0.05, (4, n))
    yt = rng.normal(0, 2e-3, (4, n))
    V = 55.0
    Fc, Mc = model.creep(X, yt, _inputs(lev, n, V).pack(model))
    yw, pw = X[list(Y_WS)], X[list(PSI_WS)]
    xi_y = X[[VEL + i for i in Y_WS]] / V - pw
    xi_x = model.lam * (yw - yt) / model.r0 + model.l * X[[VEL + i for i in PSI_WS]] / V
    args = (V, model.wheel_load_N, model.patch, lev.mu0, lev.kA, lev.kS, lev.A, lev.B_s_m)
    FxR, FyR = polach_creep_forces(xi_x, xi_y, *args)
    FxL, FyL = polach_creep_forces(-xi_x, xi_y, *args)
    np.testing.assert_allclose(Fc, FyR + FyL, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(Mc, model.l * (FxR - FxL), rtol=1e-12, atol=1e-9)


def test_single_run_rhs_equals_batched(model, levels, rng):
    n = 5
    X = rng.normal(0, 1e-3, (N_STATES, n))
    yt = rng.normal(0, 1e-3, (4, n))
    inp = _inputs(levels.wet, n)
    dX = model.rhs_batch(X, yt, inp)
    for r in range(n):
        one = CreepInputs(inp.speed_m_s[r:r + 1], *(getattr(inp, k)[:, r:r + 1]
                                                    for k in ("mu0", "kA", "kS", "A", "B_s_m")))
        d1 = model.rhs(0.0, X[:, r], lambda t: yt[:, r], lambda t: one)
        np.testing.assert_allclose(d1, dX[:, r], rtol=1e-12, atol=1e-12)


def test_damper_force_saturates_at_breakout(model, vehicle, levels):
    """Elasto-plastic element: slope k_d b_d at first, bounded by the breakout force when driven far."""
    X = np.zeros((N_STATES, 1))
    rate = 0.05  # bogie 1 yaw rate against the body [rad/s]
    h, F = 1e-4, 0.0
    inp = _inputs(levels.dry, 1)
    for _ in range(2000):  # 0.2 s: damper travel 12 mm, twice the ~6 mm elastic range
        X[VEL + PSI_BOGIE[0], 0] = rate
        X[DAMPER_FORCE[0], 0] = F
        dX = model.rhs_batch(X, np.zeros((4, 1)), inp)
        F += h * dX[DAMPER_FORCE[0], 0]
    assert 0.9 * vehicle.yaw_damper_breakout_N < F <= vehicle.yaw_damper_breakout_N * (1 + 1e-9)
    # elastic slope at zero force: dF/dt = k_d b_d psi' (Wen 1976)
    X[DAMPER_FORCE[0], 0] = 0.0
    dX = model.rhs_batch(X, np.zeros((4, 1)), inp)
    expected = vehicle.yaw_damper_stiffness_N_m * vehicle.yaw_damper_arm_m * rate
    np.testing.assert_allclose(dX[DAMPER_FORCE[0], 0], expected, rtol=1e-12)
    assert dX[VEL + PSI_BODY, 0] == pytest.approx(0.0, abs=1e-12)


def test_rk4_fourth_order_against_matrix_exponential():
    """RK4 on x' = A x against expm(A t): error falls ~16x when h halves (order 4)."""
    A = np.array([[0.0, 1.0], [-(2 * np.pi * 3) ** 2, -2.0]])
    x0 = np.array([[1.0], [0.0]])
    exact = expm(A * 0.5) @ x0
    errs = []
    for h in (1e-2, 5e-3):
        xs = rk4_integrate(lambda X, u: A @ X, x0, h, int(round(0.5 / h)), lambda t: None)
        errs.append(np.abs(xs[-1] - exact).max())
    assert errs[1] < 1e-4
    assert 12.0 < errs[0] / errs[1] < 20.0
