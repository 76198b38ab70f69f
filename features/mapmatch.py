"""Map-matching of GNSS fixes to (line, chainage) with an uncertainty: pure numerics.

A *line* is a polyline of (lat, lon) vertices with a chainage at its first vertex; a
run's fixes (1 Hz, a few metres of noise) are projected onto the nearest line
(equirectangular projection about a reference point: over a few tens of km its
distortion is far below GNSS noise). The line of each fix is the most likely sequence
(Viterbi) under Gaussian offsets of ``noise_m`` and a cost ``switch_nats`` per change of
line, a change allowed only where the fix projects onto both lines at chainages that
agree within ``max_jump_m`` (at a junction): so noise near a junction does not flicker, and a run
that takes the branch is on the branch from the junction on. The raw projected
chainage is then smoothed by a local linear fit in time (a train moves smoothly at
1 Hz), whose standard error is the chainage uncertainty.

The section table lookup and all I/O are in :mod:`pipeline.positions`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: mean Earth radius [m] (IUGG, Moritz 2000, "Geodetic Reference System 1980")
EARTH_RADIUS_M = 6_371_008.8


def local_xy_m(lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """East / north offsets [m] of points from (lat0, lon0) (equirectangular projection)."""
    lat, lon = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float))
    x = EARTH_RADIUS_M * (lon - np.radians(lon0_deg)) * np.cos(np.radians(lat0_deg))
    y = EARTH_RADIUS_M * (lat - np.radians(lat0_deg))
    return x, y


def lat_lon_deg(x_m: np.ndarray, y_m: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`local_xy_m` [deg]."""
    lat = np.degrees(np.asarray(y_m, float) / EARTH_RADIUS_M) + lat0_deg
    lon = np.degrees(np.asarray(x_m, float) / (EARTH_RADIUS_M * np.cos(np.radians(lat0_deg)))) + lon0_deg
    return lat, lon


@dataclass(frozen=True)
class Line:
    """A line's polyline in the local frame: vertices ``x_m``, ``y_m`` [m] and their chainage [m]."""

    name: str
    x_m: np.ndarray
    y_m: np.ndarray
    chainage_m: np.ndarray

    @classmethod
    def from_xy(cls, name: str, x_m, y_m, chainage_start_m: float = 0.0) -> "Line":
        """A line whose chainage runs along the polyline from ``chainage_start_m`` at its first vertex."""
        x, y = np.asarray(x_m, float), np.asarray(y_m, float)
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2:
            raise ValueError(f"line {name}: need at least two (x, y) vertices")
        seg = np.hypot(np.diff(x), np.diff(y))
        if not (seg > 0).all():
            raise ValueError(f"line {name}: repeated vertex")
        return cls(name, x, y, chainage_start_m + np.concatenate([[0.0], np.cumsum(seg)]))


def project(x_m: np.ndarray, y_m: np.ndarray, line: Line) -> tuple[np.ndarray, np.ndarray]:
    """Chainage [m] of the nearest point of ``line`` to each point, and the distance to it [m]."""
    px, py = np.asarray(x_m, float)[:, None], np.asarray(y_m, float)[:, None]
    ax, ay = line.x_m[None, :-1], line.y_m[None, :-1]
    dx, dy = np.diff(line.x_m)[None, :], np.diff(line.y_m)[None, :]
    seg2 = dx * dx + dy * dy
    u = np.clip(((px - ax) * dx + (py - ay) * dy) / seg2, 0.0, 1.0)
    d = np.hypot(ax + u * dx - px, ay + u * dy - py)
    k = d.argmin(axis=1)
    rows = np.arange(len(k))
    seg_len = np.sqrt(seg2[0, k])
    return line.chainage_m[k] + u[rows, k] * seg_len, d[rows, k]


@dataclass(frozen=True)
class Match:
    """Per fix: ``line`` (index into the lines, -1: off every line), ``chainage_m`` (smoothed),
    ``sigma_m`` (its standard error), ``offset_m`` (distance of the fix from the line)."""

    line: np.ndarray
    chainage_m: np.ndarray
    sigma_m: np.ndarray
    offset_m: np.ndarray


