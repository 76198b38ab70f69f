"""Labels from the fleet itself: WSP braking episodes -> ``events`` rows (:mod:`pipeline.events`).

Wheel-slide-protection telemetry (CSV or Parquet), one row per sample of a vehicle:
``vehicle``, ``time_utc`` (ISO 8601), ``wsp_active`` (bool), ``axle<k>_utilised_adhesion``
(k = 1..; utilised adhesion [-], braking force over normal load of axle k),
``gnss_lat_deg``, ``gnss_lon_deg`` (WGS84) and optionally ``speed_m_s``.

An *episode* is a run of WSP-active samples of one vehicle, broken by
``episode_gap_s`` of inactivity. Its adhesion is the highest utilised adhesion of any
axle during it (during WSP activity the demand exceeds what the rail offers, so what an
axle used is the estimate of what was available), and its level comes from the bands of
``configs/wsp_events.yaml`` (the source of the bands is written there). Its positions
are projected onto the section table (:mod:`pipeline.positions`; the line with the
smallest median distance, within ``max_offset_m``), giving a section event over the
episode's chainage range (widened to ``min_event_length_m``) valid on the episode's UTC
date: the ``events`` format that ``adhesion retrain --events`` reads. Episodes off every
line, or on a line outside every section, are counted and left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from features.mapmatch import local_xy_m, project
from models.labels import LEVEL_NAMES
from pipeline.config import CONFIG_DIR, load_config
from pipeline.positions import LAT, LON, SectionTable

DEFAULT_CONFIG = CONFIG_DIR / "wsp_events.yaml"
REQUIRED = ("vehicle", "time_utc", "wsp_active", LAT, LON)


@dataclass(frozen=True)
class WspConfig:
    """``configs/wsp_events.yaml``: adhesion bands and episode settings."""

    bands: dict[str, float] = field(default_factory=lambda: {"dry": 0.15, "wet": 0.09, "low": 0.05})
    episode_gap_s: float = 2.0
    min_event_length_m: float = 200.0

    def __post_init__(self) -> None:
        if list(self.bands) != list(LEVEL_NAMES[:3]):
            raise ValueError(f"bands: give the lower edges of {', '.join(LEVEL_NAMES[:3])}, in that order")
        edges = list(self.bands.values())
        if not (all(a > b for a, b in zip(edges, edges[1:])) and edges[-1] > 0):
            raise ValueError(f"bands: lower edges must be positive and decreasing, got {edges}")
        if not self.episode_gap_s > 0 or not self.min_event_length_m >= 0:
            raise ValueError("episode_gap_s must be positive and min_event_length_m >= 0")

    def level_of(self, adhesion: np.ndarray) -> np.ndarray:
        """Level (0 dry .. 3 very low) of each utilised adhesion [-]."""
        edges = np.asarray(list(self.bands.values()))  # dry, wet, low lower edges
        return (np.asarray(adhesion, float)[:, None] < edges[None, :]).sum(axis=1).astype(np.int64)


def load_wsp_config(path: str | Path = DEFAULT_CONFIG) -> WspConfig:
    return load_config(WspConfig, path)


def read_telemetry(path: str | Path) -> pd.DataFrame:
    """Read WSP telemetry and check its columns (errors name the file and column)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"WSP telemetry {path}: not found")
    df = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path, dtype={"vehicle": str})
    missing = [c for c in REQUIRED if c not in df]
    axles = sorted(c for c in df if c.startswith("axle") and c.endswith("_utilised_adhesion"))
    if missing or not axles:
        what = ", ".join(missing + ([] if axles else ["axle<k>_utilised_adhesion"]))
        raise ValueError(f"WSP telemetry {path}: missing column(s) {what}")
    try:
        t = pd.to_datetime(df["time_utc"], utc=True)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"WSP telemetry {path}: column time_utc: {exc}") from None
    out = df.assign(time_utc=t.dt.tz_localize(None), wsp_active=df["wsp_active"].astype(bool))
    return out.sort_values(["vehicle", "time_utc"], kind="stable").reset_index(drop=True)


