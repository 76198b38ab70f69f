"""Compiled RK4 kernel of the plan-view model (numba): the simulator's fast path.

The same right-hand side as :meth:`railsim.dynamics.PlanViewModel.rhs_fast` (linear part,
Polach or Kalker-Shen-Hedrick-Elkins creep per wheelset, elasto-plastic friction yaw damper or the
linear viscous / hydraulic ones in the matrix (blowoff: the hydraulic one plus its relief valve): the families of ``VehicleParams``) and the same classic RK4 step as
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

from railsim.dynamics import (DAMPER_FORCE, KALKER_SATURATION, N_DOF, N_STATES, PSI_BODY, PSI_BOGIE, PSI_WS, VEL,
                              Y_BODY, Y_BOGIE, Y_WS)

__all__ = ["N_REC", "N_SC", "REC_NAMES", "SC_NAMES", "STATE_ROWS", "KernelConstants", "atan_nonneg", "exp_nonpos",
           "family_order", "fill_columns", "kernel_constants", "rk4_chunk", "rk4_chunk_one", "stack_constants",
           "track_inputs"]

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


#: rows of the per-run scalar block (``KernelConstants.scalars``, one column per run)
SC_NAMES = ("lam_r0", "C11sq", "C22sq", "cF", "cM", "inv_mw", "inv_Iw", "inv_Fb", "kd_arm", "damper_exponent",
            "K_gy", "accelerometer_offset_m", "friction", "kalker", "sat_c1", "sat_c2", "sat_beta", "blow_Fb",
            "blow_k")
N_SC = len(SC_NAMES)
_SC_INVV, _SC_LV = N_SC, N_SC + 1   # rows of 1/V and l/V appended by rk4_chunk


class KernelConstants:
    """Model constants of the kernel in plain arrays (built by :func:`kernel_constants`).

    ``values`` has one column per run (nnz, n_runs) and ``scalars`` (N_SC, n_runs), so one batch
    mixes vehicles and model families; :func:`stack_constants` builds them for a batch.
    """

    def __init__(self, indptr, indices, values, scalars, A_low=None):
        self.indptr, self.indices, self.values, self.scalars = indptr, indices, values, scalars
        self.A_low = A_low

    def astuple(self) -> tuple:
        """``(indptr, indices, values, scalars)``: the last four arguments of :func:`rk4_chunk`."""
        return self.indptr, self.indices, self.values, self.scalars


def _csr(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row pointers and column indices (ascending in each row) of a boolean sparsity pattern."""
    indptr = np.zeros(mask.shape[0] + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(mask.sum(axis=1))
    return indptr, np.nonzero(mask)[1].astype(np.int64)


def kernel_constants(model, accelerometer_offset_m: float) -> KernelConstants:
    """CSR form of the model's lower state-matrix block and the scalar constants of the RHS (one run's column).

    Parameters
    ----------
    model : railsim.dynamics.PlanViewModel
    accelerometer_offset_m : float
        Bogie accelerometer ahead of the bogie centre [m].
    """
    A = np.ascontiguousarray(model._A_low, dtype=float)
    indptr, indices = _csr(A != 0.0)
    rows = np.repeat(np.arange(A.shape[0]), np.diff(indptr))
    scalars = np.array([
        model._lam_r0, model._C11sq, model._C22sq, model._cF, model._cM, model._inv_mw, model._inv_Iw,
        model._inv_Fb, model.k_d * model.arm_d, model.damper_exponent, model.K_gy, accelerometer_offset_m,
        1.0 if model.damper_model == "friction" else 0.0, 0.0 if model.creep_model == "polach" else 1.0,
        *KALKER_SATURATION.get(model.creep_model, (0.0, 0.0, 0.0)), model.F_blow, model.k_blow,
    ], dtype=float)
    return KernelConstants(indptr, indices, A[rows, indices][:, None].copy(), scalars[:, None].copy(), A)


def family_order(friction, she) -> tuple[np.ndarray, np.ndarray]:
    """Order of a batch's runs by model family, and the bounds of the four segments :func:`rk4_chunk` takes.

    Segments: 0 friction damper + Polach, 1 linear damper + Polach, 2 friction + saturated Kalker,
    3 linear + saturated Kalker; the order is stable within a segment. The saturated-Kalker laws
    (Kalker-SHE, Kalker-Carter) share a segment: their saturation coefficients are per-run constants.

    Parameters
    ----------
    friction, she : array_like of bool, shape (n_runs,)
        Run r has the friction yaw damper / a saturated-Kalker creep law (any but Polach).

    Returns
    -------
    order : ndarray of int64
        Run indices in segment order.
    bounds : ndarray of int64, shape (5,)
        Segment g is ``order[bounds[g]:bounds[g + 1]]``.
    """
    seg = 2 * np.asarray(she, dtype=np.int64) + (1 - np.asarray(friction, dtype=np.int64))
    order = np.argsort(seg, kind="stable")
    bounds = np.searchsorted(seg[order], np.arange(5)).astype(np.int64)
    return order, bounds


def stack_constants(constants, owner) -> KernelConstants:
    """The constants of a batch whose run r belongs to vehicle ``owner[r]`` (an index into ``constants``).

    The sparsity pattern is the union of the vehicles' patterns, columns ascending in each row as in
    each vehicle's own; a vehicle's extra entries are exact zeros, so its runs sum the same non-zero
    products in the same order as in a batch of its own (bit for bit: ``x + 0.0 == x``).
    """
    owner = np.asarray(owner, dtype=np.int64)
    if len(constants) == 1:
        kc = constants[0]
        n = owner.size
        return KernelConstants(kc.indptr, kc.indices, np.repeat(kc.values, n, axis=1),
                               np.repeat(kc.scalars, n, axis=1), kc.A_low)
    exps = {float(kc.scalars[9, 0]) for kc in constants}
    if len(exps) != 1:
        raise ValueError(f"stack_constants: one damper exponent per batch, got {sorted(exps)}")
    mask = np.zeros(constants[0].A_low.shape, dtype=bool)
    for kc in constants:
        mask |= kc.A_low != 0.0
    indptr, indices = _csr(mask)
    rows = np.repeat(np.arange(mask.shape[0]), np.diff(indptr))
    dense = np.stack([kc.A_low[rows, indices] for kc in constants], axis=1)  # (nnz, n_vehicles)
    sc = np.concatenate([kc.scalars for kc in constants], axis=1)
    return KernelConstants(indptr, indices, np.ascontiguousarray(dense[:, owner]), np.ascontiguousarray(sc[:, owner]))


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


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _creep(x, yt, gy, p, sc, dx, F, w, r, she):
    """Creep force and moment of wheelset ``w`` of run ``r`` into F and dx; ``she``: saturated Kalker, else Polach."""
    xi_y = x[_YWV0 + w, r] * sc[_SC_INVV, r] - x[_PW0 + w, r]
    xi_x = (x[_YW0 + w, r] - yt[w, r]) * sc[0, r] + x[_PWV0 + w, r] * sc[_SC_LV, r]
    xx = xi_x * xi_x
    yy = xi_y * xi_y
    s = np.sqrt(xx + yy)
    eta = np.sqrt(xx * sc[1, r] + yy * sc[2, r])
    mu_k = exp_nonpos(s * p[2, w, r]) * p[0, w, r] + p[1, w, r]   # mu / eps_k
    eps = eta / mu_k + 1e-300
    kA = p[3, w, r]
    if she:  # Kalker linear + its saturation law (railsim.dynamics.saturated_kalker_weight)
        k2 = kA + p[4, w, r]
        beta = (2.0 / np.pi) * k2 * eps
        low = 1.0 - beta * sc[14, r] + beta * beta * sc[15, r]
        t1 = k2 * (low if beta < sc[16, r] else 1.0 / beta)
    else:
        t1 = kA * eps
        t1 = kA / (t1 * t1 + 1.0) + atan_nonneg(p[4, w, r] * eps) / eps
    Fc = t1 * xi_y * sc[3, r]
    Mc = t1 * xi_x * sc[4, r]
    F[w, r] = Fc
    F[4 + w, r] = Mc
    dx[_YWV0 + w, r] = (dx[_YWV0 + w, r] + gy[w, r]) + Fc * sc[5, r]
    dx[_PWV0 + w, r] += Mc * sc[6, r]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rhs(x, yt, gy, p, indptr, indices, values, sc, bounds, dx, F):
    """dx = f(x) for a batch at one stage, all (n, n_runs); F[0:4] creep forces [N], F[4:8] moments [N m].

    ``values`` (nnz, n_runs) and ``sc`` (N_SC, n_runs) hold each run's vehicle; the runs are in the
    four family segments of :func:`family_order` (``bounds``), so each loop's family is loop-invariant.
    """
    n_exp = sc[9, 0]  # one damper exponent per batch (stack_constants)
    n = x.shape[1]
    for i in range(N_DOF):
        for r in range(n):
            dx[i, r] = x[VEL + i, r]
    for i in range(indptr.size - 1):
        for r in range(n):
            dx[N_DOF + i, r] = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            c = indices[k]
            for r in range(n):
                dx[N_DOF + i, r] += values[k, r] * x[c, r]
    # unsigned loop bounds: numba then knows r >= 0 and drops the negative-index wrap-around, which
    # otherwise stops LLVM vectorising a loop that does not start at a literal 0
    b0, b2, b4 = np.uint64(bounds[0]), np.uint64(bounds[2]), np.uint64(bounds[4])
    for w in range(4):
        for r in range(b0, b2):
            _creep(x, yt, gy, p, sc, dx, F, w, r, False)
        for r in range(b2, b4):
            _creep(x, yt, gy, p, sc, dx, F, w, r, True)
    # plastic part of the friction damper (segments 0 and 2); viscous / hydraulic dampers are linear (the matrix)
    for j in range(2):
        for g in (0, 2):
            for r in range(np.uint64(bounds[g]), np.uint64(bounds[g + 1])):
                du = x[_PBV0 + j, r] - x[VEL + PSI_BODY, r]
                Fd = x[_DF0 + j, r]
                q = Fd * sc[7, r]
                q *= q
                q = q * q if n_exp == 4.0 else q ** (0.5 * n_exp)
                q *= du
                q = q if Fd * du > 0.0 else 0.0
                dx[_DF0 + j, r] -= q * sc[8, r]
    # relief valve of the blowoff damper (linear-damper segments 1 and 3; blow_k is 0 for viscous and hydraulic
    # runs, whose rates then lose -+0.0: unchanged bit for bit)
    for j in range(2):
        for g in (1, 3):
            for r in range(np.uint64(bounds[g]), np.uint64(bounds[g + 1])):
                Fd = x[_DF0 + j, r]
                e = abs(Fd) - sc[17, r]
                if e > 0.0:
                    dx[_DF0 + j, r] -= (e if Fd > 0.0 else -e) * sc[18, r]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rk4_chunk(X, yt, gy, par, invV, lV, h, rec, rec_from, indptr, indices, values, sc, bounds):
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
        :func:`stack_constants` (``values`` (nnz, n_runs), ``sc`` (N_SC, n_runs): each run's vehicle).
    bounds : ndarray of int64, shape (5,)
        Family segments of the runs (:func:`family_order`).
    """
    n, kc = X.shape[1], par.shape[0]
    off, K_gy = sc[11], sc[10]   # per run (n_runs,)
    xs = np.empty((N_STATES, n))
    kk = np.empty((4, N_STATES, n))   # k1..k4 of the step
    FF = np.empty((2, 8, n))          # forces of the first stage (recorded), of the other three (discarded)
    hh = 0.5 * h
    h6 = h / 6.0
    # element loops, not slice assignments: numba (0.60+) compiles a slice assignment's shape-mismatch
    # message formatting (str/join of the shapes), about 6 CPU-s of a fresh compile (issue 11)
    # the per-run constants and 1/V, l/V in one array: fewer arrays in the creep loop, fewer run-time alias
    # checks, so LLVM still vectorises it (with invV and lV apart it did not)
    rc = np.empty((N_SC + 2, n))
    for r in range(n):
        for i in range(N_SC):
            rc[i, r] = sc[i, r]
        rc[_SC_INVV, r] = invV[r]
        rc[_SC_LV, r] = lV[r]
    for m in range(kc):
        p = par[m]
        # the four stages in one loop with one call of _rhs: LLVM inlines and optimises one copy of the
        # right-hand side instead of four (fresh compile, issue 11); the arithmetic is the same
        for st in range(4):
            j = 2 * m + (st + 1) // 2        # half-step input of the stage: 2m, 2m+1, 2m+1, 2m+2
            k = kk[st]
            F = FF[min(st, 1)]
            _rhs(X if st == 0 else xs, yt[j], gy[j], p, indptr, indices, values, rc, bounds, k, F)
            if st == 0 and m >= rec_from:
                y0 = yt[j]
                row = rec[m - rec_from]
                for i in range(_N_COPY):
                    for r in range(n):
                        row[i, r] = X[STATE_ROWS[i], r]
                for r in range(n):
                    for jb in range(2):  # accelerometer `off` ahead of the bogie centre: y_b'' + off psi_b''
                        row[_R_ACC + jb, r] = k[VEL + Y_BOGIE[jb], r] + off[r] * k[VEL + PSI_BOGIE[jb], r]
                    row[_R_YB, r] = X[Y_BODY, r]
                    row[_R_VYB, r] = X[VEL + Y_BODY, r]
                    row[_R_AB, r] = k[VEL + Y_BODY, r]
                    row[_R_YT, r] = y0[0, r]
                    row[_R_VPB, r] = X[VEL + PSI_BODY, r]
                for w in range(4):
                    for r in range(n):
                        row[_R_FC + w, r] = F[w, r]
                        row[_R_MC + w, r] = F[4 + w, r]
                        row[_R_FG + w, r] = -K_gy[r] * (X[_YW0 + w, r] - y0[w, r])
            if st < 3:
                c = h if st == 2 else hh
                for i in range(N_STATES):
                    for r in range(n):
                        xs[i, r] = X[i, r] + c * k[i, r]
        k1, k2, k3, k4 = kk[0], kk[1], kk[2], kk[3]
        for i in range(N_STATES):
            for r in range(n):
                X[i, r] = X[i, r] + h6 * (((k1[i, r] + 2.0 * k2[i, r]) + 2.0 * k3[i, r]) + k4[i, r])


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _rhs_one(x, yt, gy, p, indptr, indices, values, sc, friction, dx, F):
    """:func:`_rhs` for one run as scalar code: ``x``, ``dx`` (N_STATES,), ``yt``, ``gy`` (4,), ``p`` (5, 4),
    ``sc`` (N_SC + 2,) and ``values`` (nnz,) are that run's.

    The same operations in the same order per run as the batch loops (the sparse row sum from 0.0 in
    column order, no fused multiply-add in either), so the two kernels agree bit for bit (a test). The
    creep loop runs over the four wheelsets innermost, which LLVM turns into one 4-wide vector pass.
    """
    for i in range(N_DOF):
        dx[i] = x[VEL + i]
    for i in range(indptr.size - 1):
        acc = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            acc += values[k] * x[indices[k]]
        dx[N_DOF + i] = acc
    she = sc[13] != 0.0
    for w in range(4):
        xi_y = x[_YWV0 + w] * sc[_SC_INVV] - x[_PW0 + w]
        xi_x = (x[_YW0 + w] - yt[w]) * sc[0] + x[_PWV0 + w] * sc[_SC_LV]
        xx = xi_x * xi_x
        yy = xi_y * xi_y
        s = np.sqrt(xx + yy)
        eta = np.sqrt(xx * sc[1] + yy * sc[2])
        mu_k = exp_nonpos(s * p[2, w]) * p[0, w] + p[1, w]   # mu / eps_k
        eps = eta / mu_k + 1e-300
        kA = p[3, w]
        k2 = kA + p[4, w]
        beta = (2.0 / np.pi) * k2 * eps
        low = 1.0 - beta * sc[14] + beta * beta * sc[15]
        t_she = k2 * (low if beta < sc[16] else 1.0 / beta)
        t1 = kA * eps
        t1 = kA / (t1 * t1 + 1.0) + atan_nonneg(p[4, w] * eps) / eps
        t1 = t_she if she else t1
        Fc = t1 * xi_y * sc[3]
        Mc = t1 * xi_x * sc[4]
        F[w] = Fc
        F[4 + w] = Mc
        dx[_YWV0 + w] = (dx[_YWV0 + w] + gy[w]) + Fc * sc[5]
        dx[_PWV0 + w] += Mc * sc[6]
    if friction:
        n_exp = sc[9]
        for j in range(2):
            du = x[_PBV0 + j] - x[VEL + PSI_BODY]
            Fd = x[_DF0 + j]
            q = Fd * sc[7]
            q *= q
            q = q * q if n_exp == 4.0 else q ** (0.5 * n_exp)
            q *= du
            q = q if Fd * du > 0.0 else 0.0
            dx[_DF0 + j] -= q * sc[8]
    else:  # the blowoff damper's relief valve (blow_k = 0: viscous, hydraulic)
        for j in range(2):
            Fd = x[_DF0 + j]
            e = abs(Fd) - sc[17]
            if e > 0.0:
                dx[_DF0 + j] -= (e if Fd > 0.0 else -e) * sc[18]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rk4_chunk_one(X, yt, gy, par, invV, lV, h, rec, rec_from, indptr, indices, values, sc):
    """:func:`rk4_chunk` one run at a time, as scalar code: the path for small batches (a lone run).

    At n_runs = 1 the batch kernel's loops over the runs cost more in set-up (run-time alias checks,
    vector prologue and epilogue) than in arithmetic; here the runs are the outer loop and the four
    wheelsets the vector dimension. Same arguments as :func:`rk4_chunk` without ``bounds``.
    """
    n, kc = X.shape[1], par.shape[0]
    x = np.empty(N_STATES)
    xs = np.empty(N_STATES)
    k1 = np.empty(N_STATES)
    k2 = np.empty(N_STATES)
    k3 = np.empty(N_STATES)
    k4 = np.empty(N_STATES)
    F = np.empty(8)
    F2 = np.empty(8)
    rc = np.empty(N_SC + 2)
    vals = np.empty(values.shape[0])
    ytl = np.empty((3, 4))
    gyl = np.empty((3, 4))
    pl = np.empty((5, 4))
    hh = 0.5 * h
    h6 = h / 6.0
    for r in range(n):
        for i in range(N_SC):
            rc[i] = sc[i, r]
        rc[_SC_INVV] = invV[r]
        rc[_SC_LV] = lV[r]
        for k in range(vals.size):
            vals[k] = values[k, r]
        friction = rc[12] != 0.0
        off, K_gy = rc[11], rc[10]
        for i in range(N_STATES):
            x[i] = X[i, r]
        for m in range(kc):
            for j in range(3):
                for w in range(4):
                    ytl[j, w] = yt[2 * m + j, w, r]
                    gyl[j, w] = gy[2 * m + j, w, r]
            for q in range(5):
                for w in range(4):
                    pl[q, w] = par[m, q, w, r]
            _rhs_one(x, ytl[0], gyl[0], pl, indptr, indices, vals, rc, friction, k1, F)
            if m >= rec_from:
                row = rec[m - rec_from]
                for i in range(_N_COPY):
                    row[i, r] = x[STATE_ROWS[i]]
                for j in range(2):  # accelerometer `off` ahead of the bogie centre: y_b'' + off psi_b''
                    row[_R_ACC + j, r] = k1[VEL + Y_BOGIE[j]] + off * k1[VEL + PSI_BOGIE[j]]
                row[_R_YB, r] = x[Y_BODY]
                row[_R_VYB, r] = x[VEL + Y_BODY]
                row[_R_AB, r] = k1[VEL + Y_BODY]
                row[_R_YT, r] = ytl[0, 0]
                row[_R_VPB, r] = x[VEL + PSI_BODY]
                for w in range(4):
                    row[_R_FC + w, r] = F[w]
                    row[_R_MC + w, r] = F[4 + w]
                    row[_R_FG + w, r] = -K_gy * (x[_YW0 + w] - ytl[0, w])
            for i in range(N_STATES):
                xs[i] = x[i] + hh * k1[i]
            _rhs_one(xs, ytl[1], gyl[1], pl, indptr, indices, vals, rc, friction, k2, F2)
            for i in range(N_STATES):
                xs[i] = x[i] + hh * k2[i]
            _rhs_one(xs, ytl[1], gyl[1], pl, indptr, indices, vals, rc, friction, k3, F2)
            for i in range(N_STATES):
                xs[i] = x[i] + h * k3[i]
            _rhs_one(xs, ytl[2], gyl[2], pl, indptr, indices, vals, rc, friction, k4, F2)
            for i in range(N_STATES):
                x[i] = x[i] + h6 * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i])
        for i in range(N_STATES):
            X[i, r] = x[i]

@numba.njit(cache=True, nogil=True, error_model="numpy")
def track_inputs(y, base, n_pts, inv_dx, V, offsets_m, start_m, step0, h, gy_k, yt, gy):
    """Track alignment under every wheelset at a chunk's half steps, and K_gy y_t / m_w, in place.

    The arithmetic of ``railsim.track.TrackStack.at`` (linear interpolation on each run's uniform grid)
    at the positions the numpy path builds, ``start_m + V t - offsets_m`` with ``t = (step0 + j / 2) h``.

    Parameters
    ----------
    y, base, n_pts, inv_dx : ndarray
        ``TrackStack`` arrays: the stacked alignments [m], each run's first index and grid size, 1 / dx [1/m].
    V : ndarray, shape (n_runs,)
        Speeds [m/s].
    offsets_m : ndarray, shape (4,)
        Wheelset offsets behind wheelset 1 [m].
    start_m : float
        Wheelset 1's position at t = 0 [m].
    step0 : int
        Step number of the chunk's first step (negative in the settling time).
    h : float
        Step [s].
    gy_k : ndarray, shape (n_runs,)
        K_gy / m_w of each run's vehicle [1/s^2].
    yt, gy : ndarray, shape (2 kc + 1, 4, n_runs)
        Filled: alignment [m], K_gy y_t / m_w [m/s^2].

    Returns
    -------
    int
        The first run with a position outside its track (``TrackStack.at`` raises for it), else -1.
    """
    n = V.shape[0]
    bad = -1
    for j in range(yt.shape[0]):
        t = (step0 + 0.5 * j) * h
        for w in range(4):
            for r in range(n):
                u = ((start_m + V[r] * t) - offsets_m[w]) * inv_dx[r]
                m = n_pts[r]
                if not (u >= -1e-9 and u <= m - 1 + 1e-9) and (bad < 0 or r < bad):
                    bad = r
                u = min(max(u, 0.0), m - 1.0)
                i = min(int(u), m - 2)
                k = i + base[r]
                v = y[k] + (u - i) * (y[k + 1] - y[k])
                yt[j, w, r] = v
                gy[j, w, r] = gy_k[r] * v
    return bad


@numba.njit(cache=True, nogil=True)
def fill_columns(par, cols, values):
    """``par[m, q, w, cols[i]] = values[q, i]`` for every step m and wheelset w (constant-profile runs)."""
    for m in range(par.shape[0]):
        for q in range(par.shape[1]):
            for w in range(par.shape[2]):
                for i in range(cols.size):
                    par[m, q, w, cols[i]] = values[q, i]