def _viterbi(chain: np.ndarray, off: np.ndarray, max_offset_m: float, noise_m: float, switch_nats: float,
             max_jump_m: float) -> np.ndarray:
    """Most likely line per fix (-1: off every line); ``chain``, ``off``: (fixes, lines) [m]."""
    n, n_lines = off.shape
    emit = np.concatenate([np.where(off <= max_offset_m, -0.5 * (off / noise_m) ** 2, -np.inf),
                           np.full((n, 1), -0.5 * (max_offset_m / noise_m) ** 2 - 1.0)], axis=1)
    score = emit[0].copy()
    back = np.zeros((n, n_lines + 1), dtype=np.int64)
    for i in range(1, n):
        jump = np.abs(chain[i][:, None] - chain[i][None, :]) <= max_jump_m  # lines a and b meet at fix i
        trans = np.full((n_lines + 1, n_lines + 1), -switch_nats)
        trans[:n_lines, :n_lines] = np.where(jump, -switch_nats, -np.inf)
        np.fill_diagonal(trans, 0.0)
        cand = score[:, None] + trans
        back[i] = cand.argmax(axis=0)
        score = cand.max(axis=0) + emit[i]
    path = np.empty(n, dtype=np.int64)
    path[-1] = int(score.argmax())
    for i in range(n - 1, 0, -1):
        path[i - 1] = back[i, path[i]]
    return np.where(path == n_lines, -1, path)


def match_fixes(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, lines: list[Line], max_offset_m: float = 30.0,
                noise_m: float = 5.0, switch_nats: float = 20.0, max_jump_m: float = 50.0, smooth_s: float = 5.0,
                noise_floor_m: float = 1.0) -> Match:
    """Match GNSS fixes (local frame, :func:`local_xy_m`) to ``lines``.

    Parameters
    ----------
    t_s : array
        Fix times [s], increasing.
    x_m, y_m : array
        Fix positions [m].
    lines : list of Line
    max_offset_m : float
        A fix farther than this from every line is unmatched (line -1) [m].
    noise_m : float
        Standard deviation of a fix's distance from its line, for the line choice [m].
    switch_nats : float
        Cost of a change of line (negative log-probability) [-].
    max_jump_m : float
        A change of line is allowed only where the two chainages differ by at most this [m].
    smooth_s : float
        Half-width of the local linear fit of chainage in time [s].
    noise_floor_m : float
        Lower bound of the residual standard deviation used for ``sigma_m`` [m].
    """
    t = np.asarray(t_s, float)
    n = len(t)
    if not lines:
        raise ValueError("no lines to match to")
    proj = [project(x_m, y_m, ln) for ln in lines]
    chain = np.column_stack([c for c, _ in proj])
    off = np.column_stack([d for _, d in proj])
    line = _viterbi(chain, off, max_offset_m, noise_m, switch_nats, max_jump_m)
    raw = np.where(line >= 0, chain[np.arange(n), np.maximum(line, 0)], np.nan)
    offset = np.where(line >= 0, off[np.arange(n), np.maximum(line, 0)], np.nan)
    smooth, sigma = np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        if line[i] < 0:
            continue
        m = (np.abs(t - t[i]) <= smooth_s) & (line == line[i])
        tt, cc = t[m] - t[i], raw[m]
        if len(tt) < 3:
            smooth[i], sigma[i] = raw[i], np.inf
            continue
        A = np.column_stack([np.ones_like(tt), tt])
        coef, *_ = np.linalg.lstsq(A, cc, rcond=None)
        resid = cc - A @ coef
        s = max(float(np.sqrt(resid @ resid / (len(tt) - 2))), noise_floor_m)
        sxx = float(((tt - tt.mean()) ** 2).sum())
        smooth[i] = coef[0]
        sigma[i] = s * np.sqrt(1.0 / len(tt) + tt.mean() ** 2 / sxx)
    return Match(line=line, chainage_m=smooth, sigma_m=sigma, offset_m=offset)
