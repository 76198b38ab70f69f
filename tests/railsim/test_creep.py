"""Tests of railsim.creep: Polach's creep law against Kalker's linear law and its limits."""

import warnings

import numpy as np
import pytest

from railsim.contact import contact_patch
from railsim.creep import initial_slope_N, kalker_linear_forces, polach_creep_forces
from railsim.params import AdhesionLevel

SPEED_M_S = 200 / 3.6


@pytest.fixture(scope="module")
def patch():
    from pipeline.config import load_vehicle

    return contact_patch(load_vehicle())


def _forces(patch, level, xi_x, xi_y, speed=SPEED_M_S, Q=None):
    Q = patch.wheel_load_N if Q is None else Q
    return polach_creep_forces(xi_x, xi_y, speed, Q, patch, level.mu0, level.kA, level.kS, level.A, level.B_s_m)


@pytest.mark.parametrize("level", list(AdhesionLevel))
def test_initial_slope_equals_reduced_kalker(patch, levels, level):
    # small-creepage limit (Polach 2005, eq. 11): dF/dxi = (kA + kS)/2 f11 (x) or f22 (y)
    p = levels[level]
    h = 1e-9  # central difference through zero; the law is smooth there
    for direction, f in (("x", patch.f11_N), ("y", patch.f22_N)):
        xi = np.array([h, -h])
        Fx, Fy = _forces(patch, p, xi, 0 * xi) if direction == "x" else _forces(patch, p, 0 * xi, xi)
        F = Fx if direction == "x" else Fy
        slope = -(F[0] - F[1]) / (2 * h)
        assert slope == pytest.approx(0.5 * (p.kA + p.kS) * f, rel=1e-6)
        assert slope == pytest.approx(initial_slope_N(patch, p.kA, p.kS, direction), rel=1e-6)


def test_initial_slopes_match_paper(patch, levels):
    # seed paper sec. II-B: f11 = f22 = 5.77 MN dry, 0.339 MN very low ((kA + kS)/2 x Kalker's f11 is to match within 3 %)
    assert initial_slope_N(patch, levels.dry.kA, levels.dry.kS) == pytest.approx(5.77e6, rel=0.03)
    assert initial_slope_N(patch, levels.very_low.kA, levels.very_low.kS) == pytest.approx(0.339e6, rel=0.03)
    # the levels are ordered in initial slope (configs/adhesion_levels.yaml: about 5.7, 1.6, 0.65, 0.34 MN)
    slopes = [initial_slope_N(patch, p.kA, p.kS) for p in levels.as_list()]
    assert np.all(np.diff(slopes) < 0)
    np.testing.assert_allclose(slopes, [5.7e6, 1.6e6, 0.65e6, 0.34e6], rtol=0.05)


@pytest.mark.parametrize("level", list(AdhesionLevel))
def test_small_creepage_limit_in_combined_creep(patch, levels, level):
    # by construction the linear limit holds in every direction: F = (kA+kS)/2 x Kalker linear
    p = levels[level]
    rng = np.random.default_rng(7)
    xi_x, xi_y = 1e-9 * rng.standard_normal((2, 50))
    Fx, Fy = _forces(patch, p, xi_x, xi_y)
    Lx, Ly = kalker_linear_forces(xi_x, xi_y, patch)
    np.testing.assert_allclose(Fx, 0.5 * (p.kA + p.kS) * Lx, rtol=1e-6)
    np.testing.assert_allclose(Fy, 0.5 * (p.kA + p.kS) * Ly, rtol=1e-6)


