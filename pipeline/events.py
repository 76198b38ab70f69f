"""Labels for fleet data from an events file: time or distance ranges with a known level.

The channel map's label column is handled by ingest (it becomes the run's
``adhesion_level`` channel and so the feature table's ``label``). This module
labels the rest: an operator's log of observed conditions ("RHTT report: very
low adhesion on S12 between km 3.2 and 4.0 on 2026-11-03").

Events file (CSV or Parquet), one row per event; columns:

- ``level``: ``dry`` | ``wet`` | ``low`` | ``very_low`` (or 0-3);
- scope: ``run_id`` (the event applies to that run), or ``section`` (it applies to
  every run over that section whose date lies in ``valid_from`` .. ``valid_to``,
  both optional, inclusive, ISO dates);
- range: ``start_s`` and ``end_s`` (time within the run, run scope only), or
  ``start_m`` and ``end_m`` (distance along the section).

A window takes the level of the event that covers most of it; ``label_fraction``
is the covered share. Where events of different levels cover the same share,
the worse level wins. A window that no event covers stays unlabelled (NaN), so
it is scored but never trained on. Labels already in the table (from the
channel map) are kept unless ``override`` is set.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from railsim.params import AdhesionLevel

EVENT_COLUMNS = ("level", "run_id", "section", "valid_from", "valid_to", "start_s", "end_s", "start_m", "end_m")


def read_events(path: str | Path) -> pd.DataFrame:
    """Read and validate an events file; errors name the file, row and column."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"events file {path}: not found")
    if path.suffix.lower() == ".parquet":
        df = pd.read_parquet(path)
    elif path.suffix.lower() in (".csv", ".txt"):
        df = pd.read_csv(path, dtype={"run_id": str, "section": str})
    else:
        raise ValueError(f"events file {path}: expected .csv or .parquet")
    return validate_events(df, source=str(path))


def validate_events(df: pd.DataFrame, source: str = "<events>") -> pd.DataFrame:
    """Events with parsed levels and dates, checked row by row (see the module docstring)."""
    unknown = sorted(set(df.columns) - set(EVENT_COLUMNS))
    if unknown:
        raise ValueError(f"{source}: unknown column(s) {', '.join(unknown)}; known: {', '.join(EVENT_COLUMNS)}")
    if "level" not in df:
        raise ValueError(f"{source}: missing column 'level'")
    out = pd.DataFrame(index=df.index)
    for c in EVENT_COLUMNS:
        out[c] = df[c] if c in df else np.nan
    levels = []
    for i, v in enumerate(df["level"]):
        try:
            levels.append(int(AdhesionLevel.parse(int(v) if isinstance(v, (int, np.integer, float)) else v)))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{source}: row {i + 1}, column level: {exc}") from None
    out["level"] = np.asarray(levels, dtype=np.int64)
    for c in ("start_s", "end_s", "start_m", "end_m"):
        out[c] = pd.to_numeric(out[c], errors="coerce")
    for c in ("valid_from", "valid_to"):
        out[c] = pd.to_datetime(out[c], errors="raise") if out[c].notna().any() else pd.NaT
    for i, r in enumerate(out.itertuples(index=False)):
        where = f"{source}: row {i + 1}"
        has_run = isinstance(r.run_id, str) and r.run_id != ""
        has_sec = isinstance(r.section, str) and r.section != ""
        if has_run == has_sec:
            raise ValueError(f"{where}: give exactly one of run_id or section")
        has_t = not (pd.isna(r.start_s) and pd.isna(r.end_s))
        has_d = not (pd.isna(r.start_m) and pd.isna(r.end_m))
        if has_t == has_d:
            raise ValueError(f"{where}: give either start_s/end_s or start_m/end_m")
        lo, hi = (r.start_s, r.end_s) if has_t else (r.start_m, r.end_m)
        unit = "s" if has_t else "m"
        if pd.isna(lo) or pd.isna(hi) or not hi > lo:
            raise ValueError(f"{where}: start_{unit} and end_{unit} must both be numbers with end > start")
        if has_t and has_sec:
            raise ValueError(f"{where}: time ranges need a run_id (times are within a run); use start_m/end_m "
                             f"for a section")
    return out.reset_index(drop=True)


def _overlap(a0: np.ndarray, a1: np.ndarray, b0: float, b1: float) -> np.ndarray:
    return np.clip(np.minimum(a1, b1) - np.maximum(a0, b0), 0.0, None)


def label_windows(windows: pd.DataFrame, events: pd.DataFrame,
                  run_dates: pd.Series | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Level and covered fraction per window from ``events`` (NaN and 0 where uncovered).

    Parameters
    ----------
    windows : DataFrame
        ``run_id``, ``section``, ``window_start_s``, ``window_end_s`` [s],
        ``window_start_m``, ``window_end_m`` [m].
    events : DataFrame
        As returned by :func:`validate_events`.
    run_dates : Series, optional
        Run start date per window (for section events with validity dates);
        without it such events apply regardless of date.
    """
    n = len(windows)
    best_frac = np.zeros(n)
    best_level = np.full(n, np.nan)
    t0, t1 = windows["window_start_s"].to_numpy(float), windows["window_end_s"].to_numpy(float)
    d0, d1 = windows["window_start_m"].to_numpy(float), windows["window_end_m"].to_numpy(float)
    run_ids = windows["run_id"].astype(str).to_numpy()
    sections = windows["section"].astype(str).to_numpy() if "section" in windows else np.full(n, "")
    dates = pd.to_datetime(run_dates).to_numpy("datetime64[ns]") if run_dates is not None else None
    for ev in events.itertuples(index=False):
        if isinstance(ev.run_id, str) and ev.run_id:
            mask = run_ids == ev.run_id
        else:
            mask = sections == ev.section
            if dates is not None:
                if not pd.isna(ev.valid_from):
                    mask &= ~(dates < np.datetime64(ev.valid_from))
                if not pd.isna(ev.valid_to):
                    mask &= ~(dates > np.datetime64(ev.valid_to))
        if not mask.any():
            continue
        if not pd.isna(ev.start_s):
            frac = _overlap(t0, t1, ev.start_s, ev.end_s) / np.maximum(t1 - t0, 1e-12)
        else:
            frac = _overlap(d0, d1, ev.start_m, ev.end_m) / np.maximum(np.abs(d1 - d0), 1e-12)
        frac = np.where(mask, np.clip(frac, 0.0, 1.0), 0.0)
        better = (frac > best_frac + 1e-12) | ((np.abs(frac - best_frac) <= 1e-12) & (frac > 0)
                                               & ~(best_level >= ev.level))
        best_frac = np.where(better, frac, best_frac)
        best_level = np.where(better, float(ev.level), best_level)
    return best_level, best_frac


def apply_events(table: pd.DataFrame, events: pd.DataFrame, run_dates: pd.Series | None = None,
                 override: bool = False) -> pd.DataFrame:
    """``table`` with ``label`` / ``label_fraction`` filled from ``events`` where unlabelled."""
    level, frac = label_windows(table, events, run_dates)
    out = table.copy()
    old = out["label"].astype(float).to_numpy() if "label" in out else np.full(len(out), np.nan)
    old_frac = out["label_fraction"].astype(float).to_numpy() if "label_fraction" in out else np.zeros(len(out))
    use = ~np.isnan(level) & (override | np.isnan(old))
    out["label"] = np.where(use, level, old)  # float: NaN marks an unlabelled window
    out["label_fraction"] = np.where(use, frac, old_frac)
    return out
