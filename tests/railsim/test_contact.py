"""Tests of railsim.contact: Hertz ellipse and Kalker's coefficient table."""

import numpy as np
import pytest
from scipy.integrate import quad

from railsim.contact import (
    KALKER_G,
    KALKER_NU,
    KALKER_TABLE_A_GT_B,
    KALKER_TABLE_A_LT_B,
    contact_patch,
    hertz_semi_axes,
    kalker_coefficients,
)


def test_hertz_sphere_on_plane_closed_form():
    # closed form (Johnson 1985, eq. 3.3): a = b = (3 N R / (4 E*))^(1/3), R = 1/(2A)
    R, E_star, N = 0.5, 1.15e11, np.array([1e3, 4.24e4, 1e5])
    a, b = hertz_semi_axes(1 / (2 * R), 1 / (2 * R), E_star, N)
    expected = np.cbrt(3 * N * R / (4 * E_star))
    np.testing.assert_allclose(a, expected, rtol=1e-12)
    np.testing.assert_allclose(b, expected, rtol=1e-12)


@pytest.mark.parametrize("A, B", [(1.0, 2.0), (1.094, 1.667), (3.0, 1.0), (1.0, 50.0)])
def test_hertz_satisfies_integral_form(A, B):
    # second route (Johnson 1985, eqs. 3.66-3.67): for the ellipsoidal pressure of load N,
    # A = 3N/(4 pi E*) int_0^inf dw / ((a^2+w)^3/2 (b^2+w)^1/2 w^1/2), B likewise with a <-> b
    E_star, N = 1.154e11, 42.4e3
    a, b = (float(v) for v in hertz_semi_axes(A, B, E_star, N))
    k = 3 * N / (4 * np.pi * E_star)

    def curvature(p, q):
        def f(u):  # w = u^2
            return 2.0 / ((p**2 + u * u) ** 1.5 * (q**2 + u * u) ** 0.5)

        return k * quad(f, 0, np.inf, epsabs=0, epsrel=1e-11, limit=200)[0]

    np.testing.assert_allclose(curvature(a, b), A, rtol=1e-7)
    np.testing.assert_allclose(curvature(b, a), B, rtol=1e-7)
    assert (a > b) == (A < B)  # longer axis along the flatter direction


def test_mk3_contact_patch_matches_design(vehicle):
    # configs/vehicles/mk3.yaml: 0.457 m wheel on a 0.30 m crown at 42.4 kN, E = 210 GPa, nu = 0.3:
    # a ~ 5.4 mm, b ~ 4.1 mm, f11 ~ 8.2 MN; quoted to 2 digits, so 2 % / 3 % tolerance.
    p = contact_patch(vehicle)
    assert p.wheel_load_N == pytest.approx(42.4e3, rel=2e-3)
    assert p.a_m == pytest.approx(5.4e-3, rel=0.02)
    assert p.b_m == pytest.approx(4.1e-3, rel=0.02)
    assert p.f11_N == pytest.approx(8.2e6, rel=0.03)
    assert p.shear_modulus_Pa == pytest.approx(210e9 / 2.6, rel=1e-12)
    ab = p.a_m * p.b_m
    assert p.f22_N == pytest.approx(p.shear_modulus_Pa * ab * p.C22, rel=1e-12)
    assert p.f23_Nm == pytest.approx(p.shear_modulus_Pa * ab**1.5 * p.C23, rel=1e-12)


def test_contact_patch_load_scaling(vehicle):
    # Hertz: a, b ~ N^(1/3), so f11 ~ N^(2/3) at fixed a/b
    p1 = contact_patch(vehicle, 20e3)
    p2 = contact_patch(vehicle, 160e3)
    np.testing.assert_allclose(p2.a_m / p1.a_m, 2.0, rtol=1e-10)
    np.testing.assert_allclose(p2.f11_N / p1.f11_N, 4.0, rtol=1e-10)
    with pytest.raises(ValueError, match="wheel_load_N"):
        contact_patch(vehicle, -1.0)


def test_kalker_nodes_returned_exactly():
    for gi, g in enumerate(KALKER_G):
        for ni, nu in enumerate(KALKER_NU):
            got = kalker_coefficients(nu, g)
            np.testing.assert_array_equal(np.array(got), KALKER_TABLE_A_LT_B[gi, :, ni])
            got = kalker_coefficients(nu, 1.0 / g)
            np.testing.assert_allclose(np.array(got), KALKER_TABLE_A_GT_B[gi, :, ni], rtol=1e-14)


def test_kalker_table_facts():
    # Kalker's table: the two halves share the a = b row; for nu = 0, C11 = C22 at every a/b
    np.testing.assert_array_equal(KALKER_TABLE_A_LT_B[-1], KALKER_TABLE_A_GT_B[-1])
    np.testing.assert_array_equal(KALKER_TABLE_A_LT_B[:, 0, 0], KALKER_TABLE_A_LT_B[:, 1, 0])
    np.testing.assert_array_equal(KALKER_TABLE_A_GT_B[:, 0, 0], KALKER_TABLE_A_GT_B[:, 1, 0])
    g = np.linspace(0.05, 9.5, 77)
    C11, C22, _ = kalker_coefficients(0.0, g)
    np.testing.assert_allclose(C11, C22, rtol=1e-14)
    # the table grows with a/b, except C11 at nu = 0.5, which dips from pi^2/2 to 4.80 at a/b = 0.3
    for nu in (0.0, 0.25, 0.5):
        C11, C22, C23 = kalker_coefficients(nu, g)
        for c in ((C11, C22, C23) if nu < 0.5 else (C22, C23)):
            assert np.all(np.diff(c) >= 0)
    c_lo, c_hi = np.array(kalker_coefficients(0.1, g)), np.array(kalker_coefficients(0.4, g))
    assert np.all(c_hi[[0, 2]] > c_lo[[0, 2]])


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.5])
def test_kalker_C11_limit_small_a_over_b(nu):
    # Kalker's asymptote (Kalker 1990, sec. 1.6): C11 -> pi^2 / (4 (1 - nu)), C22 -> pi^2/4 as a/b -> 0
    C11, C22, C23 = kalker_coefficients(nu, 1e-9)
    assert C11 == pytest.approx(np.pi**2 / (4 * (1 - nu)), rel=1e-8)
    assert C22 == pytest.approx(np.pi**2 / 4, rel=1e-8)
    assert abs(C23) < 1e-7
    # and the tabulated a/b = 0.1 node is already within 2 % of the limit
    row = KALKER_TABLE_A_LT_B[0, 0, list(KALKER_NU).index(nu)]
    assert row == pytest.approx(np.pi**2 / (4 * (1 - nu)), rel=0.02)


def test_kalker_linear_in_nu_between_nodes():
    # interpolation is linear in nu: nu = 0.3 is 0.8 x (nu=0.25) + 0.2 x (nu=0.5) at a node
    got = np.array(kalker_coefficients(0.3, 0.5))
    expected = 0.8 * KALKER_TABLE_A_LT_B[4, :, 1] + 0.2 * KALKER_TABLE_A_LT_B[4, :, 2]
    np.testing.assert_allclose(got, expected, rtol=1e-14)


def test_kalker_bad_input():
    with pytest.raises(ValueError, match="a_over_b"):
        kalker_coefficients(0.3, 20.0)
    with pytest.raises(ValueError, match="a_over_b"):
        kalker_coefficients(0.3, 0.0)
    with pytest.raises(ValueError, match="nu"):
        kalker_coefficients(0.6, 1.0)
    with pytest.raises(ValueError, match="N"):
        hertz_semi_axes(1.0, 1.0, 1e11, -5.0)
