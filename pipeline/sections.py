"""The section x distance-bin tables that scoring writes: the current state and its timeline.

``sections.parquet`` is the map of the **current condition** at ``as_of`` (by default
the start of the latest dated run scored), one row per (section, distance bin of
``bin_length_m``). A pass is one run over the bin; its age is ``as_of`` minus the
run's start time, in hours.

- the *recent* passes are those at most ``state_window_h`` old (passes after
  ``as_of`` are left out of both tables: the map is the state *as of* that time);
- ``mean_proba_*``: the recent windows' class probabilities, each weighted by
  ``w = 2 ** (-age_h / state_half_life_h)`` (exponential decay with that half-life), so
  the latest passes count most: ``mean_p_c = sum(w * p_c) / sum(w)``;
- ``most_likely_level``: the argmax of ``mean_proba_*`` (a tie goes to the worse
  level), ``confidence``: its mean probability [-]; ``worst_level``: the worst level
  predicted for any recent window;
- ``stale``: no recent pass. The state columns are then those of the last pass
  (its unweighted mean probabilities), the limit of the decay when the passes are
  many half-lives apart;
- ``passes`` / ``vehicles``: distinct recent runs / vehicles; ``passes_total`` and
  ``n_windows``: every pass up to ``as_of``; ``reference_free_fraction``: share of
  those windows scored without a reference;
- ``n_ood_windows`` / ``ood_fraction``: those windows flagged out of distribution (``ood`` of
  windows.parquet, :mod:`models.ood`) and their share; ``mostly_ood``: the share is above
  :data:`MOSTLY_OOD`, so the bin's level is not to be trusted (the report says so instead of a level);
- ``last_seen`` / ``last_seen_run_id`` / ``last_level``: the latest pass, its start time
  and its most likely level (argmax of its mean probabilities in the bin). Ties and
  undated runs (NaT) are ordered by run_id, undated before dated.

Runs without a start time (NaT) are counted as of ``as_of`` (age 0, always recent);
with ``as_of`` NaT (no dated run) every pass is recent and unweighted, and with
``state_window_h`` and ``state_half_life_h`` None the state is the plain mean over all
passes (the table before issue 14).

``timeline.parquet`` is the history per (section, bin, period of ``timeline_period_h``
hours, aligned to UTC midnight): unweighted mean probabilities of the dated passes in
the period, most likely and worst level, passes and windows; with 24 h, the per-day
view. The report draws it as a heat map (level over distance and time).

A window belongs to the bin holding its centre distance. Both aggregations are
incremental (:class:`SectionAccumulator`: per-partition partial sums, reduced at the
end), so memory stays bounded by the number of output rows (bins, bins x vehicles,
bins x periods), not of windows. The HTML report drawn from them is
:mod:`pipeline.report.html`.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES

PROBA_COLUMNS: list[str] = [f"proba_{name}" for name in LEVEL_NAMES]
_TIME_KEYS = ("start_time_utc", "start_time", "recorded_at", "date")
_HOUR_NS = 3_600_000_000_000
_KEYS = ["section", "bin_index"]
_LAST = ["lp_time", "lp_run", "lp_worst", *[f"lp_{c}" for c in PROBA_COLUMNS]]
#: share of a bin's (or run's) windows flagged OOD above which it "looks like nothing we trained on" [assumed]
MOSTLY_OOD = 0.5
_SUMS = ["n_windows", "n_noref", "n_ood", "passes_total", "passes", "sw", *[f"sp_{c}" for c in PROBA_COLUMNS]]

SECTION_COLUMNS = [
    "section", "bin_index", "bin_start_m", "bin_end_m", "as_of", "stale", "most_likely_level", "most_likely_label",
    "confidence", "worst_level", "worst_label", "passes", "vehicles", "passes_total", "n_windows",
    "reference_free_fraction", "n_ood_windows", "ood_fraction", "mostly_ood", "last_seen", "last_seen_run_id", "last_level", "last_label",
    *[f"mean_{c}" for c in PROBA_COLUMNS],
]
TIMELINE_COLUMNS = [
    "section", "bin_index", "bin_start_m", "bin_end_m", "period_start", "period_end", "most_likely_level",
    "most_likely_label", "confidence", "worst_level", "worst_label", "passes", "n_windows",
    *[f"mean_{c}" for c in PROBA_COLUMNS],
]


def run_time_of(run_meta: Mapping[str, Any]) -> pd.Timestamp:
    """Start time of a run from its metadata (UTC, tz-naive), or NaT when it has none."""
    for key in _TIME_KEYS:
        value = run_meta.get(key)
        if value is None or value == "" or (isinstance(value, float) and np.isnan(value)):
            continue
        try:
            ts = pd.Timestamp(value)
        except (ValueError, TypeError):
            continue
        if ts is pd.NaT:
            continue
        if ts.tzinfo is not None:
            ts = ts.tz_convert("UTC").tz_localize(None)
        return ts
    return pd.NaT


def latest_run_time(rows: Iterable[Mapping[str, Any]]) -> pd.Timestamp:
    """The latest :func:`run_time_of` over run metadata rows (a catalogue's records); NaT if none is dated."""
    times = [t for t in (run_time_of(r) for r in rows) if t is not pd.NaT]
    return max(times) if times else pd.NaT


def _argmax_worse(p: np.ndarray) -> np.ndarray:
    """Row-wise argmax over the levels; a tie goes to the worse (higher) level."""
    return p.shape[1] - 1 - p[:, ::-1].argmax(axis=1)


def _latest(df: pd.DataFrame) -> pd.DataFrame:
    """Per (section, bin_index): the row of the latest ``lp_time`` (ties and NaT: by run_id)."""
    return (df.assign(_t=df["lp_time"].fillna(pd.Timestamp.min))
            .sort_values([*_KEYS, "_t", "lp_run"])
            .groupby(_KEYS, sort=True).tail(1)
            .set_index(_KEYS)[_LAST])


class SectionAccumulator:
    """Incremental current-state and timeline aggregation over window tables (module docstring).

    Each run must fall in one call of :meth:`add` (runs never span partitions),
    so per-call distinct-run counts add up to distinct passes.

    Parameters
    ----------
    bin_length_m : float
        Length of a distance bin [m].
    as_of : Timestamp or None
        Time of the state (UTC, tz-naive); None or NaT: no ageing.
    state_half_life_h : float or None
        Half-life of the pass weights [h]; None: unweighted.
    state_window_h : float or None
        Age up to which a pass is recent [h]; None: every pass.
    timeline_period_h : float
        Length of a timeline period [h].
    """

    def __init__(self, bin_length_m: float, as_of: Any = None, state_half_life_h: float | None = None,
                 state_window_h: float | None = None, timeline_period_h: float = 24.0):
        if not bin_length_m > 0:
            raise ValueError(f"bin_length_m must be positive, got {bin_length_m!r}")
        for name, v in (("state_half_life_h", state_half_life_h), ("state_window_h", state_window_h)):
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be positive or None, got {v!r}")
        if not timeline_period_h > 0:
            raise ValueError(f"timeline_period_h must be positive, got {timeline_period_h!r}")
        self.bin_length_m = float(bin_length_m)
        self.as_of = pd.NaT if as_of is None else pd.Timestamp(as_of)
        self.half_life_h, self.window_h, self.period_h = state_half_life_h, state_window_h, float(timeline_period_h)
        self._partials: list[pd.DataFrame] = []
        self._vehicles: list[pd.DataFrame] = []
        self._timeline: list[pd.DataFrame] = []

    def _frame(self, windows: pd.DataFrame) -> pd.DataFrame:
        centre = 0.5 * (windows["window_start_m"].to_numpy(float) + windows["window_end_m"].to_numpy(float))
        t = pd.to_datetime(windows["run_time"]).to_numpy("datetime64[ns]")
        nat = np.isnat(t)
        t_ns = t.astype(np.int64)
        if self.as_of is pd.NaT:
            age_h, keep = np.zeros(len(t)), np.ones(len(t), dtype=bool)
        else:
            age_h = np.where(nat, 0.0, (self.as_of.value - t_ns) / _HOUR_NS)
            keep = nat | (t_ns <= self.as_of.value)
        recent = keep & ((age_h <= self.window_h) if self.window_h is not None else True)
        w = 2.0 ** (-age_h / self.half_life_h) if self.half_life_h is not None else np.ones(len(t))
        vehicle = windows["vehicle"].astype(str).to_numpy() if "vehicle" in windows else np.full(len(t), "")
        run_id = windows["run_id"].astype(str).to_numpy()
        df = pd.DataFrame({
            "section": windows["section"].astype(str).to_numpy(),
            "bin_index": np.floor(centre / self.bin_length_m).astype(np.int64),
            "run_id": run_id, "vehicle": vehicle, "run_time": t, "recent": recent,
            "recent_run": np.where(recent, run_id, None),
            "level": windows["predicted_level"].to_numpy(np.int64),
            "recent_level": np.where(recent, windows["predicted_level"].to_numpy(np.int64), -1),
            "n_noref": (~windows["has_reference"].to_numpy(bool)).astype(np.int64),
            "n_ood": windows["ood"].to_numpy(bool).astype(np.int64) if "ood" in windows else np.zeros(len(t), np.int64),
            "sw": np.where(recent, w, 0.0),
            "period": np.where(nat, -1, np.floor_divide(t_ns, int(round(self.period_h * _HOUR_NS)))),
        })
        for c in PROBA_COLUMNS:
            p = windows[c].to_numpy(float)
            df[c] = p
            df[f"sp_{c}"] = df["sw"].to_numpy() * p
        return df[keep]

    def add(self, windows: pd.DataFrame) -> None:
        """Fold in the windows of one partition."""
        if not len(windows):
            return
        df = self._frame(windows)
        if not len(df):
            return
        g = df.groupby(_KEYS, sort=True)
        part = g.agg(n_windows=("run_id", "size"), n_noref=("n_noref", "sum"), n_ood=("n_ood", "sum"),
                     passes_total=("run_id", "nunique"),
                     passes=("recent_run", "nunique"), worst_recent=("recent_level", "max"), sw=("sw", "sum"),
                     **{f"sp_{c}": (f"sp_{c}", "sum") for c in PROBA_COLUMNS})
        runs = df.groupby([*_KEYS, "run_id"], sort=True).agg(
            lp_time=("run_time", "first"), lp_worst=("level", "max"), **{f"lp_{c}": (c, "mean") for c in PROBA_COLUMNS})
        runs = runs.reset_index().rename(columns={"run_id": "lp_run"})
        self._partials.append(part.join(_latest(runs)).reset_index())
        self._vehicles.append(df.loc[df["recent"], [*_KEYS, "vehicle"]].drop_duplicates())
        dated = df[df["period"] >= 0]
        self._timeline.append(dated.groupby([*_KEYS, "period"], sort=True).agg(
            n_windows=("run_id", "size"), passes=("run_id", "nunique"), worst_level=("level", "max"),
            **{c: (c, "sum") for c in PROBA_COLUMNS}).reset_index())
        if len(self._partials) >= 64:  # keep memory ~ number of output rows
            self._partials = [self._reduce(pd.concat(self._partials, ignore_index=True))]
            self._vehicles = [pd.concat(self._vehicles, ignore_index=True).drop_duplicates()]
            self._timeline = [self._reduce_timeline(pd.concat(self._timeline, ignore_index=True))]

    @staticmethod
    def _reduce(df: pd.DataFrame) -> pd.DataFrame:
        red = df.groupby(_KEYS, sort=True).agg(worst_recent=("worst_recent", "max"), **{c: (c, "sum") for c in _SUMS})
        return red.join(_latest(df)).reset_index()

    @staticmethod
    def _reduce_timeline(df: pd.DataFrame) -> pd.DataFrame:
        return df.groupby([*_KEYS, "period"], sort=True).agg(
            n_windows=("n_windows", "sum"), passes=("passes", "sum"), worst_level=("worst_level", "max"),
            **{c: (c, "sum") for c in PROBA_COLUMNS}).reset_index()

    def result(self) -> pd.DataFrame:
        """The sections table (columns :data:`SECTION_COLUMNS`), sorted by section and bin."""
        if not self._partials:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in SECTION_COLUMNS})
        red = self._reduce(pd.concat(self._partials, ignore_index=True))
        recent = red["passes"].to_numpy() > 0
        sw = np.where(recent, red["sw"].to_numpy(float), 1.0)
        last_p = np.column_stack([red[f"lp_{c}"].to_numpy(float) for c in PROBA_COLUMNS])
        mean_p = np.column_stack([red[f"sp_{c}"].to_numpy(float) for c in PROBA_COLUMNS]) / sw[:, None]
        mean_p = np.where(recent[:, None], mean_p, last_p)
        ml, last = _argmax_worse(mean_p), _argmax_worse(last_p)
        worst = np.where(recent, red["worst_recent"].to_numpy(np.int64), red["lp_worst"].to_numpy(np.int64))
        veh = pd.concat(self._vehicles, ignore_index=True).drop_duplicates().groupby(_KEYS).size()
        vehicles = veh.reindex(pd.MultiIndex.from_frame(red[_KEYS]), fill_value=0).to_numpy()
        out = pd.DataFrame({
            **self._bins(red), "as_of": pd.Series(self.as_of, index=red.index, dtype="datetime64[ns]"),
            "stale": ~recent, "most_likely_level": ml.astype("int8"), "most_likely_label": [LEVEL_NAMES[i] for i in ml],
            "confidence": mean_p[np.arange(len(ml)), ml], "worst_level": worst.astype("int8"),
            "worst_label": [LEVEL_NAMES[i] for i in worst], "passes": red["passes"].astype(np.int64),
            "vehicles": vehicles.astype(np.int64), "passes_total": red["passes_total"].astype(np.int64),
            "n_windows": red["n_windows"].astype(np.int64),
            "reference_free_fraction": red["n_noref"].to_numpy(float) / red["n_windows"].to_numpy(float),
            "n_ood_windows": red["n_ood"].astype(np.int64),
            "ood_fraction": red["n_ood"].to_numpy(float) / red["n_windows"].to_numpy(float),
            "last_seen": pd.to_datetime(red["lp_time"]), "last_seen_run_id": red["lp_run"].astype(str),
            "last_level": last.astype("int8"), "last_label": [LEVEL_NAMES[i] for i in last],
        })
        out["mostly_ood"] = out["ood_fraction"].to_numpy(float) > MOSTLY_OOD
        for j, c in enumerate(PROBA_COLUMNS):
            out[f"mean_{c}"] = mean_p[:, j]
        return out[SECTION_COLUMNS].reset_index(drop=True)

    def timeline(self) -> pd.DataFrame:
        """The timeline table (columns :data:`TIMELINE_COLUMNS`), sorted by section, bin and period."""
        parts = [p for p in self._timeline if len(p)]
        if not parts:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in TIMELINE_COLUMNS})
        red = self._reduce_timeline(pd.concat(parts, ignore_index=True))
        mean_p = np.column_stack([red[c].to_numpy(float) for c in PROBA_COLUMNS]) / red["n_windows"].to_numpy(float)[:, None]
        ml = _argmax_worse(mean_p)
        period_ns = int(round(self.period_h * _HOUR_NS))
        start = pd.to_datetime(red["period"].to_numpy(np.int64) * period_ns)
        out = pd.DataFrame({
            **self._bins(red), "period_start": start, "period_end": start + pd.Timedelta(period_ns, "ns"),
            "most_likely_level": ml.astype("int8"), "most_likely_label": [LEVEL_NAMES[i] for i in ml],
            "confidence": mean_p[np.arange(len(ml)), ml], "worst_level": red["worst_level"].astype("int8"),
            "worst_label": [LEVEL_NAMES[i] for i in red["worst_level"]], "passes": red["passes"].astype(np.int64),
            "n_windows": red["n_windows"].astype(np.int64),
        })
        for j, c in enumerate(PROBA_COLUMNS):
            out[f"mean_{c}"] = mean_p[:, j]
        return out[TIMELINE_COLUMNS].reset_index(drop=True)

    def _bins(self, red: pd.DataFrame) -> dict[str, Any]:
        b = red["bin_index"].to_numpy(np.int64)
        return {"section": red["section"].astype(str), "bin_index": b,
                "bin_start_m": b * self.bin_length_m, "bin_end_m": (b + 1.0) * self.bin_length_m}


def aggregate_sections(windows: pd.DataFrame, bin_length_m: float, **state: Any) -> pd.DataFrame:
    """The sections table of a whole window table at once (``state``: :class:`SectionAccumulator`'s keywords)."""
    acc = SectionAccumulator(bin_length_m, **state)
    acc.add(windows)
    return acc.result()
