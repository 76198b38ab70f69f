"""Compiled RK4 kernel of the plan-view model (numba): the simulator's fast path.

The same right-hand side as :meth:`railsim.dynamics.PlanViewModel.rhs_fast` (linear part,
Polach or Kalker-Shen-Hedrick-Elkins creep per wheelset, elasto-plastic friction yaw damper or the
linear viscous / hydraulic ones in the matrix: the families of ``VehicleParams``) and the same classic RK4 step as
:func:`railsim.integrate.rk4_step`, compiled with numba over a whole chunk of steps. Every loop
runs over the batch's runs innermost, on the (n_states, n_runs) layout of the numpy path, so the
compiler turns it into SIMD code: the elementary functions are branch-free polynomials
(:func:`atan_nonneg`, :func:`exp_nonpos`) instead of scalar libm calls, which do not vectorise.
The linear part is a sparse product (104 non-zeros of the 16 x 30 lower block instead of 480).

Arithmetic follows the numpy path operation by operation, except for the order of the sums of the
linear part (a CSR row sum against BLAS) and the two elementary functions (relative error below
3e-16 for arctan, 1e-13 for exp), so the two paths agree to rounding; tests bound it
(``tests/railsim/test_kernel.py``). The numpy path stays the reference
(``SimulatorSettings.engine = "numpy"``).

Record layout of ``rk4_chunk`` (shared with the numpy path): :data:`REC_NAMES`.
"""

from __future__ import annotations

import numba
import numpy as np

from railsim.dynamics import DAMPER_FORCE, N_DOF, N_STATES, PSI_BODY, PSI_BOGIE, PSI_WS, VEL, Y_BODY, Y_BOGIE, Y_WS

__all__ = ["N_REC", "REC_NAMES", "STATE_ROWS", "KernelConstants", "atan_nonneg", "exp_nonpos", "kernel_constants",
           "rk4_chunk"]

#: layout of the record at the integration rate: one row per quantity, per step
REC_NAMES = ([f"y_ws{k}" for k in range(1, 5)] + [f"vy_ws{k}" for k in range(1, 5)]
             + [f"psi_ws{k}" for k in range(1, 5)] + [f"vpsi_ws{k}" for k in range(1, 5)]
             + [f"{p}_bogie{j}" for p in ("y", "vy", "psi", "vpsi", "acc") for j in (1, 2)]
             + ["y_body", "vy_body", "acc_body"]
             + [f"Fc{k}" for k in range(1, 5)] + [f"Mc{k}" for k in range(1, 5)] + [f"Fg{k}" for k in range(1, 5)]
             + ["yt1", "vpsi_body"])
#: state rows copied into the first record rows, in REC_NAMES order
STATE_ROWS = np.array(list(Y_WS) + [VEL + i for i in Y_WS] + list(PSI_WS) + [VEL + i for i in PSI_WS]
                      + list(Y_BOGIE) + [VEL + i for i in Y_BOGIE] + list(PSI_BOGIE)
                      + [VEL + i for i in PSI_BOGIE], dtype=np.int64)
N_REC = len(REC_NAMES)
_N_COPY = len(STATE_ROWS)
_R_ACC = REC_NAMES.index("acc_bogie1")
_R_YB, _R_VYB, _R_AB = REC_NAMES.index("y_body"), REC_NAMES.index("vy_body"), REC_NAMES.index("acc_body")
_R_FC, _R_MC, _R_FG, _R_YT, _R_VPB = (REC_NAMES.index(n) for n in ("Fc1", "Mc1", "Fg1", "yt1", "vpsi_body"))
assert REC_NAMES[_N_COPY] == "acc_bogie1" and REC_NAMES[_R_ACC + 1] == "acc_bogie2"
_YW0, _PW0 = Y_WS[0], PSI_WS[0]     # first wheelset lateral / yaw displacement state
_YWV0, _PWV0 = VEL + Y_WS[0], VEL + PSI_WS[0]  # their velocities
_PBV0 = VEL + PSI_BOGIE[0]          # bogie yaw velocities
_DF0 = DAMPER_FORCE[0]              # damper forces


class KernelConstants:
    """Model constants of the kernel in plain arrays (built by :func:`kernel_constants`)."""

    def __init__(self, indptr, indices, values, scalars):
        self.indptr, self.indices, self.values, self.scalars = indptr, indices, values, scalars