def test_saturation_at_mu_Q(patch, levels):
    # large creepage: |F| -> mu Q with mu = mu0 [(1 - A) exp(-B s V) + A] (Polach 2005, eq. 14)
    p = levels.dry
    for s, V in ((0.5, 0.1), (0.5, SPEED_M_S), (5.0, SPEED_M_S)):
        theta = np.linspace(0, 2 * np.pi, 13)
        Fx, Fy = _forces(patch, p, s * np.cos(theta), s * np.sin(theta), speed=V)
        mu = p.mu0 * ((1 - p.A) * np.exp(-p.B_s_m * s * V) + p.A)
        np.testing.assert_allclose(np.hypot(Fx, Fy), mu * patch.wheel_load_N, rtol=0.02)
    # at high slip speed the ceiling falls to A mu0
    Fx, _ = _forces(patch, p, 5.0, 0.0)
    assert -Fx == pytest.approx(p.A * p.mu0 * patch.wheel_load_N, rel=0.02)


def test_force_is_odd_and_opposes_creepage(patch, levels):
    rng = np.random.default_rng(11)
    xi_x, xi_y = 10 ** rng.uniform(-7, -1, (2, 200)) * rng.choice([-1, 1], (2, 200))
    for p in levels.as_list():
        Fx, Fy = _forces(patch, p, xi_x, xi_y)
        Gx, Gy = _forces(patch, p, -xi_x, -xi_y)
        np.testing.assert_allclose(Gx, -Fx, rtol=1e-14, atol=0)
        np.testing.assert_allclose(Gy, -Fy, rtol=1e-14, atol=0)
        assert np.all(Fx * xi_x < 0) and np.all(Fy * xi_y < 0)  # power is dissipated
        # never above the friction ceiling mu0 Q
        assert np.all(np.hypot(Fx, Fy) <= p.mu0 * patch.wheel_load_N * (1 + 1e-12))


def test_zero_creepage_is_finite_without_warnings(patch, levels):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Fx, Fy = _forces(patch, levels.dry, np.zeros((8, 3)), np.zeros((8, 3)))
        Fx1, Fy1 = _forces(patch, levels.dry, np.array([0.0, 1e-300, 0.0]), np.array([0.0, 0.0, -1e-300]))
    assert Fx.shape == (8, 3) and np.all(Fx == 0) and np.all(Fy == 0)
    assert np.all(np.isfinite(Fx1)) and np.all(np.isfinite(Fy1))


def test_parameters_broadcast_per_run(patch, levels):
    # each column (run) its own level: same as evaluating each run alone
    xi_x = np.linspace(-3e-3, 3e-3, 8)[:, None] * np.ones((1, 4))
    xi_y = np.linspace(2e-3, -1e-3, 8)[:, None] * np.ones((1, 4))
    params = levels.as_list()
    arr = {k: np.array([getattr(p, k) for p in params]) for k in ("mu0", "kA", "kS", "A", "B_s_m")}
    Fx, Fy = polach_creep_forces(xi_x, xi_y, SPEED_M_S, patch.wheel_load_N, patch, **arr)
    for j, p in enumerate(params):
        fx, fy = _forces(patch, p, xi_x[:, j], xi_y[:, j])
        np.testing.assert_allclose(Fx[:, j], fx, rtol=1e-14)
        np.testing.assert_allclose(Fy[:, j], fy, rtol=1e-14)


def test_smooth_near_zero(patch, levels):
    # F/xi falls smoothly and monotonically from the initial slope (no branch switch, no noise)
    p = levels.dry
    xi = np.logspace(-14, -3, 221)
    Fx, _ = _forces(patch, p, xi, 0 * xi)
    ratio = -Fx / xi / initial_slope_N(patch, p.kA, p.kS)
    assert np.all(np.diff(ratio) <= 1e-15)
    np.testing.assert_allclose(ratio[:100], 1.0, rtol=1e-9)


def test_kalker_linear_and_bad_direction(patch):
    Fx, Fy = kalker_linear_forces(1e-3, -2e-3, patch)
    assert Fx == pytest.approx(-patch.f11_N * 1e-3, rel=1e-15)
    assert Fy == pytest.approx(2e-3 * patch.f22_N, rel=1e-15)
    with pytest.raises(ValueError, match="direction"):
        initial_slope_N(patch, 1.0, 0.4, "z")
