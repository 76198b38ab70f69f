"""Sections from position: the section table and the map-matching of a run's GNSS fixes.

Real runs carry GNSS positions, not our section ids. The section table
(``configs/sections.yaml``, :class:`SectionTable`) gives each *line* as a polyline of
(lat, lon) vertices with the chainage of its first vertex, and each *section* as a
chainage range of a line. :func:`match_run` projects a run's fixes (columns
``gnss_lat_deg``, ``gnss_lon_deg``: 1 Hz fixes, NaN between them in a 100 Hz run) onto
the lines (:func:`features.mapmatch.match_fixes`) and interpolates, per sample, the line,
the chainage [m], its standard error ``chainage_sigma_m`` [m] and the section.
:func:`apply_positions` then gives a run without a section id its matched section (the
one covering most of its samples) and its chainage as ``distance_m``, so that the
scoring bins follow the chainage and the reference is chosen among the dry runs of the
same stretch, whichever run they came from. Runs that carry a section id (the
simulator's) are left exactly as they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from features.mapmatch import Line, local_xy_m, match_fixes
from pipeline.config import CONFIG_DIR, load_config

DEFAULT_SECTIONS = CONFIG_DIR / "sections.yaml"
LAT, LON = "gnss_lat_deg", "gnss_lon_deg"


@dataclass(frozen=True)
class LineSpec:
    """A line: its polyline of [lat, lon] vertices [deg] and the chainage of the first vertex [m]."""

    line: str
    polyline_lat_lon_deg: list[list[float]]
    chainage_start_m: float = 0.0

    def __post_init__(self) -> None:
        if len(self.polyline_lat_lon_deg) < 2 or any(len(v) != 2 for v in self.polyline_lat_lon_deg):
            raise ValueError(f"line {self.line}: polyline_lat_lon_deg needs at least two [lat, lon] vertices")


@dataclass(frozen=True)
class SectionSpec:
    """A section: a chainage range [m] of a line."""

    section: str
    line: str
    chainage_from_m: float
    chainage_to_m: float

    def __post_init__(self) -> None:
        if not self.chainage_to_m > self.chainage_from_m:
            raise ValueError(f"section {self.section}: chainage_to_m must exceed chainage_from_m")


@dataclass(frozen=True)
class SectionTable:
    """``configs/sections.yaml``: lines, sections, and the matching settings."""

    lines: list[LineSpec] = field(default_factory=list)
    sections: list[SectionSpec] = field(default_factory=list)
    max_offset_m: float = 30.0     #: a fix farther than this from every line is unmatched
    noise_m: float = 5.0           #: GNSS error for the line choice (1 sigma of the fix-to-line distance)
    switch_nats: float = 20.0      #: cost of a change of line
    max_jump_m: float = 50.0       #: a change of line only where the chainages agree this closely
    smooth_s: float = 5.0          #: half-width of the chainage fit in time

    def __post_init__(self) -> None:
        names = [ln.line for ln in self.lines]
        if len(set(names)) != len(names):
            raise ValueError("line names must be unique")
        for s in self.sections:
            if s.line not in names:
                raise ValueError(f"section {s.section}: unknown line {s.line!r}")
        if min(self.max_offset_m, self.noise_m, self.switch_nats, self.max_jump_m, self.smooth_s) <= 0:
            raise ValueError("max_offset_m, noise_m, switch_nats, max_jump_m and smooth_s must be positive")

    @property
    def origin_deg(self) -> tuple[float, float]:
        """The projection's reference point: the first vertex of the first line."""
        lat, lon = self.lines[0].polyline_lat_lon_deg[0]
        return float(lat), float(lon)

    def local_lines(self) -> list[Line]:
        """The lines in the local frame (:func:`features.mapmatch.local_xy_m` about :attr:`origin_deg`)."""
        lat0, lon0 = self.origin_deg
        out = []
        for ln in self.lines:
            v = np.asarray(ln.polyline_lat_lon_deg, float)
            x, y = local_xy_m(v[:, 0], v[:, 1], lat0, lon0)
            out.append(Line.from_xy(ln.line, x, y, ln.chainage_start_m))
        return out

    def section_of(self, line: np.ndarray, chainage_m: np.ndarray) -> np.ndarray:
        """Section id per (line index, chainage) ('' where no section covers it)."""
        out = np.full(len(line), "", dtype=object)
        names = [ln.line for ln in self.lines]
        for s in self.sections:
            k = names.index(s.line)
            out[(line == k) & (chainage_m >= s.chainage_from_m) & (chainage_m < s.chainage_to_m)] = s.section
        return out


def load_section_table(path: str | Path = DEFAULT_SECTIONS) -> SectionTable:
    """The section table from YAML (unknown keys are an error naming the key)."""
    table = load_config(SectionTable, path)
    if not table.lines:
        raise ValueError(f"{path}: no lines")
    return table


