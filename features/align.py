"""Synchronising a current run with its reference (training) run over the same track.

1. :func:`align_by_distance` resamples the reference at the current run's
   distances along the track (both runs carry ``distance_m``);
2. :func:`estimate_lag` / :func:`windowed_lags` refine the residual lag by
   normalised cross-correlation within a maximum;
3. :func:`windowed_aligned` compares each window at its best lag
   (Sprague & Geers, paper sec. IV-B and Fig. 7).

Lag convention: ``lag = L > 0`` means the current run is late, ``c[n] ~ m[n - L]``.
"""

from __future__ import annotations

import numpy as np

from features.sprague_geers import _as_pair, n_windows, sg_from_moments


def align_by_distance(ref_distance_m, ref_values, cur_distance_m) -> np.ndarray:
    """Reference channels resampled at the current run's track positions (linear interpolation).

    Parameters
    ----------
    ref_distance_m : array_like, shape (n,)
        Distance along the section of each reference sample, strictly increasing [m].
    ref_values : array_like, shape (n,) or (n, ch)
        Reference channel(s) [unit].
    cur_distance_m : array_like, shape (k,)
        Distance of each current-run sample [m].

    Returns
    -------
    numpy.ndarray, shape (k,) or (k, ch)
        Reference at the current positions; NaN outside the reference's range [unit].

    Examples
    --------
    >>> align_by_distance([0.0, 1.0, 2.0], [0.0, 10.0, 20.0], [0.5, 2.5])
    array([ 5., nan])
    """
    d = np.asarray(ref_distance_m, dtype=float)
    v = np.asarray(ref_values, dtype=float)
    q = np.asarray(cur_distance_m, dtype=float)
    if d.ndim != 1 or v.shape[0] != d.size:
        raise ValueError(f"ref_values must have {d.size} rows (one per ref_distance_m sample), got shape {v.shape}")
    if d.size < 2 or not np.all(np.diff(d) > 0):
        raise ValueError("ref_distance_m must be strictly increasing with at least 2 samples "
                         "(a standstill or reversal in the reference run cannot be aligned by distance)")
    cols = v.reshape(d.size, -1)
    out = np.empty((q.size, cols.shape[1]))
    for j in range(cols.shape[1]):
        out[:, j] = np.interp(q, d, cols[:, j], left=np.nan, right=np.nan)
    return out.reshape((q.size,) + v.shape[1:])


