"""Continuous-time half-vehicle estimator model of the paper's KBF (sec. III-B, eqs. 1-2, 11-15).

Plan view, straight track, front half of the coach: wheelsets FF (= run-file
``ws1``, leading) and FR (``ws2``), the front bogie (``bogie1``) and half the
body (lateral only). Creep + gravitational force and moment of each
wheelset are random-walk states (eq. 13); no creep physics and no track
irregularity in the model. The friction yaw damper is left out, like the paper.
Coil and bush of the primary suspension act in PARALLEL (docs/design.md 3.1); every
number comes from :class:`railsim.params.VehicleParams`.

State vector (eq. 12), index constants below::

    0 y_FF  1 dy_FF  2 psi_FF  3 dpsi_FF  4 y_FR  5 dy_FR  6 psi_FR  7 dpsi_FR
    8 y_BF  9 dy_BF 10 psi_BF 11 dpsi_BF 12 y_V  13 dy_V
   14 F_FF 15 F_FR 16 M_FF 17 M_FR

Units: m, m/s, rad, rad/s, N, N m. Measurement names are the run-file
columns they read (docs/contracts.md section 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from railsim.params import VehicleParams

Y_FF, DY_FF, PSI_FF, DPSI_FF, Y_FR, DY_FR, PSI_FR, DPSI_FR = range(8)
Y_BF, DY_BF, PSI_BF, DPSI_BF, Y_V, DY_V = range(8, 14)
F_FF, F_FR, M_FF, M_FR = range(14, 18)
N_STATES = 18

STATE_NAMES = (
    "ws1_lateral_disp_m", "ws1_lateral_vel_m_s", "ws1_yaw_rad", "ws1_yaw_rate_rad_s",
    "ws2_lateral_disp_m", "ws2_lateral_vel_m_s", "ws2_yaw_rad", "ws2_yaw_rate_rad_s",
    "bogie1_lateral_disp_m", "bogie1_lateral_vel_m_s", "bogie1_yaw_rad", "bogie1_yaw_rate_rad_s",
    "body_lateral_disp_m", "body_lateral_vel_m_s",
    "ws1_F_N", "ws2_F_N", "ws1_M_Nm", "ws2_M_Nm",
)

#: The paper's full measurement vector, eq. 11: the first 14 states, by run-file column.
FULL_MEASUREMENTS = STATE_NAMES[:14]

#: A practical sensor set (our choice): axlebox yaw-rate gyros on both wheelsets, a
#: bogie-frame gyro and the bogie-frame lateral accelerometer (the S&G channel).
#: bogie-frame lateral accelerometer (the S&G channel), plus track-relative lateral displacement
#: of each wheelset (an axlebox laser/optical sensor, as on track-recording vehicles). Rate gyros
#: and an accelerometer alone leave the vehicle's lateral position and the zero-frequency part of
#: the moments unobservable (no detectable Riccati solution): use ``force_time_constant_s``
#: (0.3 s worked best on the 200 km/h runs, docs/features.md); adding ws1/ws2/bogie1 yaw angles helps most.
REDUCED_MEASUREMENTS = (
    "ws1_lateral_disp_m", "ws1_yaw_rate_rad_s", "ws2_lateral_disp_m", "ws2_yaw_rate_rad_s",
    "bogie1_yaw_rate_rad_s", "bogie1_lateral_acc_m_s2",
)

#: R for ``REDUCED_MEASUREMENTS`` from the sensor noise densities of configs/sensors.yaml
#: (disp 1e-5 m/sqrt(Hz), gyro 1.2217e-4 rad/s/sqrt(Hz), acc 1e-3 m/s^2/sqrt(Hz)) as N^2 / 2
#: (:func:`r_diag_from_noise_density`); recompute from the config when it changes.
REDUCED_R_DIAG = (5.0e-11, 7.4630e-9, 5.0e-11, 7.4630e-9, 7.4630e-9, 5.0e-7)
#: Force-state leak used when the wheelset yaw angles are not measured [s] (docs/features.md).
REDUCED_FORCE_TIME_CONSTANT_S = 0.3

#: Paper eq. 14, diagonal of Q (process noise intensity, state units^2 / s).
PAPER_Q_DIAG = (1e-10,) * 8 + (1e5, 1e5, 1e10, 1e10, 1e5, 1e5) + (1e20,) * 4
#: Paper eq. 15, diagonal of R for the eq.-11 measurements (measurement units^2 s).
PAPER_R_DIAG = (1e-3, 1.0) * 4 + (1e5,) * 4 + (1e10,) * 2


@dataclass(frozen=True)
class EstimatorModel:
    """Continuous-time model ``x' = A x + w``, ``y = C x + v``, ``E[w w'] = Q``, ``E[v v'] = R``.

    Attributes
    ----------
    A : numpy.ndarray, shape (18, 18)
        State matrix [1/s and physical units].
    C : numpy.ndarray, shape (p, 18)
        Measurement matrix, one row per name in ``measurement_names``.
    Q : numpy.ndarray, shape (18, 18)
        Process noise intensity [state unit^2 / s].
    R : numpy.ndarray, shape (p, p)
        Measurement noise intensity [measurement unit^2 s].
    measurement_names : tuple of str
        Run-file column of each measurement.
    state_names : tuple of str
        Name of each state (eq. 12 order).
    """

    A: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    measurement_names: tuple[str, ...]
    state_names: tuple[str, ...] = STATE_NAMES


def state_matrix(vehicle: VehicleParams, force_time_constant_s: float | None = None) -> np.ndarray:
    """State matrix A (18 x 18) of the half-vehicle estimator model (paper eqs. 1, 2, 13).

    Parameters
    ----------
    vehicle : railsim.params.VehicleParams
        Vehicle parameters (primary coil + bush in parallel).
    force_time_constant_s : float, optional
        None (default): F and M are pure random walks, paper eq. 13. A value tau
        makes them first-order Gauss-Markov, ``F' = -F / tau + w`` [s]: needed for a
        detectable model when the wheelset yaw angles are not measured (the mean
        creep moment on straight track is zero, so the estimate loses only its
        content below ``1 / (2 pi tau)``).

    Returns
    -------
    numpy.ndarray, shape (18, 18)
        A such that ``x' = A x`` (no noise) [SI].

    Notes
    -----
    Wheelset i at longitudinal position x_i = +a (FF), -a (FR) on the bogie
    (a the bogie semi-wheelbase), primary lateral spring/damper 2 k_y, 2 c_y per
    wheelset, primary yaw 2 k_x b1^2, 2 c_x b1^2 (b1 the lateral arm):

    .. math::

        m_w \\ddot y_i = -2k_y (y_i - y_b - x_i \\psi_b) - 2c_y(\\dot y_i - \\dot y_b - x_i\\dot\\psi_b) + F_i \\quad (1)

        I_w \\ddot\\psi_i = -2k_x b_1^2 (\\psi_i - \\psi_b) - 2c_x b_1^2 (\\dot\\psi_i - \\dot\\psi_b) + M_i \\quad (2)

    the bogie takes the reactions plus the secondary lateral spring/damper to
    the half body (k_y2, c_y2) and the secondary yaw stiffness k_psi2 (body yaw
    is not in a half-vehicle model); the half body (m_v / 2) takes the
    secondary lateral force; F, M are random walks (eq. 13).

    References
    ----------
    Ward, C. P. et al. (RSSB T959), sec. III-A/B, eqs. 1, 2, 12, 13; Table I.
    """
    v = vehicle
    mw, Iw = v.wheelset_mass_kg, v.wheelset_yaw_inertia_kg_m2
    mb, Ib = v.bogie_mass_kg, v.bogie_yaw_inertia_kg_m2
    mv = 0.5 * v.body_mass_kg
    ky, cy = 2.0 * v.primary_ky_N_m, 2.0 * v.primary_cy_N_s_m
    b1 = v.primary_lateral_arm_m
    kpsi, cpsi = 2.0 * v.primary_kx_N_m * b1**2, 2.0 * v.primary_cx_N_s_m * b1**2
    ky2, cy2, kpsi2 = v.secondary_lateral_stiffness_N_m, v.secondary_lateral_damping_N_s_m, v.secondary_yaw_stiffness_Nm_rad
    a = v.bogie_semi_wheelbase_m

    # generalised stiffness K and damping Cd on q = (y1, psi1, y2, psi2, yb, psib, yv): M q'' = -K q - Cd q' + f
    def spring_matrix(k_lat: float, k_yaw: float, k_sec: float, k_sec_yaw: float) -> np.ndarray:
        K = np.zeros((7, 7))
        for iy, ipsi, x in ((0, 1, a), (2, 3, -a)):
            # lateral: deflection d = y_i - y_b - x psi_b, gradient g over q
            g = np.zeros(7)
            g[iy], g[4], g[5] = 1.0, -1.0, -x
            K += k_lat * np.outer(g, g)
            # yaw: deflection psi_i - psi_b
            g = np.zeros(7)
            g[ipsi], g[5] = 1.0, -1.0
            K += k_yaw * np.outer(g, g)
        g = np.zeros(7)
        g[4], g[6] = 1.0, -1.0
        K += k_sec * np.outer(g, g)
        K[5, 5] += k_sec_yaw
        return K

    K = spring_matrix(ky, kpsi, ky2, kpsi2)
    Cd = spring_matrix(cy, cpsi, cy2, 0.0)
    mass = np.array([mw, Iw, mw, Iw, mb, Ib, mv])
    # q index -> (position state, velocity state)
    pos = [Y_FF, PSI_FF, Y_FR, PSI_FR, Y_BF, PSI_BF, Y_V]
    vel = [DY_FF, DPSI_FF, DY_FR, DPSI_FR, DY_BF, DPSI_BF, DY_V]
    A = np.zeros((N_STATES, N_STATES))
    for i in range(7):
        A[pos[i], vel[i]] = 1.0
        A[vel[i], pos] = -K[i] / mass[i]
        A[vel[i], vel] = -Cd[i] / mass[i]
    A[DY_FF, F_FF] = 1.0 / mw
    A[DY_FR, F_FR] = 1.0 / mw
    A[DPSI_FF, M_FF] = 1.0 / Iw
    A[DPSI_FR, M_FR] = 1.0 / Iw
    if force_time_constant_s is not None:
        if not force_time_constant_s > 0:
            raise ValueError(f"force_time_constant_s must be positive, got {force_time_constant_s!r}")
        for i in (F_FF, F_FR, M_FF, M_FR):
            A[i, i] = -1.0 / force_time_constant_s
    return A


def measurement_matrix(A: np.ndarray, names, accelerometer_offset_m: float = 0.0) -> np.ndarray:
    """Rows of C for named run-file channels.

    Parameters
    ----------
    A : numpy.ndarray, shape (18, 18)
        State matrix from :func:`state_matrix` (an accelerometer row is a row of A x).
    names : sequence of str
        Channels: any state name in eq. 11 order (``ws1_lateral_disp_m`` ...) or
        ``bogie1_lateral_acc_m_s2`` / ``body_lateral_acc_m_s2``.
    accelerometer_offset_m : float
        Longitudinal position of the bogie accelerometer ahead of the bogie
        centre [m]: it reads ``ydd_b + x psidd_b``.

    Returns
    -------
    numpy.ndarray, shape (len(names), 18)
    """
    rows = []
    for name in names:
        row = np.zeros(N_STATES)
        if name in STATE_NAMES[:14]:
            row[STATE_NAMES.index(name)] = 1.0
        elif name == "bogie1_lateral_acc_m_s2":
            row = A[DY_BF] + accelerometer_offset_m * A[DPSI_BF]
        elif name == "body_lateral_acc_m_s2":
            row = A[DY_V].copy()
        else:
            known = ", ".join(STATE_NAMES[:14] + ("bogie1_lateral_acc_m_s2", "body_lateral_acc_m_s2"))
            raise ValueError(f"unknown KBF measurement channel {name!r}: expected one of {known}")
        rows.append(row)
    return np.array(rows)


def build_model(vehicle: VehicleParams, measurement_names=FULL_MEASUREMENTS, *, q_diag=None, r_diag=None,
                accelerometer_offset_m: float = 0.0,
                force_time_constant_s: "float | None | str" = "auto") -> EstimatorModel:
    """The half-vehicle estimator model with a chosen measurement set and noise intensities.

    Parameters
    ----------
    vehicle : railsim.params.VehicleParams
        Vehicle parameters.
    measurement_names : sequence of str
        Run-file channels measured (default: the paper's eq. 11 set).
    q_diag : sequence of 18 float, optional
        Diagonal of Q [state unit^2/s]; default the paper's eq. 14.
    r_diag : sequence of float, optional
        Diagonal of R, one per measurement [unit^2 s]; default the paper's eq. 15
        for the eq.-11 set (required for any other set).
    accelerometer_offset_m : float
        Bogie accelerometer position ahead of the bogie centre [m].
    force_time_constant_s : float, None or "auto"
        Leak of the force states (see :func:`state_matrix`) [s]; None = pure
        random walks (eq. 13). ``"auto"`` (default): None when both wheelset
        yaw angles are measured, else ``REDUCED_FORCE_TIME_CONSTANT_S`` (without
        the angles a pure random walk leaves the model undetectable).

    Returns
    -------
    EstimatorModel
    """
    names = tuple(measurement_names)
    if isinstance(force_time_constant_s, str):
        if force_time_constant_s != "auto":
            raise ValueError(f"force_time_constant_s must be a number, None or 'auto', got {force_time_constant_s!r}")
        has_angles = "ws1_yaw_rad" in names and "ws2_yaw_rad" in names
        force_time_constant_s = None if has_angles else REDUCED_FORCE_TIME_CONSTANT_S
    A = state_matrix(vehicle, force_time_constant_s)
    C = measurement_matrix(A, names, accelerometer_offset_m)
    q = np.asarray(PAPER_Q_DIAG if q_diag is None else q_diag, dtype=float)
    if q.shape != (N_STATES,) or np.any(q < 0):
        raise ValueError(f"q_diag must hold {N_STATES} non-negative values, got shape {q.shape}")
    if r_diag is None:
        if names != FULL_MEASUREMENTS:
            raise ValueError("r_diag is required for a measurement set other than the paper's eq. 11")
        r_diag = PAPER_R_DIAG
    r = np.asarray(r_diag, dtype=float)
    if r.shape != (len(names),) or np.any(r <= 0):
        raise ValueError(f"r_diag must hold {len(names)} positive values (one per measurement), got shape {r.shape}")
    return EstimatorModel(A=A, C=C, Q=np.diag(q), R=np.diag(r), measurement_names=names)


def sensor_kind(name: str) -> str:
    """Noise-model kind of a run-file channel: ``disp``, ``vel``, ``yaw``, ``gyro`` or ``acc``."""
    for suffix, kind in (("_disp_m", "disp"), ("_vel_m_s", "vel"), ("_yaw_rate_rad_s", "gyro"),
                         ("_yaw_rad", "yaw"), ("_acc_m_s2", "acc")):
        if name.endswith(suffix):
            return kind
    raise ValueError(f"cannot tell the sensor kind of channel {name!r} from its unit suffix")


def r_diag_from_noise_density(names, noise_density_by_kind: dict) -> np.ndarray:
    """Measurement noise intensity R from one-sided white-noise densities.

    Parameters
    ----------
    names : sequence of str
        Run-file channels (units in the suffix).
    noise_density_by_kind : dict of str to float
        One-sided density per kind (``configs/sensors.yaml`` ``noise_density``) [unit/sqrt(Hz)].

    Returns
    -------
    numpy.ndarray
        Diagonal of R [unit^2 s]: ``N^2 / 2`` (one-sided density N to the
        two-sided intensity of continuous white noise; sampled at dt that is a
        variance of ``N^2 / (2 dt)``, i.e. ``N^2`` times the Nyquist band).
    """
    out = []
    for n in names:
        kind = sensor_kind(n)
        if kind not in noise_density_by_kind:
            raise ValueError(f"no noise density for sensor kind {kind!r} (channel {n!r})")
        out.append(float(noise_density_by_kind[kind]) ** 2 / 2.0)
    return np.array(out)