def has_positions(run_df: pd.DataFrame) -> bool:
    """Whether a run carries GNSS fixes (both columns, at least one fix)."""
    return LAT in run_df and LON in run_df and bool(np.isfinite(run_df[LAT].to_numpy(float)).any())


def match_run(run_df: pd.DataFrame, table: SectionTable) -> pd.DataFrame:
    """Per sample of ``run_df``: ``matched_line``, ``chainage_m``, ``chainage_sigma_m``, ``matched_section``.

    The fixes are the samples where both GNSS columns are finite; between fixes the
    chainage follows the odometer (``distance_m``), its sigma is interpolated in time, the line and section those of
    the nearest fix in time. Samples of an unmatched fix get line -1, NaN chainage, ''.
    """
    t = run_df["time_s"].to_numpy(float)
    lat, lon = run_df[LAT].to_numpy(float), run_df[LON].to_numpy(float)
    fix = np.isfinite(lat) & np.isfinite(lon)
    if fix.sum() < 3:
        raise ValueError(f"run has {int(fix.sum())} GNSS fix(es) in {LAT}/{LON}: at least 3 needed to match")
    lat0, lon0 = table.origin_deg
    x, y = local_xy_m(lat[fix], lon[fix], lat0, lon0)
    m = match_fixes(t[fix], x, y, table.local_lines(), max_offset_m=table.max_offset_m, noise_m=table.noise_m,
                    switch_nats=table.switch_nats, max_jump_m=table.max_jump_m, smooth_s=table.smooth_s)
    tf = t[fix]
    nearest = np.clip(np.searchsorted(tf, t), 1, len(tf) - 1)
    nearest = np.where(np.abs(t - tf[nearest - 1]) <= np.abs(tf[nearest] - t), nearest - 1, nearest)
    line = m.line[nearest]
    ok = m.line >= 0
    chain = _between_fixes(t, run_df, fix, ok, m.chainage_m)
    sigma = np.interp(t, tf[ok], m.sigma_m[ok]) if ok.any() else np.full(len(t), np.nan)
    chain = np.where(line >= 0, chain, np.nan)
    return pd.DataFrame({"matched_line": line, "chainage_m": chain, "chainage_sigma_m": np.where(line >= 0, sigma, np.nan),
                         "matched_section": table.section_of(line, chain)}, index=run_df.index)


def _between_fixes(t: np.ndarray, run_df: pd.DataFrame, fix: np.ndarray, ok: np.ndarray,
                   chain_fix: np.ndarray) -> np.ndarray:
    """Chainage per sample from the matched fixes: the odometer (``distance_m``) carried between and
    beyond the fixes, with the offset chainage - (+-distance) interpolated in time; without an
    odometer, linear in time between the fixes (held beyond them)."""
    if not ok.any():
        return np.full(len(t), np.nan)
    tf = t[fix][ok]
    d = run_df["distance_m"].to_numpy(float) if "distance_m" in run_df else np.full(len(t), np.nan)
    df_ = d[fix][ok]
    if ok.sum() < 2 or not np.isfinite(d).all():
        return np.interp(t, tf, chain_fix[ok])
    sign = 1.0 if np.median(np.diff(chain_fix[ok]) * np.diff(df_)) >= 0 else -1.0  # running against the chainage
    return sign * d + np.interp(t, tf, chain_fix[ok] - sign * df_)


def apply_positions(run_df: pd.DataFrame, meta: Mapping[str, Any],
                    table: SectionTable | None) -> tuple[pd.DataFrame, dict]:
    """A run without a section id, given its matched section and its chainage as ``distance_m``.

    Runs with a section id, without GNSS fixes, or with no table are returned unchanged.
    Adds the columns of :func:`match_run`; the metadata gets ``section`` (the matched
    section of most samples), ``chainage_sigma_m`` (median [m]) and ``section_matched`` True.
    """
    meta = dict(meta)
    section = meta.get("section")
    if table is None or (isinstance(section, str) and section) or not has_positions(run_df):
        return run_df, meta
    matched = match_run(run_df, table)
    named = matched["matched_section"].to_numpy(object)
    named = named[named != ""]
    if not len(named):
        raise ValueError(f"run {meta.get('run_id')}: no GNSS fix within {table.max_offset_m} m of a section")
    values, counts = np.unique(named.astype(str), return_counts=True)
    out = run_df.copy()
    for c in matched:
        out[c] = matched[c].to_numpy()
    out["distance_m"] = matched["chainage_m"].to_numpy(float)
    meta.update(section=str(values[counts.argmax()]), section_matched=True,
                chainage_sigma_m=float(np.nanmedian(matched["chainage_sigma_m"].to_numpy(float))))
    return out, meta
