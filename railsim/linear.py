"""Linearised 14-DOF plan-view model with Kalker-linear creep: eigenvalues, modes, critical speed.

The nonlinear model of :mod:`railsim.dynamics` linearised about straight running
(x = 0, y_t = 0): Polach's law becomes its initial slope, (kA + kS)/2 times
Kalker's coefficients, and the friction yaw damper is stuck (its series
stiffness acts; the slider's position is a neutral, zero-eigenvalue state).
The creep families ``kalker_she`` and ``kalker_carter`` have the same initial slope by construction;
the viscous and hydraulic (Maxwell) yaw dampers are linear already, so their linear model is the
model's own matrix (``damper="slipping"`` means something only for the friction damper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from railsim.dynamics import (DAMPER_FORCE, N_DOF, N_STATES, PSI_BODY, PSI_BOGIE, PSI_WS, VEL, Y_BODY,
                              Y_BOGIE, Y_WS, PlanViewModel)
from railsim.params import PolachParams, VehicleParams

DOF_NAMES = ["body_lateral", "body_yaw", "bogie1_lateral", "bogie2_lateral", "bogie1_yaw", "bogie2_yaw",
             "ws1_lateral", "ws2_lateral", "ws3_lateral", "ws4_lateral",
             "ws1_yaw", "ws2_yaw", "ws3_yaw", "ws4_yaw"]
assert DOF_NAMES.index("body_yaw") == PSI_BODY and DOF_NAMES.index("ws1_yaw") == PSI_WS[0]


def creep_slope_factor(level: PolachParams) -> float:
    """Initial slope of Polach's curve relative to Kalker's, (kA + kS)/2 [-] (Polach 2005)."""
    return 0.5 * (level.kA + level.kS)


def state_matrix(model: PlanViewModel, speed_m_s: float, slope_factor: float,
                 damper: str = "stuck") -> np.ndarray:
    """State matrix (30 x 30) of the linearised vehicle.

    Parameters
    ----------
    model : PlanViewModel
        The nonlinear model (its suspension matrix and contact patch).
    speed_m_s : float
        Forward speed V [m/s].
    slope_factor : float
        Creep coefficients are ``slope_factor`` times Kalker's f11, f22 [-].
    damper : {"stuck", "slipping"}
        Friction yaw damper below breakout (its series stiffness acts: the
        small-amplitude linearisation of the nonlinear model) or sliding (it
        adds no stiffness; its constant force drops out of the linear model).

    Returns
    -------
    ndarray, shape (N_STATES, N_STATES)

    Notes
    -----
    Paper eqs. (3)-(4) per wheelset, f = slope_factor x Kalker:
    ``F_c = -2 f22 (y'/V - psi)``, ``M_c = -2 f11 l (lambda y / r0 + l psi'/V)``.

    References
    ----------
    Wickens, Fundamentals of Rail Vehicle Dynamics (2003), ch. 4; the seed paper, eqs. (3)-(4).
    """
    if not speed_m_s > 0:
        raise ValueError(f"speed_m_s must be positive, got {speed_m_s!r}")
    if damper not in ("stuck", "slipping"):
        raise ValueError(f"damper must be 'stuck' or 'slipping', got {damper!r}")
    A = model.A.copy()
    if damper == "slipping":
        A[:, list(DAMPER_FORCE)] = 0.0
        A[list(DAMPER_FORCE), :] = 0.0
    f11 = slope_factor * model.patch.f11_N
    f22 = slope_factor * model.patch.f22_N
    V, l_c = speed_m_s, model.l
    for i in range(4):
        y, p = Y_WS[i], PSI_WS[i]
        m, I_w = model.mass[y], model.mass[p]
        A[VEL + y, VEL + y] += -2 * f22 / (V * m)
        A[VEL + y, p] += 2 * f22 / m
        A[VEL + p, y] += -2 * f11 * l_c * model.lam / (model.r0 * I_w)
        A[VEL + p, VEL + p] += -2 * f11 * l_c * l_c / (V * I_w)
    return A


@dataclass(frozen=True)
class Mode:
    """One oscillatory (or real) mode of the linear model."""

    frequency_Hz: float
    damping_ratio: float
    eigenvalue: complex
    dominant_dof: str
    participation: dict


def modes(A: np.ndarray, min_abs: float = 1e-6) -> list[Mode]:
    """Modes of ``A`` (one per conjugate pair), sorted by frequency; zero eigenvalues dropped.

    The dominant DOF is the one with the largest share of |displacement|^2 weighted
    by the mass/inertia-free amplitude in the eigenvector's displacement part.
    """
    lam, vec = np.linalg.eig(A)
    out = []
    for k in np.argsort(np.abs(lam.imag) + 1e-12 * np.abs(lam.real)):
        ev = lam[k]
        if abs(ev) < min_abs or ev.imag < -1e-12:
            continue
        q = vec[:N_DOF, k]
        # compare translations [m] with yaw x a representative lever (1 m): shares in |q|^2
        w = np.abs(q) ** 2
        share = w / w.sum()
        part = {DOF_NAMES[i]: float(share[i]) for i in np.argsort(share)[::-1][:3]}
        out.append(Mode(float(abs(ev) / (2 * np.pi)) if ev.imag != 0 else 0.0,
                        float(-ev.real / abs(ev)), complex(ev), DOF_NAMES[int(np.argmax(share))], part))
    out.sort(key=lambda m: m.frequency_Hz)
    return out


def max_growth_rate(A: np.ndarray, min_abs: float = 1e-6) -> float:
    """Largest real part of the non-zero eigenvalues of ``A`` [1/s]."""
    lam = np.linalg.eigvals(A)
    lam = lam[np.abs(lam) > min_abs]
    return float(np.max(lam.real))


def critical_speed_m_s(model: PlanViewModel, slope_factor: float, v_lo_m_s: float = 5.0,
                       v_hi_m_s: float = 300.0, tol_m_s: float = 0.05, damper: str = "stuck") -> float:
    """Linear critical (hunting) speed by bisection on the largest growth rate [m/s].

    Returns ``inf`` if the model is stable at ``v_hi_m_s``; ``v_lo_m_s`` if unstable there.
    """
    def unstable(V):
        return max_growth_rate(state_matrix(model, V, slope_factor, damper)) > 0.0

    if not unstable(v_hi_m_s):
        return float("inf")
    if unstable(v_lo_m_s):
        return float(v_lo_m_s)
    lo, hi = v_lo_m_s, v_hi_m_s
    while hi - lo > tol_m_s:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def free_wheelset_matrix(vehicle: VehicleParams, f11_N: float, f22_N: float, speed_m_s: float) -> np.ndarray:
    """State matrix of one free wheelset (no suspension, no K_gy), states (y, psi, y', psi').

    Notes
    -----
    ``m y'' = -2 f22 (y'/V - psi)``, ``I psi'' = -2 f11 l (lambda y / r0 + l psi'/V)``. At low
    speed the inertia terms vanish and the motion is Klingel's kinematic oscillation of
    wavelength 2 pi sqrt(r0 l / lambda).
    """
    m, I_w = vehicle.wheelset_mass_kg, vehicle.wheelset_yaw_inertia_kg_m2
    l_c, lam, r0, V = vehicle.contact_semi_distance_m, vehicle.conicity, vehicle.wheel_radius_m, speed_m_s
    return np.array([
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [0, 2 * f22_N / m, -2 * f22_N / (m * V), 0],
        [-2 * f11_N * l_c * lam / (r0 * I_w), 0, 0, -2 * f11_N * l_c * l_c / (I_w * V)],
    ])


def kinematic_wavelength_from_eigen_m(vehicle: VehicleParams, f11_N: float, f22_N: float,
                                      speed_m_s: float = 2.0) -> float:
    """Wavelength V 2 pi / omega of the free wheelset's oscillatory eigenvalue [m]."""
    lam = np.linalg.eigvals(free_wheelset_matrix(vehicle, f11_N, f22_N, speed_m_s))
    osc = lam[lam.imag > 1e-9]
    # the slow (kinematic) pair, not the heavily damped inertial ones
    w = osc[np.argmin(np.abs(osc))]
    return float(2 * np.pi * speed_m_s / w.imag)


def finite_difference_jacobian(f, x0: np.ndarray, step: np.ndarray | float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x0`` (columns = d f / d x_j)."""
    x0 = np.asarray(x0, dtype=float)
    steps = np.broadcast_to(np.asarray(step, dtype=float), x0.shape)
    J = np.empty((np.size(f(x0)), x0.size))
    for j in range(x0.size):
        e = np.zeros_like(x0)
        e[j] = steps[j]
        J[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * steps[j])
    return J


__all__ = ["DOF_NAMES", "Mode", "creep_slope_factor", "state_matrix", "modes", "max_growth_rate",
           "critical_speed_m_s", "free_wheelset_matrix", "kinematic_wavelength_from_eigen_m",
           "finite_difference_jacobian", "N_STATES", "DAMPER_FORCE", "Y_BODY", "Y_BOGIE", "PSI_BOGIE"]
