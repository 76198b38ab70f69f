"""Plan-view 14-DOF Mk.3 vehicle: state layout and right-hand side.

Degrees of freedom (docs/simulator.md): body lateral/yaw, two bogies lateral/yaw, four
wheelsets lateral/yaw; 14 displacements, 14 velocities and one internal state
(the force) of the elasto-plastic friction yaw damper of each bogie: 30 states.

Coordinates: x forward, y lateral, yaw psi positive from x towards y, so that a
point at longitudinal position x_p on a body moves laterally by y + x_p psi.
Bogie 1 is at x = +L, bogie 2 at x = -L; wheelset 1 (the paper's FF) at
x = L + a, then L - a, -L + a, -L - a.

The linear part (suspension, gravitational stiffness, damper force coupling) is
one constant matrix ``A`` with ``dX = A @ X``; the nonlinear part (Polach creep
per wheel, the damper's plastic slip) is added on (4, n_runs) / (2, n_runs)
arrays, so a batch of runs costs one matrix product plus elementwise work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from railsim.params import VehicleParams

# --- state indices -----------------------------------------------------------------
Y_BODY = 0
PSI_BODY = 1
Y_BOGIE = (2, 3)
PSI_BOGIE = (4, 5)
Y_WS = (6, 7, 8, 9)
PSI_WS = (10, 11, 12, 13)
N_DOF = 14
VEL = N_DOF  #: velocity of DOF k is state VEL + k
DAMPER_FORCE = (28, 29)  #: friction yaw damper force of bogie 1, 2 [N]
N_STATES = 30

#: wheelset i sits on bogie WS_BOGIE[i], at WS_SIGN[i] * a from the bogie centre
WS_BOGIE = (0, 0, 1, 1)
WS_SIGN = (1.0, -1.0, 1.0, -1.0)
BOGIE_SIGN = (1.0, -1.0)

# contiguous slices (the layout above is chosen so that these are views, not copies)
_YW = slice(6, 10)
_PW = slice(10, 14)
_YWV = slice(VEL + 6, VEL + 10)
_PWV = slice(VEL + 10, VEL + 14)
_PBV = slice(VEL + 4, VEL + 6)
_DF = slice(28, 30)
_ACC = slice(VEL, 2 * N_DOF)


@dataclass(frozen=True)
class CreepInputs:
    """Per-step inputs of the nonlinear terms for a batch.

    Attributes
    ----------
    speed_m_s : ndarray, shape (n_runs,)
        Forward speed V of each run [m/s].
    mu0, kA, kS, A, B_s_m : ndarray, shape (4, n_runs)
        Polach parameters under each wheelset [-, -, -, -, s/m].
    """

    speed_m_s: np.ndarray
    mu0: np.ndarray
    kA: np.ndarray
    kS: np.ndarray
    A: np.ndarray
    B_s_m: np.ndarray

    def pack(self, model: "PlanViewModel") -> tuple:
        """Inputs in the form :meth:`PlanViewModel.rhs_fast` takes (constants folded in)."""
        V = np.asarray(self.speed_m_s, dtype=float)
        shape = np.broadcast(self.mu0, V).shape
        b = lambda x: np.broadcast_to(np.asarray(x, dtype=float), shape)  # noqa: E731
        return model.pack_inputs(V, b(self.mu0), b(self.A), b(self.B_s_m), b(self.kA), b(self.kS))


class PlanViewModel:
    """Matrices and nonlinear terms of the 14-DOF plan-view vehicle.

    Parameters
    ----------
    vehicle : VehicleParams
        Mk.3 parameter set.
    patch : railsim.contact.ContactPatch
        Contact ellipse and Kalker coefficients (``contact_patch(vehicle)``).
    damper_exponent : float
        Smoothness n of the elasto-plastic (Bouc-Wen) damper law [-]; large n
        approaches the ideal stiffness-plus-Coulomb-slider element.

    Notes
    -----
    Equations of motion ``M q'' + C q' + K q = Q_creep + Q_damper + K_gy y_t``
    with springs assembled as ``K += k g^T g`` from the relative-displacement row
    ``g`` of each element (primary coil and bush in PARALLEL, docs/simulator.md).

    Wheelset creepages (Wickens 2003, ch. 2), right/left wheel = +/-:
    ``xi_y = y'/V - psi``, ``xi_x = +/-(lambda (y - y_t)/r0 + l psi'/V)``.
    Lateral creep force ``F_c = F_yR + F_yL``, creep moment
    ``M_c = l (F_xR - F_xL)``; small-creepage limit = the paper's eqs. (3)-(4).
    Gravitational force ``F_g = -K_gy (y - y_t)``.

    Friction yaw damper (docs/simulator.md; Wen 1976), damper travel u = b_d (psi_b - psi_v):
    ``F' = k_d u' [1 - (1 + sgn(F u'))/2 |F/F_b|^n]`` (Bouc-Wen form of a
    stiffness in series with a Coulomb slider: stiffness k_d while
    |F| < F_b, sliding at F_b; no sign() of velocity in the force, so no chatter).

    Model-structure families (``VehicleParams.damper_model`` / ``creep_model``, configs/variants.yaml):
    the ``viscous`` yaw damper ``F = c_d u'`` is a damping term of the matrix (its force state stays
    0); the ``hydraulic`` one a Maxwell element ``F' = k_s (u' - F / c_d)`` in the force state, also
    linear; the ``blowoff`` one the same Maxwell element with a relief valve, bilinear damping
    ``F' = k_s (u' - v(F))``, ``v(F) = F / c_d`` up to the blow-off force ``F_o = c_d v_o``
    (``v_o`` = ``yaw_damper_blowoff_speed_m_s``) and ``sgn(F) (v_o + (|F| - F_o) / (r c_d))`` above it,
    ``r`` = ``yaw_damper_blowoff_ratio``: the matrix holds the hydraulic part, the RHS subtracts
    ``k_s (1 / (r c_d) - 1 / c_d) sgn(F) max(|F| - F_o, 0)``; ``kalker_she`` replaces Polach's law by Kalker's linear law at the level's initial slope
    saturated after Shen, Hedrick & Elkins (:func:`she_weight`), with constant friction mu0;
    ``kalker_carter`` the same linear law with Carter's saturation (:func:`saturated_kalker_weight`).

    References
    ----------
    Wickens, Fundamentals of Rail Vehicle Dynamics (2003), ch. 2-4.
    Carter, "On the action of a locomotive driving wheel", Proc. R. Soc. Lond. A 112 (1926) 151-157.
    Wen, "Method for random vibration of hysteretic systems", J. Eng. Mech. (1976).
    Alonso, Gimenez & Gomez, "Yaw damper modelling and its influence on railway dynamic stability",
    Vehicle System Dynamics 49 (2011). Shen, Hedrick & Elkins, Proc. 8th IAVSD Symposium (1983).
    """

    def __init__(self, vehicle: VehicleParams, patch, damper_exponent: float = 4.0):
        if not damper_exponent >= 1.0:
            raise ValueError(f"damper_exponent must be >= 1, got {damper_exponent!r}")
        self.vehicle = vehicle
        self.patch = patch
        self.damper_exponent = float(damper_exponent)
        v = vehicle
        self.r0 = v.wheel_radius_m
        self.lam = v.conicity
        self.l = v.contact_semi_distance_m
        self.K_gy = v.gravitational_stiffness_N_m
        self.wheel_load_N = v.wheel_load_N
        self.arm_d = v.yaw_damper_arm_m
        self.n_d = float(v.yaw_dampers_per_bogie)
        self.damper_model = v.damper_model
        self.creep_model = v.creep_model
        self.k_d = v.yaw_damper_stiffness_N_m
        self.F_b = max(v.yaw_damper_breakout_N, 1e-9)
        self.c_d = v.yaw_damper_damping_N_s_m
        self.k_s = v.yaw_damper_series_stiffness_N_m
        # blowoff: the valve's opening force F_o [N] and k_s times its extra travel rate per newton above it
        # [1/s]; k_blow = 0 for every other damper
        self.F_blow = self.c_d * v.yaw_damper_blowoff_speed_m_s
        self.k_blow = (self.k_s * (1.0 / (v.yaw_damper_blowoff_ratio * self.c_d) - 1.0 / self.c_d)
                       if self.damper_model == "blowoff" else 0.0)
        self.mass = mass_vector(v)
        self.K, self.C = suspension_matrices(v)
        self.A = self._state_matrix()
        # constants of the hot path
        self._A_low = np.ascontiguousarray(self.A[N_DOF:])
        self._lam_r0 = self.lam / self.r0
        self._l_over_lam_r0 = self.l / self._lam_r0
        self._C11, self._C22 = patch.C11, patch.C22
        G_ab = patch.shear_modulus_Pa * patch.a_m * patch.b_m
        self._eps_k = 0.25 * np.pi * G_ab / self.wheel_load_N
        self._half_Gab2 = -G_ab        # 2 x (-G a b / 2)
        self._inv_mw = 1.0 / v.wheelset_mass_kg
        self._inv_Iw = 1.0 / v.wheelset_yaw_inertia_kg_m2
        self._inv_Fb = 1.0 / self.F_b
        self._C11sq, self._C22sq = patch.C11**2, patch.C22**2
        self._cF = -G_ab * patch.C22               # F_c = 2 (F/eta) C22 xi_y
        self._cM = -G_ab * patch.C11 * self.l      # M_c = 2 l (F/eta) C11 xi_x

    def pack_inputs(self, V, mu0, A, B_s_m, kA, kS) -> tuple:
        """Per-step inputs of :meth:`rhs_fast` from speed [m/s] (n_runs,) and Polach parameters (4, n_runs)."""
        V = np.asarray(V, dtype=float)
        inv_k = 1.0 / self._eps_k
        if self.creep_model != "polach":  # saturated Kalker: constant friction mu0 (Shen et al. 1983), no falling branch
            return ((1.0 / V, self.l / V), np.zeros_like(mu0 * A), mu0 * inv_k + 0.0 * A, -B_s_m * V, kA, kS)
        return ((1.0 / V, self.l / V), mu0 * (1.0 - A) * inv_k, mu0 * A * inv_k, -B_s_m * V, kA, kS)

    # --- linear part --------------------------------------------------------------
    def _state_matrix(self) -> np.ndarray:
        n = N_DOF
        A = np.zeros((N_STATES, N_STATES))
        Minv = 1.0 / self.mass
        A[:n, n:2 * n] = np.eye(n)
        Kt = self.K.copy()
        for i in range(4):
            Kt[Y_WS[i], Y_WS[i]] += self.K_gy
        A[n:2 * n, :n] = -Minv[:, None] * Kt
        A[n:2 * n, n:2 * n] = -Minv[:, None] * self.C
        for j in range(2):
            g = np.zeros(n)
            g[PSI_BOGIE[j]] = 1.0
            g[PSI_BODY] = -1.0
            if self.damper_model == "viscous":
                # F = c_d b_d g.q': a damping term of the moment -n b_d F g; the force state stays 0
                A[n:2 * n, n:2 * n] -= (Minv * self.n_d * self.c_d * self.arm_d**2)[:, None] * np.outer(g, g)
                continue
            # moment of the damper force on bogie and body: -n b_d F g
            A[n:2 * n, DAMPER_FORCE[j]] = -Minv * self.n_d * self.arm_d * g
            if self.damper_model in ("hydraulic", "blowoff"):
                # Maxwell element: F' = k_s (b_d g.q' - F / c_d) (blowoff: its valve's part in the RHS)
                A[DAMPER_FORCE[j], n:2 * n] = self.k_s * self.arm_d * g
                A[DAMPER_FORCE[j], DAMPER_FORCE[j]] = -self.k_s / self.c_d
            else:
                # elastic part of the friction damper law: F' = k_d b_d g.q'
                A[DAMPER_FORCE[j], n:2 * n] = self.k_d * self.arm_d * g
        return A

    # --- nonlinear part -----------------------------------------------------------
    def creep(self, X: np.ndarray, y_track_m: np.ndarray, packed: tuple):
        """Lateral creep force and creep moment of the four wheelsets.

        Parameters
        ----------
        X : ndarray, shape (N_STATES, n_runs)
            States.
        y_track_m : ndarray, shape (4, n_runs)
            Track alignment under each wheelset [m].
        packed : tuple
            ``CreepInputs.pack(model)`` / :meth:`pack_inputs`.

        Returns
        -------
        Fc_N, Mc_Nm : ndarray, shape (4, n_runs)
            Lateral creep force [N] and creep yaw moment [N m] per wheelset.

        Notes
        -----
        Polach's law exactly as ``railsim.creep.polach_creep_forces`` (spin
        neglected). The right and left wheels have xi_x of opposite sign and
        the same xi_y, so the same resultant: the force magnitude is computed
        once per wheelset and ``F_c = 2 (F/eta) C22 xi_y``,
        ``M_c = 2 l (F/eta) C11 xi_x`` (F/eta < 0). A test checks this against
        the per-wheel library function.
        """
        invV_l, m1, m2, nbV, kA, kS = packed
        xi_y = X[_YWV] * invV_l[0]
        xi_y -= X[_PW]
        xi_x = X[_YW] - y_track_m
        xi_x *= self._lam_r0
        xi_x += X[_PWV] * invV_l[1]   # lambda (y - y_t)/r0 + l psi'/V
        xx = xi_x * xi_x
        yy = xi_y * xi_y
        s = xx + yy
        np.sqrt(s, out=s)             # resultant creepage
        xx *= self._C11sq
        yy *= self._C22sq
        xx += yy
        eta = np.sqrt(xx, out=xx)     # Kalker-weighted creepage hypot(C11 xi_x, C22 xi_y)
        s *= nbV
        np.exp(s, out=s)
        s *= m1
        s += m2                       # mu / eps_k, mu = mu0 [(1 - A) exp(-B w) + A]
        eps = eta / s                 # eps = (pi/4) G a b eta / (Q mu)
        eps += 1e-300
        if self.creep_model != "polach":
            t1 = saturated_kalker_weight(eps, kA, kS, self.creep_model)
            Fc = t1 * xi_y
            Fc *= self._cF
            t1 *= xi_x
            t1 *= self._cM
            return Fc, t1
        t1 = kA * eps
        t1 *= t1
        t1 += 1.0
        np.divide(kA, t1, out=t1)     # kA / (1 + (kA eps)^2)
        t2 = kS * eps
        np.arctan(t2, out=t2)
        t2 /= eps                     # kS arctan(kS eps) / (kS eps)
        t1 += t2                      # 2 F/eta / (-G a b)
        Fc = t1 * xi_y
        Fc *= self._cF
        t1 *= xi_x
        t1 *= self._cM
        return Fc, t1

    def rhs_fast(self, X: np.ndarray, y_track_m: np.ndarray, gy_term: np.ndarray, packed: tuple,
                 return_forces: bool = False):
        """Time derivative of a batch; the simulator's hot path.

        ``gy_term`` = K_gy y_t / m_w per wheelset [m/s^2], ``packed`` = :meth:`pack_inputs`.
        """
        dX = np.empty_like(X)
        dX[:N_DOF] = X[VEL:2 * N_DOF]
        np.matmul(self._A_low, X, out=dX[N_DOF:])
        Fc, Mc = self.creep(X, y_track_m, packed)
        acc = dX[_YWV]
        acc += gy_term
        acc += Fc * self._inv_mw
        dX[_PWV] += Mc * self._inv_Iw
        if self.damper_model == "blowoff":  # the relief valve: k_s (1/(r c_d) - 1/c_d) sgn(F) max(|F| - F_o, 0)
            F = X[_DF]
            dX[_DF] -= np.copysign(np.maximum(np.abs(F) - self.F_blow, 0.0), F) * self.k_blow
        if self.damper_model != "friction":  # viscous and hydraulic dampers are linear (in the A matrix)
            return (dX, Fc, Mc) if return_forces else dX
        # plastic part of the friction damper: subtract k_d u' ((1 + sgn(F u'))/2) |F/F_b|^n
        du = X[_PBV] - X[VEL + PSI_BODY]
        F = X[_DF]
        r = F * self._inv_Fb
        r *= r
        if self.damper_exponent != 4.0:
            r **= 0.5 * self.damper_exponent
        else:
            r *= r
        r *= du
        r *= (F * du) > 0.0
        r *= self.k_d * self.arm_d
        dX[_DF] -= r
        if return_forces:
            return dX, Fc, Mc
        return dX

    def rhs_batch(self, X: np.ndarray, y_track_m: np.ndarray, inp: CreepInputs,
                  return_forces: bool = False):
        """Time derivative of a batch of states, shape (N_STATES, n_runs).

        Parameters
        ----------
        X : ndarray, shape (N_STATES, n_runs)
            States (see the module's index constants).
        y_track_m : ndarray, shape (4, n_runs)
            Track alignment under each wheelset [m].
        inp : CreepInputs
            Speed [m/s] and Polach parameters under each wheelset.
        return_forces : bool
            Also return ``(Fc_N, Mc_Nm)`` of shape (4, n_runs).
        """
        y_track_m = np.asarray(y_track_m, dtype=float)
        return self.rhs_fast(X, y_track_m, self.K_gy * y_track_m / self.mass[6], inp.pack(self),
                             return_forces=return_forces)

    def gravitational_force_N(self, X: np.ndarray, y_track_m: np.ndarray) -> np.ndarray:
        """F_g = -K_gy (y - y_t) per wheelset [N], shape (4, n_runs)."""
        return -self.K_gy * (X[_YW] - y_track_m)

    def rhs(self, t: float, x: np.ndarray, y_track_fn, inputs_fn) -> np.ndarray:
        """Single-run right-hand side ``f(t, x)`` for ``scipy.integrate.solve_ivp``.

        Parameters
        ----------
        t : float
            Time [s].
        x : ndarray, shape (N_STATES,)
            State.
        y_track_fn : callable
            ``t -> (4,)`` track alignment under each wheelset [m].
        inputs_fn : callable
            ``t -> CreepInputs`` with (1,) / (4, 1) arrays.
        """
        X = x.reshape(N_STATES, 1)
        yt = np.asarray(y_track_fn(t), dtype=float).reshape(4, 1)
        return self.rhs_batch(X, yt, inputs_fn(t))[:, 0]


#: saturation of Kalker's linear force per creep family: |F| / (mu Q) = beta (1 - c1 beta + c2 beta^2)
#: below beta = beta_sat, 1 above (beta = |F_lin| / (mu Q)); (c1, c2, beta_sat)
KALKER_SATURATION = {
    # Johnson-Vermeulen's cubic 1 - (1 - beta/3)^3, as Shen, Hedrick & Elkins (1983) use it
    "kalker_she": (1.0 / 3.0, 1.0 / 27.0, 3.0),
    # Carter's exact two-dimensional solution 1 - (1 - beta/2)^2 (Carter 1926; Johnson, Contact
    # Mechanics (1985) sec. 8.2): full slip at twice, not three times, the linear force's ratio
    "kalker_carter": (0.25, 0.0, 2.0),
}


def saturated_kalker_weight(eps, kA, kS, law: str = "kalker_she"):
    """``2 (F/eta) / (-G a b)`` of Kalker's linear law with the saturation of ``law`` [-].

    ``eps`` is Polach's (pi/4) G a b eta / (Q mu); the linear (Kalker) force is
    ``k (G a b) eta`` with ``k = (kA + kS)/2`` the level's reduction of Kalker's coefficients (the
    same initial slope as the Polach level), so beta = |F_lin| / (mu Q) = (4/pi) k eps and, with
    (c1, c2, beta_sat) of :data:`KALKER_SATURATION`,

        |F| = mu Q beta (1 - c1 beta + c2 beta^2)   for beta < beta_sat,   mu Q otherwise,

    i.e. F/F_lin = 1 - c1 beta + c2 beta^2 or 1/beta. ``kalker_she``: beta - beta^2/3 + beta^3/27
    (Shen, Hedrick & Elkins, "A comparison of alternative creep force models for rail vehicle dynamic
    analysis", Proc. 8th IAVSD Symposium (1983) 591-605); ``kalker_carter``: beta - beta^2/4 (Carter
    1926). Branch-free (both sides are evaluated, then one is taken).
    """
    c1, c2, beta_sat = KALKER_SATURATION[law]
    k2 = kA + kS                       # 2 k
    beta = (2.0 / np.pi) * k2 * eps    # (4/pi) k eps
    low = 1.0 - beta * c1 + beta * beta * c2
    return k2 * np.where(beta < beta_sat, low, 1.0 / beta)


def she_weight(eps, kA, kS):
    """:func:`saturated_kalker_weight` of the Shen-Hedrick-Elkins law (``kalker_she``)."""
    return saturated_kalker_weight(eps, kA, kS, "kalker_she")


def mass_vector(v: VehicleParams) -> np.ndarray:
    """Diagonal of the 14x14 mass matrix [kg, kg m^2]."""
    m = np.empty(N_DOF)
    m[Y_BODY], m[PSI_BODY] = v.body_mass_kg, v.body_yaw_inertia_kg_m2
    for j in range(2):
        m[Y_BOGIE[j]], m[PSI_BOGIE[j]] = v.bogie_mass_kg, v.bogie_yaw_inertia_kg_m2
    for i in range(4):
        m[Y_WS[i]], m[PSI_WS[i]] = v.wheelset_mass_kg, v.wheelset_yaw_inertia_kg_m2
    return m


def suspension_matrices(v: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Suspension stiffness and damping matrices (14x14), excluding K_gy and the yaw damper.

    Each element adds ``k g^T g`` (``c g^T g``) with ``g`` its relative-displacement row.
    """
    K = np.zeros((N_DOF, N_DOF))
    C = np.zeros((N_DOF, N_DOF))
    a, L, b1 = v.bogie_semi_wheelbase_m, v.bogie_semi_spacing_m, v.primary_lateral_arm_m

    def add(g, k, c):
        K[:] += k * np.outer(g, g)
        C[:] += c * np.outer(g, g)

    for i in range(4):
        j = WS_BOGIE[i]
        g = np.zeros(N_DOF)
        g[Y_WS[i]], g[Y_BOGIE[j]], g[PSI_BOGIE[j]] = 1.0, -1.0, -WS_SIGN[i] * a
        add(g, 2 * v.primary_ky_N_m, 2 * v.primary_cy_N_s_m)
        g = np.zeros(N_DOF)
        g[PSI_WS[i]], g[PSI_BOGIE[j]] = 1.0, -1.0
        add(g, 2 * v.primary_kx_N_m * b1**2, 2 * v.primary_cx_N_s_m * b1**2)
    for j in range(2):
        g = np.zeros(N_DOF)
        g[Y_BOGIE[j]], g[Y_BODY], g[PSI_BODY] = 1.0, -1.0, -BOGIE_SIGN[j] * L
        add(g, v.secondary_lateral_stiffness_N_m, v.secondary_lateral_damping_N_s_m)
        g = np.zeros(N_DOF)
        g[PSI_BOGIE[j]], g[PSI_BODY] = 1.0, -1.0
        add(g, v.secondary_yaw_stiffness_Nm_rad, 0.0)
    return K, C


def ws_longitudinal_positions_m(v: VehicleParams) -> np.ndarray:
    """Longitudinal position of wheelsets 1-4 relative to the body centre [m]."""
    a, L = v.bogie_semi_wheelbase_m, v.bogie_semi_spacing_m
    return np.array([L + a, L - a, -L + a, -L - a])
