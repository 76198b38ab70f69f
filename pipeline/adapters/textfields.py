"""Text values of real exports: chainage, coordinates, ISO and epoch times, stray characters,
and run metadata read from a file's preamble lines or from its path.

Pure functions on strings and Series (no file I/O); the CSV adapter calls them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

#: value formats a channel map may give a column (``format:``)
VALUE_FORMATS = ("number", "iso", "chainage", "coordinate")
#: run metadata fields that preamble lines or path patterns may set
META_FIELDS = ("date", "section", "vehicle")

_CHAINAGE = re.compile(r"^\s*([+-]?\d+)\+(\d+(?:\.\d*)?)\s*$")
_COORD = re.compile(r"^\s*([+-]?\d+(?:\.\d*)?)\s*°?\s*([NSEWnsew]?)\s*$")


@dataclass(frozen=True)
class FieldPattern:
    """A metadata value found by a regex (group 1, or the whole match), parsed by ``format``.

    ``format`` is a :func:`datetime.strptime` format for ``date`` (e.g. ``%d/%m/%Y %I:%M:%S %p``);
    without it a date must be ``YYYY-MM-DD`` or ``YYYYMMDD``.
    """

    regex: str
    format: str | None = None

    def __post_init__(self):
        try:
            re.compile(self.regex)
        except re.error as exc:
            raise ValueError(f"regex {self.regex!r}: {exc}") from None


def find_field(pattern: FieldPattern, text: str) -> str | None:
    """The value ``pattern`` finds in ``text`` (``None`` when it does not match)."""
    m = re.search(pattern.regex, text)
    if m is None:
        return None
    return (m.group(1) if m.groups() else m.group(0)).strip()


def parse_date(value: str, fmt: str | None) -> str:
    """A date as ``YYYY-MM-DD`` from ``value`` (``fmt``: strptime format; raises ValueError)."""
    if fmt:
        return datetime.strptime(value, fmt).date().isoformat()
    digits = re.fullmatch(r"(\d{4})-?(\d{2})-?(\d{2})", value)
    if digits is None:
        raise ValueError(f"{value!r} is not YYYY-MM-DD (give the pattern a strptime format)")
    return "-".join(digits.groups())


def fields_from(patterns: dict[str, FieldPattern], text: str) -> dict[str, str]:
    """Every metadata field of ``patterns`` found in ``text``; dates normalised (ValueError names the field)."""
    out = {}
    for name, pat in patterns.items():
        value = find_field(pat, text)
        if value is None:
            continue
        if name == "date":
            try:
                value = parse_date(value, pat.format)
            except ValueError as exc:
                raise ValueError(f"{name}: {exc}") from None
        out[name] = value
    return out


def path_text(path: Path) -> str:
    """The text that ``path_fields`` patterns match: the resolved path, ``/``-separated."""
    return Path(path).resolve().as_posix()


# --------------------------------------------------------------------------- values
def strip_values(col: pd.Series, chars: str) -> pd.Series:
    """Text values with the stray characters ``chars`` removed from both ends (e.g. ``56;``)."""
    if not chars or col.dtype.kind in "biuf":
        return col
    return col.astype("string").str.strip().str.strip(chars)


def parse_chainage(col: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """Chainage text ``km+m`` (``130+0663.25`` = 130 663.25 m) to metres; returns (values, bad mask)."""
    s = col.astype("string").str.extract(_CHAINAGE.pattern, expand=True)
    km = pd.to_numeric(s[0], errors="coerce").to_numpy(dtype=float)
    m = pd.to_numeric(s[1], errors="coerce").to_numpy(dtype=float)
    value = np.where(km < 0, km * 1000.0 - m, km * 1000.0 + m)
    return value, col.notna().to_numpy() & ~np.isfinite(value)


def parse_coordinate(col: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates as text (``60.97612362° N``, ``-1.5``, ``24.5 E``) to signed degrees (S, W < 0)."""
    if col.dtype.kind in "iuf":
        v = col.to_numpy(dtype=float)
        return v, np.zeros(len(v), bool)
    s = col.astype("string").str.extract(_COORD.pattern, expand=True)
    v = pd.to_numeric(s[0], errors="coerce").to_numpy(dtype=float)
    hemi = s[1].fillna("").str.upper().to_numpy(dtype=object)
    v = np.where(np.isin(hemi, ["S", "W"]), -v, v)
    return v, col.notna().to_numpy() & ~np.isfinite(v)


