"""Fixed-step integration of a batch of runs (classic 4th-order Runge-Kutta)."""

from __future__ import annotations

from typing import Callable

import numpy as np


def rk4_step(f: Callable, X: np.ndarray, h_s: float, u0, u_half, u1, k1: np.ndarray | None = None):
    """One classic Runge-Kutta step of ``X' = f(X, u)`` over a batch.

    Parameters
    ----------
    f : callable
        ``f(X, u) -> dX``, ``X`` of shape (n_states, n_runs).
    X : ndarray, shape (n_states, n_runs)
        State at the step start.
    h_s : float
        Step [s].
    u0, u_half, u1 : object
        Inputs (track alignment, creep parameters) at t, t + h/2, t + h.
    k1 : ndarray, optional
        ``f(X, u0)`` if already evaluated (e.g. for recording outputs).

    Returns
    -------
    ndarray
        State at t + h.

    Notes
    -----
    ``X_{n+1} = X_n + h/6 (k1 + 2 k2 + 2 k3 + k4)`` with
    ``k1 = f(X_n)``, ``k2 = f(X_n + h/2 k1)``, ``k3 = f(X_n + h/2 k2)``,
    ``k4 = f(X_n + h k3)``; local error O(h^5), stable for real eigenvalues down
    to about -2.78/h.

    References
    ----------
    Hairer, Norsett, Wanner, Solving Ordinary Differential Equations I (1993), sec. II.1.
    """
    hh = 0.5 * h_s
    if k1 is None:
        k1 = f(X, u0)
    k2 = f(X + hh * k1, u_half)
    acc = k1 + 2.0 * k2
    k3 = f(X + hh * k2, u_half)
    acc += 2.0 * k3
    k4 = f(X + h_s * k3, u1)
    acc += k4
    return X + (h_s / 6.0) * acc


def rk4_integrate(f: Callable, x0: np.ndarray, h_s: float, n_steps: int, inputs: Callable) -> np.ndarray:
    """Integrate ``n_steps`` RK4 steps; ``inputs(t_s)`` gives ``u`` at time t [s].

    Returns the states at every step, shape (n_steps + 1, *x0.shape). For tests
    and small problems; the simulator drives :func:`rk4_step` itself.
    """
    X = np.array(x0, dtype=float)
    out = np.empty((n_steps + 1,) + X.shape)
    out[0] = X
    for n in range(n_steps):
        t = n * h_s
        X = rk4_step(f, X, h_s, inputs(t), inputs(t + 0.5 * h_s), inputs(t + h_s))
        out[n + 1] = X
    return out
