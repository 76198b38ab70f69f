"""Wheel/rail contact patch: Hertz ellipse and Kalker's linear creep coefficients.

Pure numerics. ``contact_patch`` turns the vehicle's wheel
radius, rail crown radius and elastic constants into the contact ellipse
(semi-axes ``a_m`` along the rolling direction x, ``b_m`` lateral) and Kalker's
creep coefficients ``f11_N``, ``f22_N``, ``f23_Nm``, which the creep law
(:mod:`railsim.creep`) and the linear models use.

Glossary: ``A``, ``B`` curvature sums of the gap h = A x^2 + B y^2 [1/m];
``E_star`` contact modulus, 1/E* = sum over both bodies of (1 - nu^2)/E [Pa];
``G`` shear modulus [Pa]; ``C11``, ``C22``, ``C23`` Kalker's dimensionless
coefficients [-].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ellipe, ellipk

from railsim.params import VehicleParams

__all__ = [
    "ContactPatch",
    "KALKER_NU",
    "KALKER_G",
    "KALKER_TABLE_A_LT_B",
    "KALKER_TABLE_A_GT_B",
    "contact_patch",
    "hertz_semi_axes",
    "kalker_coefficients",
]

# ---------------------------------------------------------------------------
# Kalker's table of the linear-theory creep coefficients.
# Source: J.J. Kalker, "On the rolling contact of two elastic bodies in the
# presence of dry friction", PhD thesis, Delft (1967), table reproduced in
# Kalker, "Three-dimensional elastic bodies in rolling contact" (Kluwer 1990),
# Garg & Dukkipati, "Dynamics of railway vehicle systems" (1984), table 5.1,
# and Iwnicki (ed.), "Handbook of railway vehicle dynamics" (2006), ch. 4.
# Cross-checked against the copy of the same table in Vollebregt & Kalker's
# CONTACT code (subroutine ``linrol``); that copy's C23(nu=0.25, a/b=0.8) reads
# 1.15, a misprint: the row is monotone and the printed tables give 1.25.
# Layout: [row g = 0.1 ... 1.0][coefficient C11, C22, C23][nu = 0, 0.25, 0.5].
# The first block is for a/b <= 1 (g = a/b), the second for a/b >= 1 (g = b/a).
KALKER_NU = np.array([0.0, 0.25, 0.5])
KALKER_G = np.round(np.arange(1, 11) / 10.0, 10)
KALKER_TABLE_A_LT_B = np.array([
    # C11                 C22                 C23              # g = a/b
    [[2.51, 3.31, 4.85], [2.51, 2.52, 2.53], [0.334, 0.473, 0.731]],  # 0.1
    [[2.59, 3.37, 4.81], [2.59, 2.63, 2.66], [0.483, 0.603, 0.809]],  # 0.2
    [[2.68, 3.44, 4.80], [2.68, 2.75, 2.81], [0.607, 0.715, 0.889]],  # 0.3
    [[2.78, 3.53, 4.82], [2.78, 2.88, 2.98], [0.720, 0.823, 0.977]],  # 0.4
    [[2.88, 3.62, 4.83], [2.88, 3.01, 3.14], [0.827, 0.929, 1.07]],   # 0.5
    [[2.98, 3.72, 4.91], [2.98, 3.14, 3.31], [0.930, 1.03, 1.18]],    # 0.6
    [[3.09, 3.81, 4.97], [3.09, 3.28, 3.48], [1.03, 1.14, 1.29]],     # 0.7
    [[3.19, 3.91, 5.05], [3.19, 3.41, 3.65], [1.13, 1.25, 1.40]],     # 0.8
    [[3.29, 4.01, 5.12], [3.29, 3.54, 3.82], [1.23, 1.36, 1.51]],     # 0.9
    [[3.40, 4.12, 5.20], [3.40, 3.67, 3.98], [1.33, 1.47, 1.63]],     # 1.0
])
KALKER_TABLE_A_GT_B = np.array([
    # C11                 C22                 C23              # g = b/a
    [[10.7, 11.7, 12.9], [10.7, 12.8, 16.0], [12.2, 14.6, 18.0]],     # 0.1
    [[6.96, 7.78, 8.82], [6.96, 8.14, 9.79], [5.72, 6.63, 7.89]],     # 0.2
    [[5.57, 6.34, 7.34], [5.57, 6.40, 7.51], [3.79, 4.32, 5.01]],     # 0.3
    [[4.84, 5.57, 6.57], [4.84, 5.48, 6.31], [2.88, 3.24, 3.70]],     # 0.4
    [[4.37, 5.10, 6.11], [4.37, 4.90, 5.56], [2.35, 2.62, 2.96]],     # 0.5
    [[4.06, 4.78, 5.80], [4.06, 4.50, 5.04], [2.01, 2.23, 2.50]],     # 0.6
    [[3.82, 4.54, 5.58], [3.82, 4.21, 4.67], [1.76, 1.95, 2.18]],     # 0.7
    [[3.65, 4.36, 5.42], [3.65, 3.99, 4.39], [1.58, 1.75, 1.94]],     # 0.8
    [[3.51, 4.22, 5.30], [3.51, 3.81, 4.16], [1.44, 1.59, 1.77]],     # 0.9
    [[3.40, 4.12, 5.20], [3.40, 3.67, 3.98], [1.33, 1.47, 1.63]],     # 1.0
])


def _kalker_limit_row() -> np.ndarray:
    """Kalker's g = a/b -> 0 asymptotes: C11 = pi^2/(4(1-nu)), C22 = pi^2/4, C23 -> 0."""
    nu = KALKER_NU
    return np.array([np.pi**2 / (4 * (1 - nu)), np.full(3, np.pi**2 / 4), np.zeros(3)])