def parse_iso_ns(col: pd.Series, timezone: str) -> tuple[np.ndarray, np.ndarray]:
    """ISO 8601 timestamps to epoch nanoseconds (int64); ones without a zone are in ``timezone``.

    ``2026-12-01T13:35:38.250+01:00``, ``...Z`` and ``2026-12-01 13:35:38.25`` all parse.
    Returns (ns, bad mask); bad entries are 0 in ``ns``.
    """
    text = col.astype("string").str.strip()
    zoned = text.str.contains(_ZONE, regex=True, na=False).to_numpy()
    ns = np.zeros(len(text), dtype=np.int64)
    ok = np.zeros(len(text), dtype=bool)
    for mask, utc in ((zoned, True), (~zoned, False)):
        if not mask.any():
            continue
        ts = pd.to_datetime(text[mask], errors="coerce", format="ISO8601", utc=utc)
        if not utc:
            ts = ts.dt.tz_localize(timezone, ambiguous="NaT", nonexistent="NaT")
        good = ts.notna().to_numpy()
        idx = np.flatnonzero(mask)
        ns[idx[good]] = ((ts[good] - _EPOCH) // pd.Timedelta(1, "ns")).to_numpy(dtype=np.int64)
        ok[idx[good]] = True
    return ns, col.notna().to_numpy() & ~ok


_ZONE = r"(?:Z|[+-]\d{2}(?::?\d{2})?)$"
_EPOCH = pd.Timestamp(0, tz="UTC")


class EpochAxis:
    """Epoch times (numbers in the map's unit, or ISO text) to seconds since midnight UTC of the first sample.

    Counting from that midnight keeps a fraction of a microsecond of resolution in float64
    (epoch seconds would keep only about 0.2 us) and the date is that of the first sample.
    """

    def __init__(self, factor_s: float):
        self.factor_s = factor_s
        self.origin_ns: int | None = None

    def _origin(self, first_ns: int) -> None:
        if self.origin_ns is None:
            day = 86_400 * 10**9
            self.origin_ns = (int(first_ns) // day) * day

    def from_ns(self, ns: np.ndarray) -> np.ndarray:
        """Epoch nanoseconds (int64) to seconds since the origin [s]."""
        if len(ns):
            self._origin(int(ns[0]))
        return (ns - np.int64(self.origin_ns)).astype(float) * 1e-9 if len(ns) else np.zeros(0)

    def from_numbers(self, raw: np.ndarray) -> np.ndarray:
        """Epoch times in raw units (``raw * factor_s`` seconds) to seconds since the origin [s]."""
        raw = np.asarray(raw)
        if not len(raw):
            return np.zeros(0)
        ns_per_raw = self.factor_s * 1e9
        if raw.dtype.kind in "iu" and float(ns_per_raw).is_integer():
            return self.from_ns(raw.astype(np.int64) * np.int64(ns_per_raw))
        if self.origin_ns is None:
            first = raw[np.isfinite(raw)][0] if np.isfinite(raw).any() else 0.0
            self._origin(int(math.floor(float(first) * ns_per_raw)))
        return (raw.astype(float) * self.factor_s) - self.origin_ns * 1e-9

    @property
    def date(self) -> str | None:
        """The UTC date of the first sample, ``YYYY-MM-DD`` (``None`` before any data)."""
        if self.origin_ns is None:
            return None
        return pd.Timestamp(self.origin_ns, tz="UTC").date().isoformat()

    @property
    def origin_utc(self) -> str | None:
        """The origin (midnight UTC) as ISO text."""
        return None if self.origin_ns is None else pd.Timestamp(self.origin_ns, tz="UTC").isoformat()
