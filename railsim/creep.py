"""Wheel/rail creep forces: Polach's nonlinear law and Kalker's linear law.

Pure numerics. Forces are per wheel and OPPOSE the creepage.
The hot path, :func:`polach_creep_forces`, is called by the dynamics on arrays
of shape (8 wheels, n_runs) at every right-hand-side evaluation: it is written
as a handful of element-wise numpy operations with no division by the
creepage, so it is smooth and finite at zero creepage.

Glossary: ``xi_x``, ``xi_y`` longitudinal and lateral creepage [-]; ``s``
resultant creepage [-]; ``w`` slip speed s V [m/s]; ``Q`` wheel load [N];
``mu0``, ``kA``, ``kS``, ``A``, ``B_s_m`` Polach's parameters
(:class:`railsim.params.PolachParams`).
"""

from __future__ import annotations

import numpy as np

from railsim.contact import ContactPatch

__all__ = ["initial_slope_N", "kalker_linear_forces", "polach_creep_forces"]

_TINY = 1e-300  # floor of kS eps: arctan(x)/x -> 1 with no 0/0 at zero creepage


def polach_creep_forces(xi_x, xi_y, speed_m_s, wheel_load_N, patch: ContactPatch,
                        mu0, kA, kS, A, B_s_m):
    """Polach's creep forces of one wheel (or an array of wheels).

    Parameters
    ----------
    xi_x, xi_y : array_like
        Longitudinal and lateral creepage [-].
    speed_m_s : float or array_like
        Vehicle speed V [m/s]; slip speed w = s V.
    wheel_load_N : float or array_like
        Normal load Q [N].
    patch : ContactPatch
        Contact ellipse and Kalker coefficients (:func:`railsim.contact.contact_patch`).
    mu0, kA, kS, A, B_s_m : float or array_like
        Polach parameters (maximum friction [-], reduction factors in the
        adhesion and slip areas [-], ratio of limit to maximum friction [-],
        friction decrease rate [s/m]); scalars or arrays broadcastable with
        ``xi_x``, so the level may differ per run and change in time.

    Returns
    -------
    Fx_N, Fy_N : ndarray
        Longitudinal and lateral creep force on the wheel [N], opposing the
        creepage.

    Notes
    -----
    Polach (2005), eqs. (7)-(14), with Polach's direction-dependent Kalker
    coefficient c_jj = sqrt((C11 xi_x/s)^2 + (C22 xi_y/s)^2):

        mu = mu0 [(1 - A) exp(-B w) + A],            w = s V
        C = (3/8) (G / a) c_jj
        eps = (2/3) C pi a^2 b s / (Q mu) = (pi/4) G a b eta / (Q mu)
        F = (2 Q mu / pi) [kA eps / (1 + (kA eps)^2) + arctan(kS eps)]

    where eta = s c_jj = hypot(C11 xi_x, C22 xi_y) is the Kalker-weighted
    creepage. The force acts along the weighted creepage,

        (Fx, Fy) = -F (C11 xi_x, C22 xi_y) / eta,

    which is Polach's direction xi/s whenever the creepage is purely
    longitudinal or purely lateral, and which makes the small-creepage limit
    exactly Kalker's linear law times (kA + kS)/2 in every direction:
    Fx = -(kA + kS)/2 f11 xi_x, Fy = -(kA + kS)/2 f22 xi_y. It is evaluated as
    F/eta = (G a b / 2) [kA / (1 + (kA eps)^2) + kS arctan(kS eps)/(kS eps)],
    which has no 0/0 (kS eps is floored at 1e-300, where arctan(x)/x = 1
    exactly in floating point), so the forces are smooth at zero creepage. For large creepage |F| -> mu Q.
    Spin creepage is neglected (plan-view model with conical wheels).

    References
    ----------
    O. Polach, "Creep forces in simulations of traction vehicles running on
    adhesion limit", Wear 258 (2005) 992-1000. O. Polach, "A fast wheel-rail
    forces calculation computer code", Vehicle System Dynamics 33 suppl. (1999).

    Examples
    --------
    >>> from railsim.contact import ContactPatch
    >>> G, a, b = 8.08e10, 5.4e-3, 4.1e-3
    >>> p = ContactPatch(a, b, G, 4.65, 4.17, 1.88, G * a * b * 4.65, G * a * b * 4.17,
    ...                  G * (a * b) ** 1.5 * 1.88, 42.4e3)
    >>> Fx, Fy = polach_creep_forces(1e-7, 0.0, 55.6, 42.4e3, p, 0.55, 1.0, 0.4, 0.4, 0.6)
    >>> round(float(Fx) / (-0.7 * p.f11_N * 1e-7), 4)
    1.0
    """
    G_ab = patch.shear_modulus_Pa * patch.a_m * patch.b_m
    xi_x = np.asarray(xi_x, dtype=float)
    ex = patch.C11 * xi_x
    ey = patch.C22 * np.asarray(xi_y, dtype=float)
    mu = mu0 * ((1.0 - A) * np.exp(np.hypot(xi_x, xi_y) * (-(B_s_m * speed_m_s))) + A)
    eps = np.hypot(ex, ey) * ((0.25 * np.pi) * G_ab / wheel_load_N) / mu
    ka_eps = kA * eps
    ks_eps = np.maximum(kS * eps, _TINY)  # arctan(x)/x is exact in floating point down to tiny x
    f_over_eta = (-0.5 * G_ab) * (kA / (1.0 + ka_eps * ka_eps) + kS * np.arctan(ks_eps) / ks_eps)
    return f_over_eta * ex, f_over_eta * ey


def initial_slope_N(patch: ContactPatch, kA, kS, direction: str = "x"):
    """Initial slope dF/dxi of Polach's curve at zero creepage.

    Parameters
    ----------
    patch : ContactPatch
    kA, kS : float or array_like
        Polach's reduction factors [-].
    direction : {"x", "y"}
        Longitudinal (f11) or lateral (f22).

    Returns
    -------
    float or ndarray
        (kA + kS)/2 f11 or (kA + kS)/2 f22 [N].

    Notes
    -----
    From F ~ (2 Q mu / pi)(kA + kS) eps for small eps (Polach 2005, eq. 11). For the Mk.3 dry set this is about 5.7 MN (paper: 5.77 MN).

    References
    ----------
    O. Polach, Wear 258 (2005) 992-1000.
    """
    if direction == "x":
        f = patch.f11_N
    elif direction == "y":
        f = patch.f22_N
    else:
        raise ValueError(f"initial_slope_N: direction must be 'x' or 'y', got {direction!r}")
    return 0.5 * (np.asarray(kA, dtype=float) + kS) * f


def kalker_linear_forces(xi_x, xi_y, patch: ContactPatch):
    """Kalker's linear creep law, (Fx, Fy) = (-f11 xi_x, -f22 xi_y) [N].

    Parameters
    ----------
    xi_x, xi_y : array_like
        Longitudinal and lateral creepage [-].
    patch : ContactPatch

    Returns
    -------
    Fx_N, Fy_N : ndarray
        Creep forces on the wheel [N].

    Notes
    -----
    The paper's eqs. (3)-(4) per wheel, spin neglected. The linear model uses
    it with f11, f22 replaced by an initial slope of a level.

    References
    ----------
    J.J. Kalker, Three-dimensional elastic bodies in rolling contact (1990).
    """
    return -patch.f11_N * np.asarray(xi_x, dtype=float), -patch.f22_N * np.asarray(xi_y, dtype=float)
