"""Maximum-likelihood adhesion factor: a bank of Kalman filters, one per creep coefficient.

The KBF of :mod:`features.kbf` estimates the creep force and moment as random walks and knows no creep
law, so the creep coefficient has to be regressed afterwards (eq. 4), which needs the unmeasured track
alignment (docs/features.md). Here the creep law is *in* the model instead: one wheelset, its bogie and
the track alignment under it,

.. math::

    m_w \\ddot y = -k_y (y - y_b - x \\psi_b) - c_y (\\dot y - \\dot y_b - x \\dot\\psi_b)
                   - 2 f_{22} (\\dot y / V - \\psi) - K_{gy} (y - y_t)

    I_w \\ddot\\psi = -k_\\psi (\\psi - \\psi_b) - c_\\psi (\\dot\\psi - \\dot\\psi_b)
                      - 2 f_{11} l (l \\dot\\psi / V + \\lambda (y - y_t) / r_0)

(the linear creep law of the simulator's creepages, ``railsim.dynamics``; Wickens 2003, ch. 2) with
``f11 = kappa f11_Kalker`` and ``f22 = kappa f22_Kalker``: ``kappa`` is the *adhesion factor*, the
small-creepage slope of the creep curve over Kalker's coefficient ((kA + kS) / 2 in Polach's law,
Polach 2005 eq. 11). The bogie is a free body driven by white acceleration noise and measured by its
own sensors, so the model needs nothing above the primary suspension (no yaw damper, no body: any damper
family fits it). The track alignment is a second-order shaping filter of the ERRI B176 spectrum,
``y_t'' + V (Omega_r + Omega_c) y_t' + V^2 Omega_r Omega_c y_t = w`` with intensity
``pi A_a s^2 Omega_c^2 V^3`` (docs/design.md 3.6).

For each ``kappa`` of a log-spaced grid the steady-state Kalman filter of that model gives the Gaussian
log-likelihood of every sample's innovation; summed over a window (or the whole run) and maximised
over the grid (a parabola through the best three points in log ``kappa``) that is the window's
maximum-likelihood adhesion factor: multiple-model adaptive estimation (Magill 1965, IEEE Trans.
Automatic Control 10(4) 434-439). The measurement noise is read from the run itself, the median
power spectral density of each channel in a band above the vehicle's dynamics (:func:`noise_floor_r`),
so a logger's noise level needs no configuration, and the bogie's acceleration intensities are the
maximum-likelihood values of its own records (they grow a hundredfold from 100 km/h on smooth track to
200 km/h on rough).

Pure numerics: arrays and dataclasses in and out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from features.kbf import LinearRecursion, discrete_steady_state_gain, sla
from railsim.params import VehicleParams

# scipy.signal and railsim.contact (scipy.special) are imported where used: pipeline.feature_config imports
# this module for its settings, and a scorer whose model never reads these columns must start light

#: ERRI B176 lateral alignment constants (railsim.track, ERRI B176/DT 290, 1993): Omega_c, Omega_r [rad/m]
#: and the low-interference roughness A_a [m rad]
B176_OMEGA_C = 0.8246
B176_OMEGA_R = 0.0206
B176_LOW_A = 2.119e-7

N_STATES = 10  #: y, dy, psi, dpsi of the wheelset; y_t, dy_t of the track; y_b, dy_b, psi_b, dpsi_b of the bogie


def measurement_names(wheelset: int) -> tuple[str, ...]:
    """Run-file channels the estimator of one wheelset reads (its four and the front bogie's four), in order."""
    own = tuple(f"ws{wheelset}_{q}" for q in ("lateral_disp_m", "lateral_vel_m_s", "yaw_rad", "yaw_rate_rad_s"))
    return own + ("bogie1_lateral_disp_m", "bogie1_lateral_vel_m_s", "bogie1_yaw_rad", "bogie1_yaw_rate_rad_s")


@dataclass(frozen=True)
class CreepMLSettings:
    """Settings of the maximum-likelihood adhesion factor (``configs/features.yaml`` ``creep_ml``).

    The process-noise intensities are [assumed]: the maximum-likelihood values of a joint fit (adhesion
    factor and intensities) on the nominal coach's 200 km/h runs at the four levels (docs/features.md).
    """

    kappa_min: float = 0.01          #: smallest adhesion factor of the grid [-]
    kappa_max: float = 3.0           #: largest [-]
    n_kappa: int = 16                #: grid points, log-spaced
    #: white lateral / yaw acceleration intensity of the bogie [m^2/s^3], [rad^2/s^3]; None: the maximum-likelihood
    #: value of the run's own bogie records (:func:`free_body_intensity`), what the features stage uses
    bogie_lateral_q: float | None = None
    bogie_yaw_q: float | None = None
    q_min: float = 1e-7              #: grid of those intensities [unit^2/s^3]
    q_max: float = 1e-1
    n_q: int = 13
    track_scale: float = 0.7         #: alignment amplitude over ERRI B176 low interference [-]
    noise_band_Hz: tuple[float, float] = (30.0, 38.0)  #: band of the noise-floor estimate [Hz]
    skip_s: float = 1.0              #: start transient of the filters left out of every sum [s]

    def __post_init__(self) -> None:
        if not 0 < self.kappa_min < self.kappa_max or self.n_kappa < 3:
            raise ValueError("creep_ml: need 0 < kappa_min < kappa_max and n_kappa >= 3")
        if any(q is not None and not q > 0 for q in (self.bogie_lateral_q, self.bogie_yaw_q)) or not self.track_scale > 0:
            raise ValueError("creep_ml: bogie_lateral_q and bogie_yaw_q must be positive (or null: by maximum "
                             "likelihood), track_scale positive")
        if not 0 < self.q_min < self.q_max or self.n_q < 3:
            raise ValueError("creep_ml: need 0 < q_min < q_max and n_q >= 3")
        lo, hi = self.noise_band_Hz
        if not 0 < lo < hi:
            raise ValueError(f"creep_ml: noise_band_Hz must be two increasing positive frequencies, got {self.noise_band_Hz}")

    @property
    def kappas(self) -> np.ndarray:
        return np.geomspace(self.kappa_min, self.kappa_max, self.n_kappa)


def continuous_model(vehicle: VehicleParams, kappa: float, speed_m_s: float, wheelset: int,
                     settings: CreepMLSettings = CreepMLSettings(), patch=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, Q, C)`` of one wheelset with the creep law at adhesion factor ``kappa`` (module docstring).

    Wheelset 1 sits ``+a`` ahead of the bogie centre, wheelset 2 ``-a`` behind it (``a`` the
    semi-wheelbase); primary suspension of coil and bush in parallel, as :mod:`features.kbf_model`.
    ``patch``: the vehicle's ``railsim.contact.contact_patch`` when the caller has it (a bank builds it once).
    """
    if wheelset not in (1, 2):
        raise ValueError(f"wheelset must be 1 or 2 (the front bogie), got {wheelset!r}")
    v, V = vehicle, float(speed_m_s)
    if not V > 0:
        raise ValueError(f"speed_m_s must be positive, got {speed_m_s!r}")
    if patch is None:
        from railsim.contact import contact_patch  # noqa: PLC0415 (lazy, see the imports)

        patch = contact_patch(v)
    f11, f22 = kappa * patch.f11_N, kappa * patch.f22_N
    mw, Iw = v.wheelset_mass_kg, v.wheelset_yaw_inertia_kg_m2
    ky, cy = 2.0 * v.primary_ky_N_m, 2.0 * v.primary_cy_N_s_m
    b1 = v.primary_lateral_arm_m
    kpsi, cpsi = 2.0 * v.primary_kx_N_m * b1**2, 2.0 * v.primary_cx_N_s_m * b1**2
    l, r0, lam, kgy = v.contact_semi_distance_m, v.wheel_radius_m, v.conicity, v.gravitational_stiffness_N_m
    x = v.bogie_semi_wheelbase_m if wheelset == 1 else -v.bogie_semi_wheelbase_m
    A = np.zeros((N_STATES, N_STATES))
    A[0, 1] = A[2, 3] = A[4, 5] = A[6, 7] = A[8, 9] = 1.0
    # lateral: suspension to the bogie point under the wheelset, lateral creep, gravitational stiffness
    A[1, [0, 1, 2, 4]] = [(-ky - kgy) / mw, (-cy - 2.0 * f22 / V) / mw, 2.0 * f22 / mw, kgy / mw]
    A[1, [6, 7, 8, 9]] = [ky / mw, cy / mw, ky * x / mw, cy * x / mw]
    # yaw: primary yaw suspension, longitudinal creep (rolling-radius difference and yaw rate)
    A[3, [0, 2, 3, 4]] = [-2.0 * f11 * l * lam / r0 / Iw, -kpsi / Iw, (-cpsi - 2.0 * f11 * l * l / V) / Iw,
                          2.0 * f11 * l * lam / r0 / Iw]
    A[3, [8, 9]] = [kpsi / Iw, cpsi / Iw]
    # track: second-order shaping filter of the B176 spectrum at speed V
    A[5, [4, 5]] = [-V * V * B176_OMEGA_R * B176_OMEGA_C, -V * (B176_OMEGA_R + B176_OMEGA_C)]
    q = np.zeros(N_STATES)
    q[5] = np.pi * B176_LOW_A * settings.track_scale**2 * B176_OMEGA_C**2 * V**3
    if settings.bogie_lateral_q is None or settings.bogie_yaw_q is None:
        raise ValueError("continuous_model needs the bogie's intensities: set them, or use window_log_kappa "
                         "(which estimates them from the run)")
    q[7], q[9] = settings.bogie_lateral_q, settings.bogie_yaw_q
    C = np.zeros((8, N_STATES))
    C[[0, 1, 2, 3, 4, 5, 6, 7], [0, 1, 2, 3, 6, 7, 8, 9]] = 1.0
    return A, np.diag(q), C


def van_loan(A: np.ndarray, Q: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Qd)``: ``x' = A x + w`` (intensity ``Q``) sampled exactly at ``dt_s`` (Van Loan 1978, one
    matrix exponential of the ``2n x 2n`` block matrix)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Q, A.T
    E = sla.expm(M * dt_s)
    Ad = E[n:, n:].T
    Qd = Ad @ E[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


def noise_floor_r(z: np.ndarray, sample_rate_Hz: float, band_Hz: tuple[float, float]) -> np.ndarray:
    """Continuous measurement-noise intensity of each channel, ``R = S / 2`` from the median one-sided
    power spectral density ``S`` (Welch) in ``band_Hz``: the run's own noise floor, where the vehicle's
    motion has no power left. Shape ``(p,)`` [unit^2 s]."""
    from scipy.signal import welch  # noqa: PLC0415 (lazy, see the imports)

    z = np.asarray(z, dtype=float)
    f, S = welch(z, fs=sample_rate_Hz, nperseg=min(512, len(z)), axis=0)
    band = (f >= band_Hz[0]) & (f <= band_Hz[1])
    if not band.any():
        raise ValueError(f"noise band {band_Hz} Hz holds no frequency of a {len(z)}-sample record at "
                         f"{sample_rate_Hz:g} Hz")
    # a channel without noise (a simulator's truth) would leave the Riccati equation singular: at least a
    # millionth of the channel's median density over the whole spectrum (the median: a drift does not move it)
    floor = 1e-6 * np.median(S, axis=0) / 2.0
    return np.maximum(np.median(S[band], axis=0) / 2.0, np.maximum(floor, np.finfo(float).tiny))


def free_body_intensity(z: np.ndarray, r_diag: np.ndarray, dt_s: float, q_grid: np.ndarray, skip: int = 0) -> float:
    """Maximum-likelihood white-acceleration intensity ``q`` of a free body from its position and velocity
    records ``z`` (shape ``(N, 2)``, noise intensities ``r_diag``): one two-state steady-state filter per ``q``
    of ``q_grid``, the innovation log-likelihood maximised as :func:`log_kappa_hat` does [unit^2/s^3].

    The bogie's accelerations grow with speed and track irregularity by two orders of magnitude over the
    fleet's conditions; a fixed intensity that suits 200 km/h lets the bogie's sensor noise through at
    100 km/h on smooth track, where it reads as stiffer creep (docs/features.md).
    """
    z = np.asarray(z, dtype=float)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    C = np.eye(2)
    Rd = np.diag(np.asarray(r_diag, dtype=float)) / dt_s
    ll = []
    for q in q_grid:
        Ad, Qd = van_loan(A, np.diag([0.0, q]), dt_s)
        Kd, P = discrete_steady_state_gain(Ad, C, Qd, Rd, return_covariance=True)
        S = P + Rd
        x_post = LinearRecursion((np.eye(2) - Kd) @ Ad, Kd, what="free-body filter").run(z)
        nu = (z - np.vstack([np.zeros((1, 2)), x_post[:-1] @ Ad.T]))[skip:]
        ll.append(-0.5 * (np.einsum("ij,jk,ik->", nu, np.linalg.inv(S), nu) + len(nu) * np.linalg.slogdet(S)[1]))
    return float(np.exp(log_kappa_hat(np.array(ll)[:, None], q_grid)[0]))


def with_bogie_intensities(z: np.ndarray, r_diag: np.ndarray, dt_s: float, settings: CreepMLSettings) -> CreepMLSettings:
    """``settings`` with each bogie intensity left None estimated from the run (:func:`free_body_intensity` on the
    bogie's lateral displacement and velocity, and on its yaw angle and rate: columns 4-5 and 6-7 of ``z``)."""
    from dataclasses import replace  # noqa: PLC0415

    grid = np.geomspace(settings.q_min, settings.q_max, settings.n_q)
    skip = int(round(settings.skip_s / dt_s))
    lat, yaw = settings.bogie_lateral_q, settings.bogie_yaw_q
    if lat is None:
        lat = free_body_intensity(z[:, 4:6], r_diag[4:6], dt_s, grid, skip)
    if yaw is None:
        yaw = free_body_intensity(z[:, 6:8], r_diag[6:8], dt_s, grid, skip)
    return replace(settings, bogie_lateral_q=lat, bogie_yaw_q=yaw)


@dataclass
class FilterBank:
    """One steady-state Kalman filter per adhesion factor of ``kappas`` (:func:`filter_bank`)."""

    kappas: np.ndarray
    Ad: list
    C: np.ndarray
    recursions: list
    S_inv: list
    logdet_S: np.ndarray

    def sample_log_likelihood(self, z: np.ndarray) -> np.ndarray:
        """Gaussian log-likelihood of each sample's innovation under each filter, shape ``(K, N)``, without
        the ``-p/2 log 2 pi`` constant (the same for every filter)."""
        z = np.asarray(z, dtype=float)
        out = np.empty((len(self.kappas), len(z)))
        for i, (Ad, rec, Si) in enumerate(zip(self.Ad, self.recursions, self.S_inv)):
            x_post = rec.run(z)
            x_prior = np.vstack([np.zeros((1, N_STATES)), x_post[:-1] @ Ad.T])
            nu = z - x_prior @ self.C.T
            out[i] = -0.5 * (np.einsum("ij,jk,ik->i", nu, Si, nu) + self.logdet_S[i])
        return out


def filter_bank(vehicle: VehicleParams, speed_m_s: float, wheelset: int, r_diag: np.ndarray, dt_s: float,
                settings: CreepMLSettings = CreepMLSettings()) -> FilterBank:
    """The bank of steady-state filters of one wheelset at one speed (``R_d = R / dt``, steady gain from the DARE)."""
    from railsim.contact import contact_patch  # noqa: PLC0415 (lazy, see the imports)

    Ads, recs, Sis, lds = [], [], [], []
    Rd = np.diag(np.asarray(r_diag, dtype=float)) / dt_s
    C = None
    patch = contact_patch(vehicle)  # once for the bank: 16 % of its time when built per filter
    for kappa in settings.kappas:
        A, Q, C = continuous_model(vehicle, kappa, speed_m_s, wheelset, settings, patch)
        Ad, Qd = van_loan(A, Q, dt_s)
        Kd, P = discrete_steady_state_gain(Ad, C, Qd, Rd, return_covariance=True)
        S = C @ P @ C.T + Rd
        Ads.append(Ad)
        recs.append(LinearRecursion((np.eye(N_STATES) - Kd @ C) @ Ad, Kd, np.sqrt(np.abs(np.diag(P))),
                                    what="adhesion-factor filter"))
        Sis.append(np.linalg.inv(S))
        lds.append(np.linalg.slogdet(S)[1])
    return FilterBank(settings.kappas, Ads, C, recs, Sis, np.array(lds))


def log_kappa_hat(log_likelihood: np.ndarray, kappas: np.ndarray) -> np.ndarray:
    """Maximum-likelihood ``log kappa`` of each column of ``log_likelihood`` (shape ``(K, W)``): the grid's
    best point, refined by the parabola through it and its neighbours (clipped to them); at a grid end, the end.

    >>> k = np.geomspace(0.1, 10.0, 5)
    >>> ll = -(np.log(k) - np.log(2.0))[:, None] ** 2   # a parabola in log kappa, peak at 2
    >>> float(np.round(np.exp(log_kappa_hat(ll, k))[0], 6))
    2.0
    """
    ll = np.asarray(log_likelihood, dtype=float)
    x = np.log(np.asarray(kappas, dtype=float))
    i = np.argmax(ll, axis=0)
    out = x[i].copy()
    inner = (i > 0) & (i < len(x) - 1)
    j = np.flatnonzero(inner)
    if j.size:
        x0, x1, x2 = x[i[j] - 1], x[i[j]], x[i[j] + 1]
        y0, y1, y2 = ll[i[j] - 1, j], ll[i[j], j], ll[i[j] + 1, j]
        # vertex of the parabola through three points (x0, y0), (x1, y1), (x2, y2)
        num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
        den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
        with np.errstate(divide="ignore", invalid="ignore"):
            vertex = x1 - 0.5 * num / den
        ok = np.isfinite(vertex) & (den != 0)
        out[j[ok]] = np.clip(vertex[ok], x0[ok], x2[ok])
    return out


def window_log_kappa(z: np.ndarray, speed_m_s: float, vehicle: VehicleParams, wheelset: int, win: int, step: int,
                     n_windows: int, sample_rate_Hz: float,
                     settings: CreepMLSettings = CreepMLSettings()) -> tuple[np.ndarray, float]:
    """Maximum-likelihood ``log kappa`` of each window (``n_windows`` of ``win`` samples every ``step``) and of
    the whole run, from one wheelset's :func:`measurement_names` channels ``z`` (shape ``(N, 8)``; run means
    removed here). Bogie intensities left None in ``settings`` are estimated from the record first
    (:func:`with_bogie_intensities`). NaN throughout for a record with a non-finite sample or whose noise leaves
    a filter of the bank without a stabilising Riccati solution. :func:`wheelsets_log_kappa` for one wheelset."""
    return wheelsets_log_kappa({wheelset: z}, speed_m_s, vehicle, win, step, n_windows, sample_rate_Hz, settings)[wheelset]


def wheelsets_log_kappa(z_by_wheelset: dict[int, np.ndarray], speed_m_s: float, vehicle: VehicleParams, win: int,
                        step: int, n_windows: int, sample_rate_Hz: float,
                        settings: CreepMLSettings = CreepMLSettings()) -> dict[int, tuple[np.ndarray, float]]:
    """:func:`window_log_kappa` of several wheelsets of one bogie (wheelset -> its ``(N, 8)`` channels): the bogie's
    intensities, which only its four channels decide, are estimated once for all of them."""
    dt_s = 1.0 / sample_rate_Hz
    nan = (np.full(n_windows, np.nan), float("nan"))
    out: dict[int, tuple[np.ndarray, float]] = {}
    shared = None  # the settings with the bogie's intensities, from the first wheelset that can be filtered
    for wheelset, z in z_by_wheelset.items():
        z = np.asarray(z, dtype=float)
        if not np.isfinite(z).all():  # a gap: the filters need every sample
            out[wheelset] = nan
            continue
        z = z - z.mean(axis=0)
        r = noise_floor_r(z, sample_rate_Hz, settings.noise_band_Hz)
        try:
            if shared is None:
                shared = with_bogie_intensities(z, r, dt_s, settings)
            bank = filter_bank(vehicle, speed_m_s, wheelset, r, dt_s, shared)
        except (ValueError, np.linalg.LinAlgError):  # no stabilising Riccati solution for this record's noise
            out[wheelset] = nan
            continue
        ll = bank.sample_log_likelihood(z)
        ll[:, : int(round(settings.skip_s * sample_rate_Hz))] = 0.0
        cs = np.concatenate([np.zeros((ll.shape[0], 1)), np.cumsum(ll, axis=1)], axis=1)
        starts = np.arange(n_windows) * step
        out[wheelset] = (log_kappa_hat(cs[:, starts + win] - cs[:, starts], bank.kappas),
                         float(log_kappa_hat(cs[:, -1:], bank.kappas)[0]))
    return out


__all__ = ["CreepMLSettings", "FilterBank", "continuous_model", "filter_bank", "free_body_intensity", "log_kappa_hat",
           "measurement_names", "noise_floor_r", "van_loan", "wheelsets_log_kappa", "window_log_kappa",
           "with_bogie_intensities", "N_STATES"]
