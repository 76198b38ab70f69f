"""Speed, distance and time from one another: distance-referenced rows, GNSS positions, and the
check that a speed column and a distance column tell the same story.

Pure numerics with small stateful stream helpers (chunk after chunk gives the one-shot result).
"""

from __future__ import annotations

import numpy as np

from pipeline.adapters.base import IngestError

#: mean Earth radius (IUGG), for the haversine distance between GNSS fixes [m]
EARTH_RADIUS_M = 6_371_008.8


def haversine_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg) -> np.ndarray:
    """Great-circle distance between two positions on a sphere of radius ``EARTH_RADIUS_M`` [m].

    Notes
    -----
    ``d = 2 R asin(sqrt(sin^2(dphi / 2) + cos(phi1) cos(phi2) sin^2(dlambda / 2)))``
    (Sinnott 1984, "Virtues of the haversine", Sky and Telescope 68, 159).
    """
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dp, dl = p2 - p1, np.radians(np.asarray(lon2_deg) - np.asarray(lon1_deg))
    a = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def speed_from_positions(t_s: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """Ground speed from consecutive GNSS fixes [m/s]: central differences, one-sided at the ends.

    Parameters
    ----------
    t_s : (n,) fix times, increasing [s]
    lat_deg, lon_deg : (n,) positions [deg]
    """
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    if n < 2:
        return np.full(n, np.nan)
    step = haversine_m(lat_deg[:-1], lon_deg[:-1], lat_deg[1:], lon_deg[1:])
    v_mid = step / np.diff(t)                 # speed over each interval, at its middle
    v = np.empty(n)
    v[0], v[-1] = v_mid[0], v_mid[-1]
    w = np.diff(t)
    v[1:-1] = (v_mid[:-1] * w[:-1] + v_mid[1:] * w[1:]) / (w[:-1] + w[1:])  # distance / time over both
    return v


class DistanceClock:
    """Time of distance-referenced rows from the speed profile [s].

    ``t_i = t_{i-1} + (d_i - d_{i-1}) / (0.5 (v_{i-1} + v_i))``, with speeds floored at
    ``min_speed_m_s`` so that a standstill does not stretch time without bound.
    """

    def __init__(self, min_speed_m_s: float = 0.5):
        self.min_speed = min_speed_m_s
        self.t = 0.0
        self.d: float | None = None
        self.v: float | None = None

    def __call__(self, distance_m: np.ndarray, speed_m_s: np.ndarray) -> np.ndarray:
        d = np.asarray(distance_m, dtype=float)
        v = np.maximum(np.abs(np.asarray(speed_m_s, dtype=float)), self.min_speed)
        if not len(d):
            return np.zeros(0)
        d_prev = np.concatenate([[d[0] if self.d is None else self.d], d[:-1]])
        v_prev = np.concatenate([[v[0] if self.v is None else self.v], v[:-1]])
        dt = np.abs(d - d_prev) / (0.5 * (v + v_prev))
        t = self.t + np.cumsum(dt)
        self.t, self.d, self.v = float(t[-1]), float(d[-1]), float(v[-1])
        return t


class SpeedDistanceCheck:
    """Accumulates the distance a speed column implies and the distance column's own span.

    :meth:`check` rejects the file when the two mean speeds differ by more than
    ``tolerance`` (relative), naming both figures.
    """

    def __init__(self, tolerance: float):
        self.tolerance = tolerance
        self.from_speed_m = 0.0
        self.prev: tuple[float, float] | None = None
        self.d_first: float | None = None
        self.d_last: float | None = None
        self.t_first: float | None = None
        self.t_last: float | None = None

    def add(self, t: np.ndarray, v: np.ndarray, d: np.ndarray) -> None:
        ok = np.isfinite(t) & np.isfinite(v) & np.isfinite(d)
        t, v, d = t[ok], v[ok], d[ok]
        if not len(t):
            return
        tt = t if self.prev is None else np.concatenate([[self.prev[0]], t])
        vv = v if self.prev is None else np.concatenate([[self.prev[1]], v])
        self.from_speed_m += float(np.sum(0.5 * (vv[1:] + vv[:-1]) * np.diff(tt)))
        self.prev = (float(t[-1]), float(v[-1]))
        if self.d_first is None:
            self.d_first, self.t_first = float(d[0]), float(t[0])
        self.d_last, self.t_last = float(d[-1]), float(t[-1])

    def check(self, file) -> None:
        if self.t_first is None or self.t_last <= self.t_first:
            return
        duration = self.t_last - self.t_first
        v_speed = self.from_speed_m / duration
        v_dist = abs(self.d_last - self.d_first) / duration
        if abs(v_speed - v_dist) > self.tolerance * max(v_speed, v_dist, 1.0):
            raise IngestError(file, f"speed and distance disagree: the speed column averages {v_speed:.3f} m/s, "
                              f"distance over time gives {v_dist:.3f} m/s over {duration:.3g} s (tolerance "
                              f"{self.tolerance:.0%}); check the time unit or sample_rate_Hz, and the speed unit",
                              column="speed_m_s")
