"""Kalman-Bucy creep force estimator: Riccati gains, exact discretisation, filters.

Generic estimation numerics on ``x' = A x + w``, ``y = C x + v`` (the model
itself is in :mod:`features.kbf_model`):

* :func:`steady_state_gain` - continuous steady-state gain from the CARE,
  solved on a diagonally scaled problem (the paper's Q and R span 1e-10 to 1e20);
* :func:`discretize` - exact zero-order sampling, Van Loan's method for Q;
* :func:`discrete_steady_state_gain` - the sampled filter's steady gain (DARE, scaled);
* :func:`time_varying_filter` - covariance-propagating Kalman filter (checks);
* :class:`SteadyStateFilter` - the fast steady-state filter over a record;
* :class:`SteadyStateSmoother` - the fixed-interval RTS smoother with steady gains
  (offline: every estimate uses the whole record), :func:`rts_smoother` its
  time-varying textbook form (checks);
* :func:`estimate_creep_forces` - run-file columns in, F and M per wheelset out.

Sampled measurements of a continuous white noise of intensity R have
covariance ``R / dt`` (``dt`` the sample interval).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from features.kbf_model import F_FF, F_FR, M_FF, M_FR, EstimatorModel


class _LazyLinalg:
    """``scipy.linalg``, imported on first use: importing it (with scipy's array-API layer, which probes
    numpy's attributes and so imports numpy.f2py) was ~0.3 s of a scoring call whose model never runs
    the KBF (the CNN's); a feature-table model's scorer loads it before forking its workers
    (``pipeline.scoring.warm_worker`` solves the filter's Riccati equation)."""

    def __getattr__(self, name: str):
        import scipy.linalg  # noqa: PLC0415

        return getattr(scipy.linalg, name)


sla = _LazyLinalg()


# ----------------------------------------------------------------------------- scaling
def _covariance_scale(P: np.ndarray) -> np.ndarray:
    """``sqrt(diag P)``, with 1 where that is zero or not finite."""
    d = np.sqrt(np.abs(np.diag(P)))
    return np.where(np.isfinite(d) & (d > 0), d, 1.0)


def _scales(C: np.ndarray, Q: np.ndarray, R: np.ndarray, P_guess: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """State and measurement scale vectors D, E (x = D xs, y = E ys)."""
    return _covariance_scale(Q if P_guess is None else P_guess), np.sqrt(np.diag(R))


def scale_model(A, C, Q, R, D, E):
    """Similarity-scaled model for ``x = D x_s``, ``y = E y_s``: returns ``(A_s, C_s, Q_s, R_s)``."""
    Di, Ei = 1.0 / D, 1.0 / E
    As = Di[:, None] * A * D[None, :]
    Cs = Ei[:, None] * C * D[None, :]
    Qs = Di[:, None] * Q * Di[None, :]
    Rs = Ei[:, None] * R * Ei[None, :]
    return As, Cs, Qs, Rs


def _solve_scaled(solve, A, C, Q, R, refine: int):
    """Riccati solution ``solve(A', C', Q, R)`` (CARE or DARE) in diagonally scaled coordinates.

    The scales come from the problem (and, after the first pass, from the previous
    solution), so the solver sees O(1) numbers across the paper's 1e-10..1e20 spread.
    Returns ``(P, Ps, Cs, Rs, D, E)``: the solution, its scaled form, the scaled C and R,
    and the state and measurement scales.
    """
    P = None
    for _ in range(1 + max(0, int(refine))):
        D, E = _scales(C, Q, R, P)
        As, Cs, Qs, Rs = scale_model(A, C, Q, R, D, E)
        Ps = solve(As.T, Cs.T, Qs, Rs)
        Ps = 0.5 * (Ps + Ps.T)
        P = D[:, None] * Ps * D[None, :]
    return P, Ps, Cs, Rs, D, E


def care_residual(A, C, Q, R, P, D=None) -> float:
    """Relative residual of ``A P + P A' - P C' R^-1 C P + Q = 0``, in the scaled coordinates.

    Parameters
    ----------
    A, C, Q, R : numpy.ndarray
        Model matrices.
    P : numpy.ndarray
        Candidate solution.
    D : numpy.ndarray, optional
        State scale vector; default ``sqrt(diag P)``.

    Returns
    -------
    float
        ``max |res_s| / max(|A_s P_s|, |P_s C_s' C_s P_s|, |Q_s|)`` with ``X_s = D^-1 X D^-1`` [-].
    """
    if D is None:
        D = np.sqrt(np.abs(np.diag(P)))
        D = np.where(D > 0, D, 1.0)
    Di = 1.0 / D
    sc = lambda X: Di[:, None] * X * Di[None, :]  # noqa: E731
    AP = A @ P
    PCRCP = P @ C.T @ np.linalg.solve(R, C @ P)
    res = AP + AP.T - PCRCP + Q
    denom = max(np.abs(sc(AP)).max(), np.abs(sc(PCRCP)).max(), np.abs(sc(Q)).max())
    return float(np.abs(sc(res)).max() / denom)


def steady_state_gain(A, C, Q, R, *, return_covariance: bool = False, refine: int = 1):
    """Steady-state Kalman-Bucy gain ``K = P C' R^-1`` from the continuous algebraic Riccati equation.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix [1/s].
    C : array_like, shape (p, n)
        Measurement matrix.
    Q : array_like, shape (n, n)
        Process noise intensity, ``E[w(t) w(s)'] = Q delta(t - s)`` [state unit^2/s].
    R : array_like, shape (p, p)
        Measurement noise intensity [measurement unit^2 s], positive definite.
    return_covariance : bool
        Also return the error covariance P.
    refine : int
        Number of re-scalings with ``sqrt(diag P)`` of the previous solution.

    Returns
    -------
    K : numpy.ndarray, shape (n, p)
        Steady-state gain [state unit / measurement unit / s].
    P : numpy.ndarray, shape (n, n)
        Steady-state error covariance (only with ``return_covariance``).

    Notes
    -----
    P solves :math:`A P + P A^T - P C^T R^{-1} C P + Q = 0` and
    :math:`K = P C^T R^{-1}` (Kalman & Bucy 1961; paper sec. III-B).
    The problem is solved in the scaled coordinates ``x = D x_s``,
    ``y = E y_s`` (``E = sqrt(diag R)``, D first ``sqrt(diag Q)`` and then
    ``sqrt(diag P)`` of the previous pass), where it is well conditioned even
    with the paper's 1e-10..1e20 spread, by ``scipy.linalg.solve_continuous_are``
    on the dual problem. Scalar check: for x' = a x + w, y = x + v,
    :math:`P = a r + \\sqrt{a^2 r^2 + q r}` and :math:`K = P / r`
    (the positive root of :math:`2 a P - P^2/r + q = 0`).

    References
    ----------
    Kalman, R. E., Bucy, R. S. (1961), New results in linear filtering and
    prediction theory, J. Basic Eng. 83. Ward et al. (RSSB T959), eqs. 11-15.

    Examples
    --------
    >>> K = steady_state_gain([[-1.0]], [[1.0]], [[3.0]], [[1.0]])
    >>> round(float(K[0, 0]), 12)   # a r + sqrt(a^2 r^2 + q r) = -1 + 2
    1.0
    """
    A, C, Q, R = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (A, C, Q, R))
    P = _solve_scaled(sla.solve_continuous_are, A, C, Q, R, refine)[0]
    K = P @ C.T @ np.linalg.inv(R)
    return (K, P) if return_covariance else K


# ----------------------------------------------------------------------------- discretisation
def discretize(A, Q, dt_s: float, *, method: str = "quadrature", nodes: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Exact sampling of ``x' = A x + w``: ``Ad = e^{A dt}`` and ``Qd = int_0^dt e^{A s} Q e^{A^T s} ds``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix [1/s].
    Q : array_like, shape (n, n)
        Process noise intensity, symmetric positive semi-definite [unit^2/s].
    dt_s : float
        Sample interval [s].
    method : {"quadrature", "van_loan"}
        How to evaluate the Qd integral (see Notes).
    nodes : int
        Gauss-Legendre nodes of the quadrature.

    Returns
    -------
    Ad : numpy.ndarray, shape (n, n)
        Transition matrix [-].
    Qd : numpy.ndarray, shape (n, n)
        Discrete process noise covariance [unit^2].

    Notes
    -----
    ``"van_loan"`` (Van Loan 1978): with :math:`H = [[-A, Q], [0, A^T]] dt`,
    :math:`e^H = [[\\cdot, G], [0, F^T]]`, :math:`A_d = F`, :math:`Q_d = F G`.
    The product F G cancels: on the paper's model (Q from 1e-10 to 1e20) it keeps
    only ~5 significant digits of Qd in the scaled sense. ``"quadrature"`` (default)
    writes :math:`Q = L L^T` and sums :math:`w_k (e^{A s_k} L)(e^{A s_k} L)^T`
    over Gauss-Legendre nodes :math:`s_k` in [0, dt]: a sum of positive
    semi-definite terms, symmetric PSD by construction, and for an entire integrand with
    :math:`\\|A\\| dt` of a few units 24 nodes are exact to rounding
    (tests: scalar closed form :math:`q (e^{2 a dt} - 1) / (2 a)`, and
    Van Loan on a well-scaled model).

    References
    ----------
    Van Loan, C. F. (1978), Computing integrals involving the matrix
    exponential, IEEE Trans. Automatic Control 23(3).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s!r}")
    n = A.shape[0]
    Ad = sla.expm(A * dt_s)
    if method == "van_loan":
        H = np.zeros((2 * n, 2 * n))
        H[:n, :n] = -A
        H[:n, n:] = Q
        H[n:, n:] = A.T
        E = sla.expm(H * dt_s)
        Qd = E[n:, n:].T @ E[:n, n:]
    elif method == "quadrature":
        w_eig, U = np.linalg.eigh(0.5 * (Q + Q.T))
        L = U * np.sqrt(np.clip(w_eig, 0.0, None))[None, :]
        if np.allclose(Q, np.diag(np.diag(Q)), rtol=0.0, atol=0.0):
            L = np.diag(np.sqrt(np.clip(np.diag(Q), 0.0, None)))  # exact for the diagonal Q of eq. 14
        s, w = np.polynomial.legendre.leggauss(int(nodes))
        s = 0.5 * dt_s * (s + 1.0)
        w = 0.5 * dt_s * w
        Qd = np.zeros((n, n))
        for sk, wk in zip(s, w):
            G = sla.expm(A * sk) @ L
            Qd += wk * (G @ G.T)
    else:
        raise ValueError(f"unknown discretisation method {method!r}: expected 'quadrature' or 'van_loan'")
    return Ad, 0.5 * (Qd + Qd.T)


def discrete_steady_state_gain(Ad, C, Qd, Rd, *, return_covariance: bool = False, refine: int = 1):
    """Steady-state gain of the sampled filter (predicted covariance from the DARE, scaled).

    Parameters
    ----------
    Ad, C, Qd, Rd : array_like
        Discrete model ``x[k+1] = Ad x[k] + w[k]``, ``z[k] = C x[k] + v[k]``,
        ``cov w = Qd``, ``cov v = Rd``.
    return_covariance : bool
        Also return the predicted (a priori) covariance P.
    refine : int
        Re-scalings with ``sqrt(diag P)``.

    Returns
    -------
    Kd : numpy.ndarray, shape (n, p)
        Update gain :math:`K = P C^T (C P C^T + R_d)^{-1}` [-].
    P : numpy.ndarray
        A priori steady covariance (only with ``return_covariance``).

    Notes
    -----
    P solves :math:`P = A_d P A_d^T - A_d P C^T (C P C^T + R_d)^{-1} C P A_d^T + Q_d`
    (``scipy.linalg.solve_discrete_are`` on the dual problem, in scaled coordinates).
    """
    Ad, C, Qd, Rd = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (Ad, C, Qd, Rd))
    P, Ps, Cs, Rs, D, E = _solve_scaled(sla.solve_discrete_are, Ad, C, Qd, Rd, refine)
    Ks = Ps @ Cs.T @ np.linalg.inv(Cs @ Ps @ Cs.T + Rs)
    Kd = D[:, None] * Ks / E[None, :]
    return (Kd, P) if return_covariance else Kd


# ----------------------------------------------------------------------------- filters
def time_varying_filter(Ad, C, Qd, Rd, z, x0=None, P0=None):
    """Covariance-propagating Kalman filter (predict, then update, for each sample).

    Parameters
    ----------
    Ad, C, Qd, Rd : array_like
        Discrete model (see :func:`discrete_steady_state_gain`).
    z : array_like, shape (N, p)
        Measurements [unit].
    x0 : array_like, shape (n,), optional
        Initial state estimate (default zeros).
    P0 : array_like, shape (n, n), optional
        Initial covariance (default ``Qd * 1e3 + 0``-free: the steady a priori P x 10).

    Returns
    -------
    x : numpy.ndarray, shape (N, n)
        A posteriori estimates.
    P : numpy.ndarray, shape (n, n)
        Final a posteriori covariance.
    K : numpy.ndarray, shape (n, p)
        Final gain.

    Notes
    -----
    Predict :math:`x^- = A_d x,\\ P^- = A_d P A_d^T + Q_d`; update
    :math:`K = P^- C^T (C P^- C^T + R_d)^{-1}`, :math:`x = x^- + K (z - C x^-)`,
    Joseph form :math:`P = (I - K C) P^- (I - K C)^T + K R_d K^T`.
    A Python loop: for checks and short records.
    """
    Ad, C, Qd, Rd = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (Ad, C, Qd, Rd))
    z = np.asarray(z, dtype=float)
    n = Ad.shape[0]
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    if P0 is None:
        P0 = 10.0 * discrete_steady_state_gain(Ad, C, Qd, Rd, return_covariance=True)[1]
    P = np.array(P0, dtype=float)
    out = np.empty((z.shape[0], n))
    I = np.eye(n)
    K = np.zeros((n, C.shape[0]))
    for k in range(z.shape[0]):
        _, _, x, P, K = _predict_update(Ad, C, Qd, Rd, I, x, P, z[k])
        out[k] = x
    return out, P, K


def _predict_update(Ad, C, Qd, Rd, I, x, P, z_k):
    """One Kalman step: (x-, P-, x, P, K) from the estimate ``x``, ``P`` before sample ``z_k``."""
    xm = Ad @ x                                 # x- = Ad x
    Pm = Ad @ P @ Ad.T + Qd                     # P- = Ad P Ad' + Qd
    S = C @ Pm @ C.T + Rd                       # innovation covariance
    K = np.linalg.solve(S, C @ Pm).T            # K = P- C' S^-1 (S, P symmetric)
    x = xm + K @ (z_k - C @ xm)                 # x = x- + K (z - C x-)
    IKC = I - K @ C
    P = IKC @ Pm @ IKC.T + K @ Rd @ K.T         # Joseph form
    return xm, Pm, x, 0.5 * (P + P.T), K


class LinearRecursion:
    """Fast time-invariant recursion ``x[k] = T x[k-1] + B u[k]`` over a record.

    Runs in modal coordinates ``xi = V^-1 x`` (``T = V diag(lam) V^-1``), one
    first-order recursion per mode through ``scipy.signal.lfilter``, with two
    matrix products per record. When ``V`` is ill-conditioned (``cond(V) >
    max_modal_condition``) it falls back to a plain loop. The steady-state
    filter (``T = (I - K_d C) A_d``) and the backward pass of the steady-state
    smoother (``T = G``, the smoother gain) are both such recursions.

    Parameters
    ----------
    T : numpy.ndarray, shape (n, n)
        Transition of the recursion, spectral radius < 1.
    B : numpy.ndarray, shape (n, m)
        Input matrix.
    state_scale : numpy.ndarray, shape (n,), optional
        Typical size of each state (e.g. ``sqrt(diag P)``) for conditioning the modal form.
    max_modal_condition : float
        Largest accepted condition number of the (scaled) eigenvector matrix.
    what : str
        Name of the recursion in error messages.
    """

    def __init__(self, T, B, state_scale=None, max_modal_condition: float = 1e6, what: str = "recursion") -> None:
        self.T = np.asarray(T, dtype=float)
        self.B = np.asarray(B, dtype=float)
        # eigenvectors in diagonally scaled coordinates x = d x_s (the better of a
        # matrix balancing of T and the caller's scale, e.g. sqrt(diag P))
        candidates = [sla.matrix_balance(self.T, permute=False, separate=True)[1][0]]
        if state_scale is not None:
            candidates.append(np.asarray(state_scale, dtype=float))
        best = None
        for d in candidates:
            lam, Vs = np.linalg.eig(self.T * d[None, :] / d[:, None])
            cond = np.linalg.cond(Vs)
            if best is None or cond < best[0]:
                best = (cond, d, lam, Vs)
        cond, d, lam, Vs = best
        if np.max(np.abs(lam)) >= 1.0:
            raise ValueError(f"{what} is unstable: max |eig| = {np.max(np.abs(lam)):.6g}")
        self.modal_condition = float(cond)
        self.modal = bool(cond < max_modal_condition)
        if self.modal:
            Vsi = np.linalg.inv(Vs)
            self._lam = lam
            self._V = d[:, None] * Vs                 # x = V xi
            self._Vi = Vsi / d[None, :]               # xi = V^-1 x
            self._Vi_B = self._Vi @ self.B

    def run(self, u, x0=None, outputs=None) -> np.ndarray:
        """Run the recursion over a record.

        Parameters
        ----------
        u : array_like, shape (N, m)
            Inputs, one row per step.
        x0 : array_like, shape (n,), optional
            State before the first step (default zeros).
        outputs : sequence of int, optional
            State indices to return (default all); fewer outputs are cheaper.

        Returns
        -------
        numpy.ndarray, shape (N, len(outputs))

        Notes
        -----
        Per mode, :math:`\\xi_k = \\lambda \\xi_{k-1} + w_k` with
        :math:`w = V^{-1} B u`. A conjugate pair is run once, in real
        arithmetic: with :math:`p, q` the real and imaginary parts of w passed through
        :math:`1 / (1 - 2\\,\\mathrm{Re}\\lambda\\, q^{-1} + |\\lambda|^2 q^{-2})`,
        :math:`\\mathrm{Re}\\,\\xi_k = p_k - \\mathrm{Re}\\lambda\\, p_{k-1} - \\mathrm{Im}\\lambda\\, q_{k-1}`,
        :math:`\\mathrm{Im}\\,\\xi_k = q_k - \\mathrm{Re}\\lambda\\, q_{k-1} + \\mathrm{Im}\\lambda\\, p_{k-1}`,
        and :math:`x = \\sum 2 (\\mathrm{Re} v\\, \\mathrm{Re}\\xi - \\mathrm{Im} v\\, \\mathrm{Im}\\xi)`.
        """
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.B.shape[1]:
            raise ValueError(f"input must have shape (N, {self.B.shape[1]}), got {u.shape}")
        n = self.T.shape[0]
        rows = np.arange(n) if outputs is None else np.asarray(outputs, dtype=int)
        x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
        if not self.modal:
            return self._run_loop(u, x0)[:, rows]
        return self._run_modal(u, x0, rows)

    def _prepare_real_modes(self) -> None:
        """Real input and output weights: one row per real mode, two per conjugate pair."""
        lam, n = self._lam, self.T.shape[0]
        W, Vout, plan = [], [], []
        for i in range(n):
            L = lam[i]
            if abs(L.imag) <= 1e-13 * max(abs(L), 1e-300):
                plan.append((L.real, 0.0, len(W), -1, i))
                W.append(self._Vi_B[i].real)
                Vout.append(self._V[:, i].real)
            elif L.imag > 0:
                plan.append((L.real, L.imag, len(W), len(W) + 1, i))
                W += [self._Vi_B[i].real, self._Vi_B[i].imag]
                Vout += [2.0 * self._V[:, i].real, -2.0 * self._V[:, i].imag]
        self._W = np.array(W)
        self._Vout = np.array(Vout).T          # (n, n_real): x = Vout @ [Re xi; Im xi]
        self._plan = plan

    def _run_modal(self, u: np.ndarray, x0: np.ndarray, rows: np.ndarray) -> np.ndarray:
        import scipy.signal as ssig  # noqa: PLC0415 (lazy: ~1.9 CPU-s; CNN scoring runs no KBF)

        if not hasattr(self, "_plan"):
            self._prepare_real_modes()
        w = self._W @ u.T                             # (n_real, N), rows contiguous
        xi0 = self._Vi @ x0
        s = np.empty_like(w)
        for lr, li, r, ri, i in self._plan:
            kick = (lr + 1j * li) * xi0[i]            # xi[-1] = xi0  <=>  w[0] += lam xi0
            if ri < 0:
                w[r, 0] += kick.real
                s[r] = ssig.lfilter([1.0], [1.0, -lr], w[r])
                continue
            w[r, 0] += kick.real
            w[ri, 0] += kick.imag
            den = [1.0, -2.0 * lr, lr * lr + li * li]
            pq = ssig.lfilter([1.0], den, w[r:ri + 1], axis=1)
            p, q = pq[0], pq[1]
            s[r] = p
            s[ri] = q
            s[r, 1:] -= lr * p[:-1] + li * q[:-1]     # Re xi
            s[ri, 1:] -= lr * q[:-1] - li * p[:-1]    # Im xi
        return (self._Vout[rows] @ s).T

    def _run_loop(self, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
        Bu = u @ self.B.T
        out = np.empty((u.shape[0], self.T.shape[0]))
        x = x0
        TT = self.T.T
        for k in range(u.shape[0]):
            x = x @ TT + Bu[k]
            out[k] = x
        return out


@dataclass
class SteadyStateFilter:
    """Fast steady-state Kalman filter ``x[k] = Phi x[k-1] + Kd z[k]``, ``Phi = (I - Kd C) Ad``.

    The closed loop is a linear time-invariant filter of the measurements, run as a
    :class:`LinearRecursion` (modal form through ``scipy.signal.lfilter``, or a plain
    loop when the eigenvector matrix is ill-conditioned).

    Parameters
    ----------
    Ad : numpy.ndarray, shape (n, n)
        Transition matrix.
    C : numpy.ndarray, shape (p, n)
        Measurement matrix.
    Kd : numpy.ndarray, shape (n, p)
        Update gain (:func:`discrete_steady_state_gain`).
    state_scale : numpy.ndarray, shape (n,), optional
        Typical size of each state (e.g. ``sqrt(diag P)``) for conditioning the modal form.
    max_modal_condition : float
        Largest accepted condition number of the (scaled) eigenvector matrix.
    """

    Ad: np.ndarray
    C: np.ndarray
    Kd: np.ndarray
    state_scale: np.ndarray | None = None
    max_modal_condition: float = 1e6

    def __post_init__(self) -> None:
        n = self.Ad.shape[0]
        self.Phi = (np.eye(n) - self.Kd @ self.C) @ self.Ad
        self._rec = LinearRecursion(self.Phi, self.Kd, self.state_scale, self.max_modal_condition,
                                    what="closed-loop filter")
        self.modal_condition = self._rec.modal_condition
        self.modal = self._rec.modal

    def run(self, z, x0=None, outputs=None) -> np.ndarray:
        """Filter a record.

        Parameters
        ----------
        z : array_like, shape (N, p)
            Measurements, one row per sample [unit].
        x0 : array_like, shape (n,), optional
            Estimate before the first sample (default zeros); pass the last row
            of the previous chunk to filter a long record in pieces.
        outputs : sequence of int, optional
            State indices to return (default all); fewer outputs are cheaper.

        Returns
        -------
        numpy.ndarray, shape (N, len(outputs))
            A posteriori state estimates.
        """
        z = np.asarray(z, dtype=float)
        if z.ndim != 2 or z.shape[1] != self.C.shape[0]:
            raise ValueError(f"z must have shape (N, {self.C.shape[0]}), got {z.shape}")
        return self._rec.run(z, x0, outputs)

    def _run_loop(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return self._rec._run_loop(z, x0)


@dataclass
class SteadyStateSmoother:
    """Fixed-interval Rauch-Tung-Striebel smoother with the steady-state gains.

    The forward pass is :class:`SteadyStateFilter`; the backward pass is
    :math:`\\hat x_{k|N} = \\hat x_{k|k} + G (\\hat x_{k+1|N} - A_d \\hat x_{k|k})`
    with the constant smoother gain :math:`G = P^+ A_d^T (P^-)^{-1}`, run as a
    :class:`LinearRecursion` backwards in time (same modal form as the filter).
    :math:`G` is similar to :math:`(A_d (I - K_d C))^T` (by :math:`P^-`, as
    :math:`P^+ = (I - K_d C) P^-` is symmetric), so it has the eigenvalues of the filter's
    closed loop :math:`(I - K_d C) A_d` and the backward pass is as stable as the filter.

    Parameters
    ----------
    Ad : numpy.ndarray, shape (n, n)
        Transition matrix.
    C : numpy.ndarray, shape (p, n)
        Measurement matrix.
    Kd : numpy.ndarray, shape (n, p)
        Steady update gain (:func:`discrete_steady_state_gain`).
    P_prior : numpy.ndarray, shape (n, n)
        Steady a priori covariance :math:`P^-` (the DARE solution, same call) [state unit^2].
    max_modal_condition : float
        As :class:`LinearRecursion`.

    Notes
    -----
    Exact (equal to the time-varying RTS smoother) when the forward filter's
    covariance is already at its steady value, i.e. after the filter's start
    transient; the smoother gain does not depend on the distance to the end of the
    record, only the smoothed covariance does (it rises to :math:`P^+` at the end).
    :math:`G` is formed in the coordinates scaled by :math:`\\sqrt{\\mathrm{diag} P^-}`
    (the paper's P spans some thirty decades).

    References
    ----------
    Rauch, H. E., Tung, F., Striebel, C. T. (1965), Maximum likelihood estimates of
    linear dynamic systems, AIAA Journal 3(8), 1445-1450. Saerkkae, S. (2013),
    Bayesian Filtering and Smoothing, Cambridge University Press, Theorem 8.2.
    """

    Ad: np.ndarray
    C: np.ndarray
    Kd: np.ndarray
    P_prior: np.ndarray
    max_modal_condition: float = 1e6

    def __post_init__(self) -> None:
        n = self.Ad.shape[0]
        D = _covariance_scale(self.P_prior)
        self.state_scale = D
        Pm_s = self.P_prior / np.outer(D, D)
        Pm_s = 0.5 * (Pm_s + Pm_s.T)
        Ks = self.Kd / D[:, None]                        # x = D x_s: K_s = D^-1 K (z unscaled)
        Pp_s = Pm_s - Ks @ self.C @ (D[:, None] * Pm_s)  # P+ = (I - K C) P-, scaled
        Pp_s = 0.5 * (Pp_s + Pp_s.T)
        Ad_s = self.Ad * D[None, :] / D[:, None]
        G_s = np.linalg.solve(Pm_s, Ad_s @ Pp_s).T       # G = P+ Ad' (P-)^-1
        self._Pm_s, self._Pp_s, self._G_s = Pm_s, Pp_s, G_s
        self.G = G_s * D[:, None] / D[None, :]
        self.P_posterior = Pp_s * np.outer(D, D)
        self.filter = SteadyStateFilter(self.Ad, self.C, self.Kd, state_scale=D,
                                        max_modal_condition=self.max_modal_condition)
        self._back = LinearRecursion(self.G, np.eye(n) - self.G @ self.Ad, D, self.max_modal_condition,
                                     what="smoother backward pass")
        self.modal = self.filter.modal and self._back.modal

    def run(self, z, outputs=None) -> np.ndarray:
        """Smooth a whole record (fixed interval: every estimate uses all of ``z``).

        Parameters
        ----------
        z : array_like, shape (N, p)
            Measurements, one row per sample [unit].
        outputs : sequence of int, optional
            State indices to return (default all).

        Returns
        -------
        numpy.ndarray, shape (N, len(outputs))
            Smoothed estimates :math:`\\hat x_{k|N}` (filter started at zero).
        """
        xf = self.filter.run(z)
        if xf.shape[0] == 0:
            return xf if outputs is None else xf[:, np.asarray(outputs, dtype=int)]
        # backwards: s[k] = G s[k+1] + (I - G Ad) xf[k], with s[N] = Ad xf[N-1] so that s[N-1] = xf[N-1]
        back = self._back.run(np.ascontiguousarray(xf[::-1]), x0=self.Ad @ xf[-1], outputs=outputs)
        return back[::-1]

    def covariance(self) -> np.ndarray:
        """Steady smoothed error covariance, far from both ends of the record [state unit^2].

        Solves :math:`P_s = G P_s G^T + P^+ - G P^- G^T` (the RTS covariance recursion at
        its fixed point) by ``scipy.linalg.solve_discrete_lyapunov``, in scaled coordinates.
        """
        G, Pm, Pp = self._G_s, self._Pm_s, self._Pp_s
        Ps = sla.solve_discrete_lyapunov(G, Pp - G @ Pm @ G.T)
        Ps = 0.5 * (Ps + Ps.T)
        D = self.state_scale
        return Ps * np.outer(D, D)


def rts_smoother(Ad, C, Qd, Rd, z, x0=None, P0=None):
    """Time-varying Rauch-Tung-Striebel smoother (covariance-propagating; for checks).

    Parameters
    ----------
    Ad, C, Qd, Rd : array_like
        Discrete model (see :func:`discrete_steady_state_gain`).
    z : array_like, shape (N, p)
        Measurements [unit].
    x0 : array_like, shape (n,), optional
        Estimate before the first sample (default zeros).
    P0 : array_like, shape (n, n), optional
        Its covariance (default: the steady a posteriori covariance, so that the
        filter is stationary from the first sample).

    Returns
    -------
    xs : numpy.ndarray, shape (N, n)
        Smoothed estimates :math:`\\hat x_{k|N}`.
    Ps : numpy.ndarray, shape (N, n, n)
        Their covariances.

    Notes
    -----
    Forward: :func:`time_varying_filter`'s predict/update (Joseph form). Backward
    (Rauch, Tung & Striebel 1965; Saerkkae 2013, Theorem 8.2):
    :math:`G_k = P_{k|k} A_d^T P_{k+1|k}^{-1}`,
    :math:`\\hat x_{k|N} = \\hat x_{k|k} + G_k (\\hat x_{k+1|N} - \\hat x_{k+1|k})`,
    :math:`P_{k|N} = P_{k|k} + G_k (P_{k+1|N} - P_{k+1|k}) G_k^T`. A Python loop:
    use it on well-scaled models (e.g. :func:`scale_model`) and short records.
    """
    Ad, C, Qd, Rd = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (Ad, C, Qd, Rd))
    z = np.asarray(z, dtype=float)
    N, n = z.shape[0], Ad.shape[0]
    if P0 is None:
        Kd, Pm = discrete_steady_state_gain(Ad, C, Qd, Rd, return_covariance=True)
        P0 = Pm - Kd @ C @ Pm
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    P = np.array(P0, dtype=float)
    xf, Pf = np.empty((N, n)), np.empty((N, n, n))
    xp, Pp = np.empty((N, n)), np.empty((N, n, n))
    I = np.eye(n)
    for k in range(N):
        xp[k], Pp[k], x, P, _ = _predict_update(Ad, C, Qd, Rd, I, x, P, z[k])
        xf[k], Pf[k] = x, P
    xs, Ps = xf.copy(), Pf.copy()
    for k in range(N - 2, -1, -1):
        G = np.linalg.solve(Pp[k + 1], Ad @ Pf[k]).T        # P_{k|k} Ad' P_{k+1|k}^-1 (symmetric P)
        xs[k] = xf[k] + G @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + G @ (Ps[k + 1] - Pp[k + 1]) @ G.T
    return xs, Ps


def estimate_creep_forces(model: EstimatorModel, z, dt_s: float, *, x0=None,
                          smooth: bool = False) -> dict[str, np.ndarray]:
    """Steady-state KBF over a record: estimated F and M of wheelsets 1 (FF) and 2 (FR).

    Parameters
    ----------
    model : features.kbf_model.EstimatorModel
        Continuous-time model with its measurement names.
    z : array_like, shape (N, p)
        Measurements, columns in ``model.measurement_names`` order [SI].
    dt_s : float
        Sample interval [s] (0.01 at 100 Hz).
    x0 : array_like, shape (18,), optional
        Initial estimate of the filter (default zeros; not with ``smooth``).
    smooth : bool
        False: the causal filter (the paper's real-time estimator). True: the
        fixed-interval RTS smoother over the whole record (:class:`SteadyStateSmoother`).

    Returns
    -------
    dict of str to numpy.ndarray
        ``ws1_F_N``, ``ws2_F_N`` (creep + gravitational lateral force [N]),
        ``ws1_M_Nm``, ``ws2_M_Nm`` (yaw moment [N m]), and ``states`` (N, 18).

    Notes
    -----
    Model sampled exactly (:func:`discretize`, ``R_d = R / dt``), steady gain
    from the DARE (:func:`discrete_steady_state_gain`), then
    :class:`SteadyStateFilter` or :class:`SteadyStateSmoother`.
    """
    if smooth:
        if x0 is not None:
            raise ValueError("x0 applies to the filter only: the smoother runs over the whole record from zero")
        return forces_from_states(sampled_smoother(model, dt_s).run(z))
    x = sampled_filter(model, dt_s).run(z, x0)
    return forces_from_states(x)


def _sampled_gain(model: EstimatorModel, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Ad, Kd, P_prior)`` of the model sampled exactly at ``dt_s`` (``R_d = R / dt``)."""
    Ad, Qd = discretize(model.A, model.Q, dt_s)
    Kd, P = discrete_steady_state_gain(Ad, model.C, Qd, model.R / dt_s, return_covariance=True)
    return Ad, Kd, P


def sampled_filter(model: EstimatorModel, dt_s: float) -> SteadyStateFilter:
    """The steady-state KBF of ``model`` sampled exactly at ``dt_s``.

    Model sampled exactly (:func:`discretize`, ``R_d = R / dt``), steady gain from the
    DARE (:func:`discrete_steady_state_gain`). Build it once and run it on many
    records: the estimator model does not depend on the run.

    Parameters
    ----------
    model : features.kbf_model.EstimatorModel
        Continuous-time model.
    dt_s : float
        Sample interval [s].

    Returns
    -------
    SteadyStateFilter
    """
    Ad, Kd, P = _sampled_gain(model, dt_s)
    return SteadyStateFilter(Ad, model.C, Kd, state_scale=np.sqrt(np.abs(np.diag(P))))


def sampled_smoother(model: EstimatorModel, dt_s: float) -> SteadyStateSmoother:
    """The steady-state fixed-interval RTS smoother of ``model`` sampled exactly at ``dt_s``.

    Same sampling and DARE as :func:`sampled_filter`; build it once per model.

    Parameters
    ----------
    model : features.kbf_model.EstimatorModel
        Continuous-time model.
    dt_s : float
        Sample interval [s].

    Returns
    -------
    SteadyStateSmoother
    """
    Ad, Kd, P = _sampled_gain(model, dt_s)
    return SteadyStateSmoother(Ad, model.C, Kd, P)


def forces_from_states(x: np.ndarray) -> dict[str, np.ndarray]:
    """Named force/moment estimates from filter states (N, 18): ``ws1_F_N`` ... ``ws2_M_Nm``, ``states``."""
    return {"ws1_F_N": x[:, F_FF], "ws2_F_N": x[:, F_FR], "ws1_M_Nm": x[:, M_FF], "ws2_M_Nm": x[:, M_FR],
            "states": x}


def estimate_from_columns(model: EstimatorModel, columns, dt_s: float, *, remove_mean: bool = True,
                          x0=None, smooth: bool = False) -> dict[str, np.ndarray]:
    """:func:`estimate_creep_forces` on run-file columns picked by the model's measurement names.

    Parameters
    ----------
    model : features.kbf_model.EstimatorModel
        Model; ``model.measurement_names`` are the run-file columns read.
    columns : mapping of str to array_like
        Run columns (a ``pandas.DataFrame`` or a dict of arrays), each shape (N,) [SI].
    dt_s : float
        Sample interval [s].
    remove_mean : bool
        Subtract each channel's mean first: removes the constant per-run sensor
        biases (gyro bias ~1 deg/s against ~9 mrad/s of true wheelset yaw rate);
        on straight track every channel has zero mean.
    x0 : array_like, shape (18,), optional
        Initial estimate (filter only).
    smooth : bool
        The fixed-interval smoother instead of the filter (:func:`estimate_creep_forces`).

    Returns
    -------
    dict of str to numpy.ndarray
        As :func:`estimate_creep_forces`.
    """
    missing = [n for n in model.measurement_names if n not in columns]
    if missing:
        raise ValueError(f"KBF measurement column(s) missing from the run: {', '.join(missing)}")
    z = np.column_stack([np.asarray(columns[n], dtype=float) for n in model.measurement_names])
    bad = ~np.all(np.isfinite(z), axis=0)
    if bad.any():
        names = [n for n, b in zip(model.measurement_names, bad) if b]
        raise ValueError(f"KBF measurement column(s) with non-finite samples: {', '.join(names)}")
    if remove_mean:
        z = z - z.mean(axis=0)
    return estimate_creep_forces(model, z, dt_s, x0=x0, smooth=smooth)