def kernel_constants(model, accelerometer_offset_m: float) -> KernelConstants:
    """CSR form of the model's lower state-matrix block and the scalar constants of the RHS.

    Parameters
    ----------
    model : railsim.dynamics.PlanViewModel
    accelerometer_offset_m : float
        Bogie accelerometer ahead of the bogie centre [m].
    """
    A = np.asarray(model._A_low, dtype=float)
    indptr = np.zeros(A.shape[0] + 1, dtype=np.int64)
    idx, val = [], []
    for i in range(A.shape[0]):
        nz = np.flatnonzero(A[i])
        idx.extend(nz.tolist())
        val.extend(A[i, nz].tolist())
        indptr[i + 1] = len(idx)
    scalars = np.array([
        model._lam_r0, model._C11sq, model._C22sq, model._cF, model._cM, model._inv_mw, model._inv_Iw,
        model._inv_Fb, model.k_d * model.arm_d, model.damper_exponent, model.K_gy, accelerometer_offset_m,
        1.0 if model.damper_model == "friction" else 0.0, 1.0 if model.creep_model == "kalker_she" else 0.0,
    ], dtype=float)
    return KernelConstants(indptr, np.array(idx, dtype=np.int64), np.array(val, dtype=float), scalars)


# arctan: Cephes atan.c (S. L. Moshier, Cephes Math Library, 1984-2000), range reduction to
# |x| <= 0.66 and a (4, 5) rational approximation; here for x >= 0 and without branches.
_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
           -1.228866684490136173410e2, -6.485021904942025371773e1)
_ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
           4.853903996359136964868e2, 1.945506571482613964425e2)