def episodes(telemetry: pd.DataFrame, cfg: WspConfig) -> pd.DataFrame:
    """One row per WSP episode: vehicle, start, end, n_samples, max_utilised_adhesion, level, and the sample rows."""
    act = telemetry[telemetry["wsp_active"]]
    axles = [c for c in telemetry if c.startswith("axle") and c.endswith("_utilised_adhesion")]
    rows = []
    for vehicle, g in act.groupby("vehicle", sort=True):
        t = g["time_utc"].to_numpy("datetime64[ns]")
        gap = np.diff(t).astype(np.int64) / 1e9 > cfg.episode_gap_s
        ids = np.concatenate([[0], np.cumsum(gap)])
        for k in np.unique(ids):
            e = g[ids == k]
            peak = float(np.nanmax(e[axles].to_numpy(float))) if np.isfinite(e[axles].to_numpy(float)).any() else np.nan
            rows.append({"vehicle": str(vehicle), "start": e["time_utc"].iloc[0], "end": e["time_utc"].iloc[-1],
                         "n_samples": len(e), "max_utilised_adhesion": peak, "rows": e.index.to_numpy()})
    ep = pd.DataFrame(rows, columns=["vehicle", "start", "end", "n_samples", "max_utilised_adhesion", "rows"])
    ep = ep[np.isfinite(ep["max_utilised_adhesion"].to_numpy(float))].reset_index(drop=True)
    ep["level"] = cfg.level_of(ep["max_utilised_adhesion"].to_numpy(float)) if len(ep) else np.zeros(0, np.int64)
    return ep


def to_events(telemetry: pd.DataFrame, table: SectionTable, cfg: WspConfig) -> tuple[pd.DataFrame, dict[str, int]]:
    """The ``events`` rows (:data:`pipeline.events.EVENT_COLUMNS`) of the telemetry's episodes, and counts."""
    ep = episodes(telemetry, cfg)
    lines = table.local_lines()
    lat0, lon0 = table.origin_deg
    out, counts = [], {"episodes": len(ep), "off_line": 0, "outside_sections": 0}
    for e in ep.itertuples(index=False):
        s = telemetry.loc[e.rows]
        ok = np.isfinite(s[LAT].to_numpy(float)) & np.isfinite(s[LON].to_numpy(float))
        if not ok.any():
            counts["off_line"] += 1
            continue
        x, y = local_xy_m(s[LAT].to_numpy(float)[ok], s[LON].to_numpy(float)[ok], lat0, lon0)
        proj = [project(x, y, ln) for ln in lines]
        best = int(np.argmin([np.median(d) for _, d in proj]))
        chain, dist = proj[best]
        if np.median(dist) > table.max_offset_m:
            counts["off_line"] += 1
            continue
        lo, hi = float(chain.min()), float(chain.max())
        if hi - lo < cfg.min_event_length_m:
            mid = 0.5 * (lo + hi)
            lo, hi = mid - 0.5 * cfg.min_event_length_m, mid + 0.5 * cfg.min_event_length_m
        section = table.section_of(np.array([best]), np.array([0.5 * (lo + hi)]))[0]
        if not section:
            counts["outside_sections"] += 1
            continue
        day = pd.Timestamp(e.start).normalize()
        out.append({"level": LEVEL_NAMES[int(e.level)], "run_id": "", "section": section,
                    "valid_from": day.date().isoformat(), "valid_to": day.date().isoformat(),
                    "start_s": np.nan, "end_s": np.nan, "start_m": round(lo, 1), "end_m": round(hi, 1)})
    cols = ["level", "run_id", "section", "valid_from", "valid_to", "start_s", "end_s", "start_m", "end_m"]
    counts["events"] = len(out)
    return pd.DataFrame(out, columns=cols), counts