def _parabolic(r: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Sub-sample offset of the peak of r (rows) at integer index k by a parabola through 3 points."""
    rows = np.arange(r.shape[0])
    km = np.clip(k - 1, 0, r.shape[1] - 1)
    kp = np.clip(k + 1, 0, r.shape[1] - 1)
    y0, y1, y2 = r[rows, km], r[rows, k], r[rows, kp]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where((den < 0) & (k > 0) & (k < r.shape[1] - 1), 0.5 * (y0 - y2) / den, 0.0)
    return np.clip(off, -0.5, 0.5)


def _xcorr_rows(cw: np.ndarray, me: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised cross-correlation rho[row, j] of windows cw (W) against extended m rows me (W + 2K), j = K - lag."""
    W = cw.shape[1]
    nfft = 1 << int(np.ceil(np.log2(W + 2 * max_lag)))
    cw = cw - cw.mean(axis=1, keepdims=True)
    me = me - me.mean(axis=1, keepdims=True)
    r = np.fft.irfft(np.conj(np.fft.rfft(cw, nfft, axis=1)) * np.fft.rfft(me, nfft, axis=1), nfft, axis=1)
    r = r[:, : 2 * max_lag + 1]
    cs = np.concatenate([np.zeros((me.shape[0], 1)), np.cumsum(me * me, axis=1)], axis=1)
    em = cs[:, W: W + 2 * max_lag + 1] - cs[:, : 2 * max_lag + 1]
    ec = np.sum(cw * cw, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return r / np.sqrt(ec * np.maximum(em, 0.0))


def estimate_lag(m, c, max_lag_samples: int, *, subsample: bool = False) -> float:
    """Lag of ``c`` behind ``m`` maximising their cross-correlation (FFT), within +-max_lag.

    Parameters
    ----------
    m, c : array_like, shape (n,)
        Reference and current records, sample-aligned to within max_lag [unit].
    max_lag_samples : int
        Largest lag searched [samples].
    subsample : bool
        Refine by a parabola through the peak and its neighbours.

    Returns
    -------
    float
        Lag L [samples]: ``c[n] ~ m[n - L]`` (an integer unless ``subsample``).

    Notes
    -----
    :math:`L = \\arg\\max_{|L| \\le K} \\sum_n \\tilde c_n \\tilde m_{n-L}` over the
    samples where both exist, the tilde meaning mean removed, via an FFT of
    length >= 2n.
    """
    m, c = _as_pair(m, c)
    K = int(max_lag_samples)
    if K < 0 or K >= m.size:
        raise ValueError(f"max_lag_samples must be in [0, {m.size - 1}], got {max_lag_samples!r}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
        raise ValueError("estimate_lag: m and c must be finite")
    mm, cc = m - m.mean(), c - c.mean()
    nfft = 1 << int(np.ceil(np.log2(2 * m.size)))
    r = np.fft.irfft(np.fft.rfft(cc, nfft) * np.conj(np.fft.rfft(mm, nfft)), nfft)
    lags = np.arange(-K, K + 1)
    vals = r[lags % nfft][None, :]
    k = np.array([int(np.argmax(vals[0]))])
    lag = float(lags[k[0]])
    if subsample:
        lag += float(_parabolic(vals, k)[0])
    return lag


def _windows_extended(m: np.ndarray, c: np.ndarray, starts: np.ndarray, window: int, K: int):
    mp = np.concatenate([np.full(K, np.nan), m, np.full(K + window, np.nan)])
    idx_c = starts[:, None] + np.arange(window)[None, :]
    idx_m = starts[:, None] + np.arange(window + 2 * K)[None, :]
    return c[idx_c], mp[idx_m]


def windowed_lags(m, c, window: int, step: int, max_lag: int, *, batch_windows: int = 2048,
                  subsample: bool = False) -> np.ndarray:
    """Best lag of each window of ``c`` against ``m`` (normalised cross-correlation).

    Parameters
    ----------
    m, c : array_like, shape (n,)
        Reference (already aligned by distance) and current run [unit].
    window, step : int
        Window length and stride [samples]; window i is ``c[i*step : i*step + window]``.
    max_lag : int
        Largest lag searched either way [samples]; the reference is read over
        ``[start - max_lag, start + window + max_lag)`` (missing ends count as zero).
    batch_windows : int
        Windows processed at once (memory ~ batch x 4 x (window + 2 max_lag) x 16 bytes).
    subsample : bool
        Parabolic sub-sample refinement.

    Returns
    -------
    numpy.ndarray, shape (n_windows,)
        Lag per window [samples], ``c[n] ~ m[n - lag]``; NaN where a window is flat or non-finite.
    """
    m, c = _as_pair(m, c)
    K = int(max_lag)
    if K < 0:
        raise ValueError(f"max_lag must be non-negative, got {max_lag!r}")
    nw = n_windows(m.size, window, step)
    out = np.full(nw, np.nan)
    starts_all = np.arange(nw, dtype=np.int64) * step
    for a in range(0, nw, batch_windows):
        starts = starts_all[a:a + batch_windows]
        cw, me = _windows_extended(m, c, starts, window, K)
        bad = ~np.all(np.isfinite(cw), axis=1)
        me = np.where(np.isfinite(me), me, 0.0)
        rho = _xcorr_rows(np.where(np.isfinite(cw), cw, 0.0), me, K)
        rho = np.where(np.isfinite(rho), rho, -np.inf)
        k = np.argmax(rho, axis=1)
        lag = (K - k).astype(float)
        if subsample:
            lag -= _parabolic(np.where(np.isfinite(rho), rho, np.nan), k)
        lag[bad | ~np.isfinite(rho[np.arange(k.size), k])] = np.nan
        out[a:a + batch_windows] = lag
    return out


def windowed_aligned(m, c, window: int, step: int, max_lag: int, *, batch_windows: int = 2048, lags=None):
    """Sprague & Geers per window with the reference shifted to each window's best lag.

    Parameters
    ----------
    m, c : array_like, shape (n,)
        Reference (distance-aligned) and current run [unit].
    window, step : int
        Window length and stride [samples].
    max_lag : int
        Largest lag searched either way [samples] (e.g. 1.5 s at 100 Hz = 150).
    batch_windows : int
        Windows processed at once.
    lags : array_like, shape (n_windows,), optional
        Lags to use instead of estimating them from ``m`` and ``c`` (e.g. one lag per
        window found on a broadband channel and shared by every channel of the run:
        the residual misalignment is a property of the run, not of the channel) [samples].

    Returns
    -------
    result : SGResult
        Magnitude, phase, combined per window [-] of ``c[s:s+W]`` against ``m[s-L:s-L+W]``.
    lags : numpy.ndarray
        The lag L used per window [samples] (NaN -> NaN result).

    Notes
    -----
    Integer lags from :func:`windowed_lags`, then eqs. 5-10 on the shifted
    pairs (direct per-window sums: the cost is O(N window / step)). A shifted
    reference window reaching past the record's ends is NaN.
    """
    m, c = _as_pair(m, c)
    if lags is None:
        lags = windowed_lags(m, c, window, step, max_lag, batch_windows=batch_windows)
    else:
        lags = np.asarray(lags, dtype=float)
        if lags.shape != (n_windows(m.size, window, step),):
            raise ValueError(f"lags must hold one value per window ({n_windows(m.size, window, step)}), "
                             f"got shape {lags.shape}")
        lags = np.round(lags)
    nw = lags.size
    v = np.full((3, nw), np.nan)
    starts_all = np.arange(nw, dtype=np.int64) * step
    for a in range(0, nw, batch_windows):
        st = starts_all[a:a + batch_windows]
        L = lags[a:a + batch_windows]
        ok = np.isfinite(L)
        s0 = st[ok] - L[ok].astype(np.int64)
        inside = (s0 >= 0) & (s0 + window <= m.size)
        sel = np.flatnonzero(ok)[inside]
        s0 = s0[inside]
        cw = c[st[sel][:, None] + np.arange(window)[None, :]]
        mw = m[s0[:, None] + np.arange(window)[None, :]]
        v[0, a + sel] = np.einsum("ij,ij->i", mw, mw) / window
        v[1, a + sel] = np.einsum("ij,ij->i", cw, cw) / window
        v[2, a + sel] = np.einsum("ij,ij->i", mw, cw) / window
    return sg_from_moments(v[0], v[1], v[2]), lags
