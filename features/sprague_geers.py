"""Sprague & Geers magnitude, phase and combined error (paper eqs. 5-10).

One window (:func:`sprague_geers`) or moving windows over a record
(:func:`windowed`) in O(N). Convention (docs/design.md 4): ``m`` is the reference
(training) history, ``c`` the current run; ``M < 0`` means the current run is
weaker than the reference.

Window convention shared by the whole ``features`` package: window ``i``
covers samples ``[i*step, i*step + window)``; there are
``(n - window) // step + 1`` windows (see :func:`n_windows`).

Edge cases (documented behaviour):

* a window where the reference has zero energy (``v_mm == 0``) gives NaN for
  all three numbers; a window where only the current run has zero energy
  gives ``M = -1`` and NaN phase and combined (the phase is undefined);
* a non-finite sample (NaN or inf) in either input makes every window that
  contains it NaN, and no other window;
* inputs of different length are a ``ValueError``.
"""

from __future__ import annotations

from math import gcd
from typing import NamedTuple

import numpy as np


class SGResult(NamedTuple):
    """Sprague & Geers errors: scalars for one window or arrays per window [-]."""

    magnitude: float | np.ndarray
    phase: float | np.ndarray
    combined: float | np.ndarray


def n_windows(n_samples: int, window: int, step: int) -> int:
    """Number of whole windows ``[i*step, i*step + window)`` in ``n_samples`` samples."""
    _check_window(window, step)
    return 0 if n_samples < window else (n_samples - window) // step + 1


def _check_window(window: int, step: int) -> None:
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a positive whole number of samples, got {window!r}")
    if int(step) != step or step < 1:
        raise ValueError(f"step must be a positive whole number of samples, got {step!r}")