_T3P8 = 2.41421356237309504880   # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17
_EXP_FLOOR = -40.0               # exp(-40) = 4e-18: below it the Polach term (1 - A) exp(-B w) is nil
_INV_FACT = tuple(1.0 / float(np.prod(np.arange(1, k + 1))) for k in range(12))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def atan_nonneg(x):
    """arctan(x) for x >= 0, branch-free (Cephes' reduction and rational approximation) [rad]."""
    big = x > _T3P8
    mid = x > 0.66
    xr = -1.0 / x if big else ((x - 1.0) / (x + 1.0) if mid else x)
    y0 = 0.5 * np.pi if big else (0.25 * np.pi if mid else 0.0)
    more = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = xr * xr
    P0, P1, P2, P3, P4 = _ATAN_P
    Q0, Q1, Q2, Q3, Q4 = _ATAN_Q
    num = (((P0 * z + P1) * z + P2) * z + P3) * z + P4
    den = ((((z + Q0) * z + Q1) * z + Q2) * z + Q3) * z + Q4
    return y0 + (xr * (z * num / den) + xr) + more


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def exp_nonpos(a):
    """exp(a) for a <= 0, branch-free: Taylor to degree 11 of exp(a / 256), squared 8 times [-]."""
    y = max(a, _EXP_FLOOR) * (1.0 / 256.0)
    c = _INV_FACT
    e = c[11]
    for k in range(10, -1, -1):
        e = e * y + c[k]
    for _ in range(8):
        e = e * e
    return e


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rhs(x, yt, gy, p, invV, lV, indptr, indices, values, sc, dx, F):
    """dx = f(x) for a batch at one stage, all (n, n_runs); F[0:4] creep forces [N], F[4:8] moments [N m]."""
    lam_r0, C11sq, C22sq, cF, cM, inv_mw, inv_Iw, inv_Fb, kd_arm, n_exp = (
        sc[0], sc[1], sc[2], sc[3], sc[4], sc[5], sc[6], sc[7], sc[8], sc[9])
    friction, she = sc[12] != 0.0, sc[13] != 0.0
    n = x.shape[1]
    for i in range(N_DOF):
        for r in range(n):
            dx[i, r] = x[VEL + i, r]
    for i in range(indptr.size - 1):
        for r in range(n):
            dx[N_DOF + i, r] = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            v = values[k]
            c = indices[k]
            for r in range(n):
                dx[N_DOF + i, r] += v * x[c, r]
    for w in range(4):
        for r in range(n):
            xi_y = x[_YWV0 + w, r] * invV[r] - x[_PW0 + w, r]
            xi_x = (x[_YW0 + w, r] - yt[w, r]) * lam_r0 + x[_PWV0 + w, r] * lV[r]
            xx = xi_x * xi_x
            yy = xi_y * xi_y
            s = np.sqrt(xx + yy)
            eta = np.sqrt(xx * C11sq + yy * C22sq)
            mu_k = exp_nonpos(s * p[2, w, r]) * p[0, w, r] + p[1, w, r]   # mu / eps_k
            eps = eta / mu_k + 1e-300
            kA = p[3, w, r]
            if she:  # Kalker linear + Shen-Hedrick-Elkins saturation (railsim.dynamics.she_weight)
                k2 = kA + p[4, w, r]
                beta = (2.0 / np.pi) * k2 * eps
                low = 1.0 - beta * (1.0 / 3.0) + beta * beta * (1.0 / 27.0)
                t1 = k2 * (low if beta < 3.0 else 1.0 / beta)
            else:
                t1 = kA * eps
                t1 = kA / (t1 * t1 + 1.0) + atan_nonneg(p[4, w, r] * eps) / eps
            Fc = t1 * xi_y * cF
            Mc = t1 * xi_x * cM
            F[w, r] = Fc
            F[4 + w, r] = Mc
            dx[_YWV0 + w, r] = (dx[_YWV0 + w, r] + gy[w, r]) + Fc * inv_mw
            dx[_PWV0 + w, r] += Mc * inv_Iw
    if not friction:  # viscous / hydraulic dampers: linear, in the sparse matrix
        return
    for j in range(2):
        for r in range(n):
            du = x[_PBV0 + j, r] - x[VEL + PSI_BODY, r]
            Fd = x[_DF0 + j, r]
            q = Fd * inv_Fb
            q *= q
            q = q * q if n_exp == 4.0 else q ** (0.5 * n_exp)
            q *= du
            q = q if Fd * du > 0.0 else 0.0
            dx[_DF0 + j, r] -= q * kd_arm


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rk4_chunk(X, yt, gy, par, invV, lV, h, rec, rec_from, indptr, indices, values, sc):
    """Integrate a batch over one chunk of ``kc`` RK4 steps, in place.

    Parameters
    ----------
    X : ndarray, shape (N_STATES, n_runs)
        States at the chunk start, replaced by the states at its end.
    yt, gy : ndarray, shape (2 kc + 1, 4, n_runs)
        Track alignment under each wheelset [m] and K_gy y_t / m_w [m/s^2] at the half steps.
    par : ndarray, shape (kc, 5, 4, n_runs)
        Per step: mu0 (1 - A) / eps_k, mu0 A / eps_k, -B V, kA, kS per wheelset
        (:meth:`railsim.dynamics.PlanViewModel.pack_inputs`).
    invV, lV : ndarray, shape (n_runs,)
        1 / V [s/m] and l / V [s].
    h : float
        Step [s].
    rec : ndarray, shape (kc - rec_from, N_REC, n_runs)
        Record of the steps from ``rec_from`` on (states, forces and accelerations at the step start).
    rec_from : int
        First recorded step of the chunk (steps before it are the settling time).
    indptr, indices, values, sc : ndarray
        :func:`kernel_constants`.
    """
    n, kc = X.shape[1], par.shape[0]
    off, K_gy = sc[11], sc[10]
    xs = np.empty((N_STATES, n))
    k1 = np.empty((N_STATES, n))
    k2 = np.empty((N_STATES, n))
    k3 = np.empty((N_STATES, n))
    k4 = np.empty((N_STATES, n))
    F = np.empty((8, n))
    F2 = np.empty((8, n))
    hh = 0.5 * h
    h6 = h / 6.0
    for m in range(kc):
        p = par[m]
        y0, yh, y1 = yt[2 * m], yt[2 * m + 1], yt[2 * m + 2]
        g0, gh, g1 = gy[2 * m], gy[2 * m + 1], gy[2 * m + 2]
        _rhs(X, y0, g0, p, invV, lV, indptr, indices, values, sc, k1, F)
        if m >= rec_from:
            row = rec[m - rec_from]
            for i in range(_N_COPY):
                for r in range(n):
                    row[i, r] = X[STATE_ROWS[i], r]
            for r in range(n):
                for j in range(2):  # accelerometer `off` ahead of the bogie centre: y_b'' + off psi_b''
                    row[_R_ACC + j, r] = k1[VEL + Y_BOGIE[j], r] + off * k1[VEL + PSI_BOGIE[j], r]
                row[_R_YB, r] = X[Y_BODY, r]
                row[_R_VYB, r] = X[VEL + Y_BODY, r]
                row[_R_AB, r] = k1[VEL + Y_BODY, r]
                row[_R_YT, r] = y0[0, r]
                row[_R_VPB, r] = X[VEL + PSI_BODY, r]
            for w in range(4):
                for r in range(n):
                    row[_R_FC + w, r] = F[w, r]
                    row[_R_MC + w, r] = F[4 + w, r]
                    row[_R_FG + w, r] = -K_gy * (X[_YW0 + w, r] - y0[w, r])
        for i in range(N_STATES):
            for r in range(n):
                xs[i, r] = X[i, r] + hh * k1[i, r]
        _rhs(xs, yh, gh, p, invV, lV, indptr, indices, values, sc, k2, F2)
        for i in range(N_STATES):
            for r in range(n):
                xs[i, r] = X[i, r] + hh * k2[i, r]
        _rhs(xs, yh, gh, p, invV, lV, indptr, indices, values, sc, k3, F2)
        for i in range(N_STATES):
            for r in range(n):
                xs[i, r] = X[i, r] + h * k3[i, r]
        _rhs(xs, y1, g1, p, invV, lV, indptr, indices, values, sc, k4, F2)
        for i in range(N_STATES):
            for r in range(n):
                X[i, r] = X[i, r] + h6 * (((k1[i, r] + 2.0 * k2[i, r]) + 2.0 * k3[i, r]) + k4[i, r])