# One monotone axis t = a/b on [0, 1] followed by 2 - b/a on (1, 1.9]: rows in
# interpolation order, so a single np.interp call per (coefficient, nu) suffices.
_T_AXIS = np.concatenate([[0.0], KALKER_G, 2.0 - KALKER_G[::-1][1:]])
_T_ROWS = np.concatenate([_kalker_limit_row()[None], KALKER_TABLE_A_LT_B,
                          KALKER_TABLE_A_GT_B[::-1][1:]], axis=0)  # (20, 3 coef, 3 nu)


def kalker_coefficients(nu, a_over_b):
    """Kalker's linear-theory creep coefficients C11, C22, C23 from his table.

    Parameters
    ----------
    nu : float or array_like
        Poisson's ratio, 0 <= nu <= 0.5 [-].
    a_over_b : float or array_like
        Semi-axis ratio of the contact ellipse, a along the rolling direction,
        0 < a/b <= 10 [-]. Broadcast with ``nu``.

    Returns
    -------
    C11, C22, C23 : ndarray
        Longitudinal, lateral and lateral/spin coefficients [-].

    Notes
    -----
    Linear interpolation in nu between the nodes 0, 0.25, 0.5 and in g = a/b
    (a <= b) or g = b/a (a >= b) between the nodes 0.1 ... 1.0, exactly as the
    table is organised; table nodes are returned exactly. For a/b < 0.1 the
    interpolation runs to Kalker's asymptotes at a/b -> 0,
    C11 = pi^2 / (4 (1 - nu)), C22 = pi^2 / 4, C23 -> 0. For b/a < 0.1
    (a/b > 10) the coefficients grow without bound and this function raises.
    The coefficients enter f11 = G a b C11, f22 = G a b C22,
    f23 = G (ab)^(3/2) C23 (Kalker 1990).

    References
    ----------
    J.J. Kalker, Three-dimensional elastic bodies in rolling contact, Kluwer
    (1990); V.K. Garg and R.V. Dukkipati, Dynamics of railway vehicle systems,
    Academic Press (1984), table 5.1.

    Examples
    --------
    >>> C11, C22, C23 = kalker_coefficients(0.25, 1.0)
    >>> float(C11), float(C22), float(C23)
    (4.12, 3.67, 1.47)
    """
    nu, a_over_b = np.broadcast_arrays(np.asarray(nu, dtype=float), np.asarray(a_over_b, dtype=float))
    if np.any(~np.isfinite(a_over_b)) or np.any(a_over_b <= 0):
        raise ValueError(f"kalker_coefficients: a_over_b must be positive and finite, got {a_over_b!r}")
    if np.any(a_over_b > 10.0 + 1e-12):
        raise ValueError(f"kalker_coefficients: a_over_b = {np.max(a_over_b)!r} > 10 is beyond Kalker's table")
    if np.any((nu < 0) | (nu > 0.5)) or np.any(~np.isfinite(nu)):
        raise ValueError(f"kalker_coefficients: nu must be in [0, 0.5], got {nu!r}")
    t = np.where(a_over_b <= 1.0, a_over_b, 2.0 - 1.0 / np.maximum(a_over_b, 1.0))
    # interpolate in nu first (3 columns -> 1), then in t
    j = np.clip(np.floor(nu / 0.25).astype(int), 0, 1)
    w = (nu - KALKER_NU[j]) / 0.25
    out = []
    for c in range(3):
        col_lo = np.stack([np.interp(t, _T_AXIS, _T_ROWS[:, c, k]) for k in range(3)])  # (3 nu, ...)
        lo = np.take_along_axis(col_lo, j[None], axis=0)[0]
        hi = np.take_along_axis(col_lo, (j + 1)[None], axis=0)[0]
        out.append((1.0 - w) * lo + w * hi)
    return tuple(o[()] if o.ndim == 0 else o for o in out)


