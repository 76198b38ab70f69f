"""The section x distance-bin table that scoring writes (``sections.parquet``).

``sections.parquet`` has one row per (section, distance bin of ``bin_length_m``):

- ``most_likely_level``: argmax of the bin's mean class probabilities (a tie goes to the worse level);
- ``confidence``: that mean probability [-];
- ``worst_level``: the worst (highest) level predicted for any window in the bin;
- ``passes``: distinct runs with a window in the bin; ``n_windows``;
- ``reference_free_fraction``: share of the bin's windows scored without a reference;
- ``last_seen`` / ``last_seen_run_id``: the latest run over the bin (run start time
  from the run metadata when known, NaT otherwise; ties and NaT by run_id).

A window belongs to the bin holding its centre distance. The aggregation is
incremental (:class:`SectionAccumulator`: per-partition partial sums, reduced at
the end), so memory stays bounded by the number of bins, not of windows.

The HTML report drawn from this table is :mod:`pipeline.report.html`.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES

PROBA_COLUMNS: list[str] = [f"proba_{name}" for name in LEVEL_NAMES]
_TIME_KEYS = ("start_time_utc", "start_time", "recorded_at", "date")

SECTION_COLUMNS = [
    "section", "bin_index", "bin_start_m", "bin_end_m", "most_likely_level", "most_likely_label",
    "confidence", "worst_level", "worst_label", "passes", "n_windows", "reference_free_fraction",
    "last_seen", "last_seen_run_id", *[f"mean_{c}" for c in PROBA_COLUMNS],
]


def run_time_of(run_meta: Mapping[str, Any]) -> pd.Timestamp:
    """Start time of a run from its metadata (UTC, tz-naive), or NaT when it has none."""
    for key in _TIME_KEYS:
        value = run_meta.get(key)
        if value is None or value == "":
            continue
        try:
            ts = pd.Timestamp(value)
        except (ValueError, TypeError):
            continue
        if ts.tzinfo is not None:
            ts = ts.tz_convert("UTC").tz_localize(None)
        return ts
    return pd.NaT


def _last_seen(df: pd.DataFrame) -> pd.DataFrame:
    """Per (section, bin_index): the latest ``run_time`` and its ``run_id`` (ties and NaT: by run_id)."""
    return (df.assign(_t=df["run_time"].fillna(pd.Timestamp.min))
            .sort_values(["section", "bin_index", "_t", "run_id"])
            .groupby(["section", "bin_index"], sort=True).tail(1)
            .set_index(["section", "bin_index"])[["run_time", "run_id"]])


def _partial(windows: pd.DataFrame, bin_length_m: float) -> pd.DataFrame:
    centre = 0.5 * (windows["window_start_m"].to_numpy(float) + windows["window_end_m"].to_numpy(float))
    df = pd.DataFrame({
        "section": windows["section"].astype(str).to_numpy(),
        "bin_index": np.floor(centre / bin_length_m).astype(np.int64),
        "run_id": windows["run_id"].astype(str).to_numpy(),
        "worst_level": windows["predicted_level"].to_numpy(np.int64),
        "n_noref": (~windows["has_reference"].to_numpy(bool)).astype(np.int64),
        "run_time": pd.to_datetime(windows["run_time"]).to_numpy("datetime64[ns]"),
    })
    for c in PROBA_COLUMNS:
        df[c] = windows[c].to_numpy(float)
    g = df.groupby(["section", "bin_index"], sort=True)
    part = g.agg(n_windows=("run_id", "size"), passes=("run_id", "nunique"), worst_level=("worst_level", "max"),
                 n_noref=("n_noref", "sum"), **{c: (c, "sum") for c in PROBA_COLUMNS})
    return part.join(_last_seen(df)).reset_index()


class SectionAccumulator:
    """Incremental section x distance-bin aggregation over window tables.

    Each run must fall in one call of :meth:`add` (runs never span partitions),
    so per-call distinct-run counts add up to distinct passes.
    """

    def __init__(self, bin_length_m: float):
        if not bin_length_m > 0:
            raise ValueError(f"bin_length_m must be positive, got {bin_length_m!r}")
        self.bin_length_m = float(bin_length_m)
        self._partials: list[pd.DataFrame] = []

    def add(self, windows: pd.DataFrame) -> None:
        """Fold in the windows of one partition."""
        if len(windows):
            self._partials.append(_partial(windows, self.bin_length_m))
            if len(self._partials) >= 64:  # keep memory ~ number of bins
                self._partials = [self._reduce(pd.concat(self._partials, ignore_index=True))]

    @staticmethod
    def _reduce(df: pd.DataFrame) -> pd.DataFrame:
        g = df.groupby(["section", "bin_index"], sort=True)
        red = g.agg(n_windows=("n_windows", "sum"), passes=("passes", "sum"), worst_level=("worst_level", "max"),
                    n_noref=("n_noref", "sum"), **{c: (c, "sum") for c in PROBA_COLUMNS})
        return red.join(_last_seen(df)).reset_index()

    def result(self) -> pd.DataFrame:
        """The sections table (columns :data:`SECTION_COLUMNS`), sorted by section and bin."""
        if not self._partials:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in SECTION_COLUMNS})
        red = self._reduce(pd.concat(self._partials, ignore_index=True))
        n = red["n_windows"].to_numpy(float)
        mean_p = np.column_stack([red[c].to_numpy(float) / n for c in PROBA_COLUMNS])
        ml = mean_p.shape[1] - 1 - mean_p[:, ::-1].argmax(axis=1)  # ties go to the worse level
        out = pd.DataFrame({
            "section": red["section"].astype(str),
            "bin_index": red["bin_index"].astype(np.int64),
            "bin_start_m": red["bin_index"].to_numpy(float) * self.bin_length_m,
            "bin_end_m": (red["bin_index"].to_numpy(float) + 1.0) * self.bin_length_m,
            "most_likely_level": ml.astype("int8"),
            "most_likely_label": [LEVEL_NAMES[i] for i in ml],
            "confidence": mean_p[np.arange(len(ml)), ml],
            "worst_level": red["worst_level"].astype("int8"),
            "worst_label": [LEVEL_NAMES[i] for i in red["worst_level"]],
            "passes": red["passes"].astype(np.int64),
            "n_windows": red["n_windows"].astype(np.int64),
            "reference_free_fraction": red["n_noref"].to_numpy(float) / n,
            "last_seen": pd.to_datetime(red["run_time"]),
            "last_seen_run_id": red["run_id"].astype(str),
        })
        for j, c in enumerate(PROBA_COLUMNS):
            out[f"mean_{c}"] = mean_p[:, j]
        return out[SECTION_COLUMNS].reset_index(drop=True)


def aggregate_sections(windows: pd.DataFrame, bin_length_m: float) -> pd.DataFrame:
    """The sections table of a whole window table at once (see the module docstring)."""
    acc = SectionAccumulator(bin_length_m)
    acc.add(windows)
    return acc.result()