def _as_pair(m, c) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(m, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    if m.ndim != 1 or c.ndim != 1:
        raise ValueError(f"m and c must be 1-D arrays, got shapes {m.shape} and {c.shape}")
    if m.shape != c.shape:
        raise ValueError(f"m (reference) and c (current) differ in length: {m.size} vs {c.size} samples")
    return m, c


def sg_from_moments(v_mm, v_cc, v_mc) -> SGResult:
    """S&G errors from the three mean products (eqs. 8-10), with the NaN rules of this module.

    Parameters
    ----------
    v_mm, v_cc, v_mc : float or numpy.ndarray
        Mean of m^2, c^2 and m c over each window [unit^2].

    Returns
    -------
    SGResult
        Magnitude, phase and combined error [-].
    """
    v_mm = np.asarray(v_mm, dtype=np.float64)
    v_cc = np.asarray(v_cc, dtype=np.float64)
    v_mc = np.asarray(v_mc, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok_m = v_mm > 0
        magnitude = np.where(ok_m, np.sqrt(np.where(ok_m, v_cc / np.where(ok_m, v_mm, 1.0), np.nan)) - 1.0, np.nan)
        denom = np.sqrt(v_mm * v_cc)
        ok = ok_m & (v_cc > 0)
        rho = np.where(ok, v_mc / np.where(ok, denom, 1.0), np.nan)
        # rounding can push |rho| a few ulp past 1 for (anti)parallel signals
        phase = np.arccos(np.clip(rho, -1.0, 1.0)) / np.pi
        combined = np.hypot(magnitude, phase)
    if magnitude.ndim == 0:
        return SGResult(float(magnitude), float(phase), float(combined))
    return SGResult(magnitude, phase, combined)


def sprague_geers(m, c) -> SGResult:
    """Sprague & Geers magnitude, phase and combined error of ``c`` against ``m``.

    Parameters
    ----------
    m : array_like, shape (n,)
        Reference (training / measured) history [any unit].
    c : array_like, shape (n,)
        Current (compared / estimated) history, same unit and sampling [any unit].

    Returns
    -------
    SGResult
        ``magnitude`` M, ``phase`` P and ``combined`` C [-].

    Notes
    -----
    With v as plain sample means over the window (paper eqs. 5-7),

    .. math::

        v_{mm} = \\overline{m^2},\\quad v_{cc} = \\overline{c^2},\\quad v_{mc} = \\overline{m c}

        M = \\sqrt{v_{cc}/v_{mm}} - 1 \\quad (8),\\qquad
        P = \\frac{1}{\\pi}\\cos^{-1}\\frac{v_{mc}}{\\sqrt{v_{mm} v_{cc}}} \\quad (9),\\qquad
        C = \\sqrt{M^2 + P^2} \\quad (10)

    M = P = 0 for identical signals, M = k - 1 and P = 0 for c = k m (k > 0),
    P = 1 for c = -m.

    References
    ----------
    Sprague, M. A., Geers, T. L. (2004), A spectral-element method for modelling
    cavitation in transient fluid-structure interaction, Int. J. Numer. Meth. Eng. 60.
    Ward, C. P. et al., Detection of low adhesion in the railway vehicle
    wheel/rail interface (RSSB T959), eqs. 5-10 and Table II.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 1000, endpoint=False)
    >>> m = np.sin(2 * np.pi * 5 * t)
    >>> r = sprague_geers(m, 0.5 * m)
    >>> round(r.magnitude, 6), round(r.phase, 6)
    (-0.5, 0.0)
    """
    m, c = _as_pair(m, c)
    if m.size == 0:
        raise ValueError("m and c are empty: a window needs at least one sample")
    n = m.size
    return sg_from_moments(np.dot(m, m) / n, np.dot(c, c) / n, np.dot(m, c) / n)


def sliding_sums(x, window: int, step: int) -> np.ndarray:
    """Sums of ``x`` over windows ``[i*step, i*step + window)``, accurate on long offset records.

    Parameters
    ----------
    x : array_like, shape (n,)
        Samples (finite) [unit].
    window, step : int
        Window length and stride [samples].

    Returns
    -------
    numpy.ndarray, shape (n_windows,)
        Window sums [unit].

    Notes
    -----
    Blocked running sums: with g = gcd(window, step) the record is first
    reduced to sums of g consecutive samples (numpy's pairwise summation), then
    cut into blocks of ``w = window / g`` chunk sums, each with its own
    running sum ``L[j, r]`` restarted at zero. A window starting at chunk
    ``a = j w + r`` is ``(L[j, w] - L[j, r]) + L[j + 1, r]``: every running
    sum spans at most one window, so the rounding error is that of summing one
    window (relative ~ eps * window at worst) however long the record and
    however large its DC offset, unlike one global ``cumsum`` whose error
    grows with the record length times the offset.
    """
    x = np.asarray(x, dtype=np.float64)
    return _sliding_sums_chunks(*_chunk_geometry(x.size, window, step), _chunk_sums(x, gcd(window, step)))


def _chunk_geometry(n: int, window: int, step: int) -> tuple[int, int, int]:
    _check_window(window, step)
    g = gcd(window, step)
    return n_windows(n, window, step), window // g, step // g


def _chunk_sums(x: np.ndarray, g: int, y: np.ndarray | None = None) -> np.ndarray:
    """Sums of x (or of x*y) over consecutive chunks of g samples (trailing partial chunk dropped)."""
    nc = x.size // g
    xs = x[: nc * g].reshape(nc, g)
    if y is None:
        return xs.sum(axis=1) if g > 1 else xs[:, 0].copy()
    ys = y[: nc * g].reshape(nc, g)
    return np.einsum("ij,ij->i", xs, ys) if g > 1 else xs[:, 0] * ys[:, 0]


def _sliding_sums_chunks(nw: int, w: int, s: int, chunks: np.ndarray) -> np.ndarray:
    """Window sums of ``w`` consecutive chunk sums, windows starting every ``s`` chunks."""
    if nw == 0:
        return np.zeros(0)
    starts = np.arange(nw, dtype=np.int64) * s
    if w == 1:
        return chunks[starts].copy()
    nblocks = (starts[-1] + w) // w + 1
    padded = np.zeros(nblocks * w)
    use = min(chunks.size, padded.size)
    padded[:use] = chunks[:use]
    blocks = padded.reshape(nblocks, w)
    local = np.zeros((nblocks, w + 1))
    np.cumsum(blocks, axis=1, out=local[:, 1:])
    j, r = np.divmod(starts, w)
    return (local[j, w] - local[j, r]) + local[j + 1, r]


def windowed_moments(m, c, window: int, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-window means ``v_mm, v_cc, v_mc`` (eqs. 5-7); windows with a non-finite sample are NaN.

    Parameters
    ----------
    m, c : array_like, shape (n,)
        Reference and current histories [unit].
    window, step : int
        Window length and stride [samples].

    Returns
    -------
    v_mm, v_cc, v_mc : numpy.ndarray, shape (n_windows,)
        Mean products per window [unit^2].
    """
    m, c = _as_pair(m, c)
    nw, w, s = _chunk_geometry(m.size, window, step)
    g = gcd(window, step)
    sums = [_chunk_sums(m, g, m), _chunk_sums(c, g, c), _chunk_sums(m, g, c)]
    bad = ~(np.isfinite(sums[0]) & np.isfinite(sums[1]) & np.isfinite(sums[2]))
    if bad.any():
        for a in sums:
            a[bad] = 0.0
    out = [_sliding_sums_chunks(nw, w, s, a) / window for a in sums]
    if bad.any():
        hit = _sliding_sums_chunks(nw, w, s, bad.astype(np.float64)) > 0.5
        for a in out:
            a[hit] = np.nan
    return out[0], out[1], out[2]


def windowed(m, c, window: int, step: int) -> SGResult:
    """Sprague & Geers errors of ``c`` against ``m`` in moving windows, O(N).

    Parameters
    ----------
    m : array_like, shape (n,)
        Reference (training) history, aligned sample by sample with ``c`` [unit].
    c : array_like, shape (n,)
        Current run [unit].
    window : int
        Window length [samples] (5 s at 100 Hz = 500 in the paper, sec. IV-A).
    step : int
        Stride between window starts [samples].

    Returns
    -------
    SGResult
        Arrays of shape ``(n_windows,)``: magnitude, phase, combined [-];
        window ``i`` covers samples ``[i*step, i*step + window)``.

    Notes
    -----
    Eqs. 5-10 of the paper per window (see :func:`sprague_geers`), with the
    window means from blocked running sums (:func:`sliding_sums`) so that a
    10^8-sample record with a large DC offset keeps ~1e-13 relative accuracy.
    Memory: three float64 arrays of ``n / gcd(window, step)`` values.

    References
    ----------
    Ward, C. P. et al. (RSSB T959), sec. IV-A: 5 s moving windows of the bogie
    lateral acceleration against a dry training run.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> m = rng.standard_normal(2000)
    >>> r = windowed(m, 2.0 * m, window=500, step=250)
    >>> r.magnitude.shape, bool(np.allclose(r.magnitude, 1.0))
    ((7,), True)
    """
    return sg_from_moments(*windowed_moments(m, c, window, step))