def _k_minus_e(m):
    """K(m) - E(m), with its series pi/4 m (1 + 3m/8 + 15m^2/64) for small m (no cancellation)."""
    m = np.asarray(m, dtype=float)
    series = np.pi / 4 * m * (1 + 3 * m / 8 + 15 * m**2 / 64)
    return np.where(m < 1e-4, series, ellipk(m) - ellipe(m))


def _e_over_1m_minus_k(m):
    """E(m)/(1 - m) - K(m), with its series pi/4 m (1 + 9m/8 + 75m^2/64) for small m."""
    m = np.asarray(m, dtype=float)
    series = np.pi / 4 * m * (1 + 9 * m / 8 + 75 * m**2 / 64)
    return np.where(m < 1e-4, series, ellipe(m) / (1 - m) - ellipk(m))


def hertz_semi_axes(A, B, E_star, N):
    """Semi-axes of the Hertz contact ellipse.

    Parameters
    ----------
    A, B : float or array_like
        Curvature sums of the undeformed gap h = A x^2 + B y^2, x the rolling
        direction [1/m]. For a wheel on a rail, A = 1/(2 r_wheel),
        B = 1/(2 R_crown) (conical tread: no transverse wheel curvature).
    E_star : float or array_like
        Contact modulus, 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 [Pa].
    N : float or array_like
        Normal load [N].

    Returns
    -------
    a, b : ndarray
        Semi-axes along x and y [m].

    Notes
    -----
    With the major semi-axis c_maj along the direction of the smaller curvature
    sum A_min, eccentricity e^2 = m = 1 - (c_min/c_maj)^2 and complete elliptic
    integrals K(m), E(m) (Johnson 1985, eqs. 3.69-3.72):

        A_max / A_min = [E(m)/(1 - m) - K(m)] / [K(m) - E(m)]
        c_maj^3 = 3 N [K(m) - E(m)] / (2 pi E* m A_min)

    The first equation is solved for m by vectorised bisection (60 halvings).
    For A = B it reduces to a = b = (3 N R / (4 E*))^(1/3), R = 1/(2A).

    References
    ----------
    K.L. Johnson, Contact mechanics, Cambridge University Press (1985), sec. 3.4.

    Examples
    --------
    >>> a, b = hertz_semi_axes(1 / (2 * 0.457), 1 / (2 * 0.30), 1.154e11, 42.4e3)
    >>> round(float(a) * 1e3, 1), round(float(b) * 1e3, 1)
    (5.4, 4.1)
    """
    A, B, E_star, N = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (A, B, E_star, N)))
    for name, v in (("A", A), ("B", B), ("E_star", E_star), ("N", N)):
        if np.any(~np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(f"hertz_semi_axes: {name} must be positive and finite, got {v!r}")
    a_min = np.minimum(A, B)
    ratio = np.maximum(A, B) / a_min
    lo = np.zeros_like(ratio)
    hi = np.ones_like(ratio)
    for _ in range(60):  # f(m) = ratio is increasing in m from 1 at m = 0
        mid = 0.5 * (lo + hi)
        mm = np.maximum(mid, 1e-300)
        too_big = _e_over_1m_minus_k(mm) > ratio * _k_minus_e(mm)
        hi = np.where(too_big, mid, hi)
        lo = np.where(too_big, lo, mid)
    m = 0.5 * (lo + hi)
    # (K - E)/m -> pi/4 as m -> 0
    k_e_over_m = np.where(m < 1e-4, np.pi / 4 * (1 + 3 * m / 8 + 15 * m**2 / 64),
                          _k_minus_e(m) / np.maximum(m, 1e-300))
    c_maj = np.cbrt(3.0 * N * k_e_over_m / (2.0 * np.pi * E_star * a_min))
    c_min = c_maj * np.sqrt(1.0 - m)
    a = np.where(A <= B, c_maj, c_min)
    b = np.where(A <= B, c_min, c_maj)
    return (a[()], b[()]) if a.ndim == 0 else (a, b)


@dataclass(frozen=True)
class ContactPatch:
    """One wheel's contact ellipse and Kalker coefficients.

    Attributes
    ----------
    a_m, b_m : float
        Semi-axes along the rolling direction and laterally [m].
    shear_modulus_Pa : float
        G = E / (2 (1 + nu)) [Pa].
    C11, C22, C23 : float
        Kalker's coefficients [-].
    f11_N, f22_N : float
        Longitudinal and lateral creep coefficients G a b C11, G a b C22 [N].
    f23_Nm : float
        Lateral/spin coefficient G (ab)^(3/2) C23 [N m].
    wheel_load_N : float
        Normal load the ellipse was computed for [N].
    """

    a_m: float
    b_m: float
    shear_modulus_Pa: float
    C11: float
    C22: float
    C23: float
    f11_N: float
    f22_N: float
    f23_Nm: float
    wheel_load_N: float


def contact_patch(vehicle: VehicleParams, wheel_load_N: float | None = None) -> ContactPatch:
    """Hertz ellipse and Kalker coefficients of one wheel of ``vehicle``.

    Parameters
    ----------
    vehicle : VehicleParams
        Uses ``wheel_radius_m``, ``rail_crown_radius_m``, ``youngs_modulus_Pa``,
        ``poisson_ratio`` (wheel and rail the same steel).
    wheel_load_N : float, optional
        Normal load [N]; default ``vehicle.wheel_load_N`` (42.4 kN for the Mk.3).

    Returns
    -------
    ContactPatch

    Notes
    -----
    A = 1/(2 r0), B = 1/(2 R_crown), E* = E / (2 (1 - nu^2)), G = E / (2 (1 + nu)),
    f11 = G a b C11, f22 = G a b C22, f23 = G (ab)^(3/2) C23 (Kalker 1990).
    For the Mk.3: a ~ 5.4 mm, b ~ 4.1 mm, f11 ~ 8.3 MN.

    References
    ----------
    Johnson, Contact mechanics (1985); Kalker (1990); see :func:`kalker_coefficients`.
    """
    load = vehicle.wheel_load_N if wheel_load_N is None else float(wheel_load_N)
    if not (np.isfinite(load) and load > 0):
        raise ValueError(f"contact_patch: wheel_load_N must be positive, got {wheel_load_N!r}")
    E, nu = vehicle.youngs_modulus_Pa, vehicle.poisson_ratio
    E_star = E / (2.0 * (1.0 - nu**2))
    G = E / (2.0 * (1.0 + nu))
    a, b = hertz_semi_axes(1.0 / (2.0 * vehicle.wheel_radius_m), 1.0 / (2.0 * vehicle.rail_crown_radius_m),
                           E_star, load)
    a, b = float(a), float(b)
    C11, C22, C23 = (float(c) for c in kalker_coefficients(nu, a / b))
    ab = a * b
    return ContactPatch(a_m=a, b_m=b, shear_modulus_Pa=G, C11=C11, C22=C22, C23=C23,
                        f11_N=G * ab * C11, f22_N=G * ab * C22, f23_Nm=G * ab**1.5 * C23,
                        wheel_load_N=load)
