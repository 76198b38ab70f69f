"""Window features of runs: one run against its aligned dry reference, or a whole dataset.

The pure core is :func:`featurize_run` (a run and its reference as DataFrames in,
a :class:`RunFeatures` out): Sprague & Geers magnitude/phase/combined per
channel, plain and low-passed, at the residual lag that a cross-correlation
finds per window; reference-free features (KBF creep force and moment RMS,
effective creep coefficient and its conicity-free yaw form (:mod:`features.transfer`),
signal RMS and band power around the kinematic frequency) for every run. A run with no
reference gets NaN in the reference columns and ``has_reference`` False. :func:`featurize_dataset` runs it over an
ingested dataset on an engine (:mod:`pipeline.engines`), pairing runs with
their references by :mod:`pipeline.references`.

Columns: docs/contracts.md section 3. Settings: :class:`pipeline.feature_config.FeaturizeConfig`.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

from features import align, sprague_geers, windows
from pipeline.bandwidth import refuse_unsupported
from pipeline.dataset import latest_runs, read_catalogue, read_run
from pipeline.engines import Engine, SerialEngine
from pipeline.feature_config import SPEED_CHANNEL, FeaturizeConfig, kbf_channels
from pipeline.frames import ColumnFrame
from pipeline.kbf_features import kbf_window_columns
from pipeline.progress import progress
from pipeline.references import plan_references
from railsim.params import VehicleParams

log = logging.getLogger(__name__)

#: fleet-variation metadata of a simulated run (issue 10, docs/contracts.md); None for real runs
VARIANT_COLUMNS = ("vehicle_id", "damper_model", "creep_model", "track_spectrum", "variant_seed", "vehicle_params_json")
META_COLUMNS = [
    "run_id", "version", "section", "source", "vehicle", "scenario", "speed_m_s", "irregularity_scale", "pass_index",
    *VARIANT_COLUMNS, "window_start_s", "window_end_s", "window_start_m", "window_end_m", "reference_run_id", "has_reference",
    "has_kbf", "misalignment_s",
]

#: the metadata columns of a ``tabular=False`` table (besides the window geometry and the labels)
RAW_ONLY_META = ("run_id", "reference_run_id", "has_reference", "has_kbf")


@dataclass
class RunFeatures:
    """Features of one run: the table rows and the raw windows for the CNN."""

    table: pd.DataFrame
    raw: np.ndarray  # (n_windows, 2 * n_raw_channels, window_samples // raw_decimate), float32


def _lowpass(x: np.ndarray, cutoff_Hz: float, fs_Hz: float) -> np.ndarray:
    """Zero-phase low-pass that tolerates NaN (samples outside the reference's range stay NaN).

    NaN samples are filled with zero for the filter and set back to NaN after it, so only the
    windows that hold them are NaN (the S&G metric propagates NaN to its window).
    """
    bad = ~np.isfinite(x)
    if not bad.any():
        return windows.lowpass(x, fs_Hz, cutoff_Hz)
    y = windows.lowpass(np.where(bad, 0.0, x), fs_Hz, cutoff_Hz)
    y[bad] = np.nan
    return y


def featurize_run(run_df: pd.DataFrame, run_meta: Mapping[str, Any], ref_df: pd.DataFrame | None,
                  ref_meta: Mapping[str, Any] | None, cfg: FeaturizeConfig, vehicle: VehicleParams,
                  ref_delay_s: float = 0.0, tabular: bool = True,
                  channels: Iterable[str] | None = None, shared: dict | None = None) -> RunFeatures:
    """Window features of one run against its aligned dry reference (None: reference-free only).

    Parameters
    ----------
    run_df, ref_df : DataFrame
        Run tables in the docs/contracts.md run-file format, 100 Hz.
    run_meta, ref_meta : mapping
        Their run metadata (run_id, section, speed_m_s, ...).
    cfg : FeaturizeConfig
    vehicle : VehicleParams
        For the KBF model and the kinematic frequency.
    ref_delay_s : float
        Deliberate misalignment: the reference is delayed by this time (the
        paper's Fig. 7 robustness check) [s].
    tabular : bool
        False skips the S&G, statistics and KBF columns (the table then has only the
        window geometry, :data:`RAW_ONLY_META` and the label columns) for models that read
        the raw windows alone (scoring with the CNN).
    channels : iterable of str, optional
        The run channels to use (a sensor set, or what a run has). Only the columns computable from
        them are computed (:func:`pipeline.feature_config.column_channels`); the others are NaN and
        raw channels outside them are zeros. Every one of them must be in the run (a missing one is
        an error naming it). None: the configured channels the run has (the table of a dataset is
        the union of every sensor set's columns, each run filling those it can).
    shared : dict, optional
        One dict given to every call on the same run, reference, config, vehicle and channels that differ
        only in ``ref_delay_s`` (the misaligned copies): what does not depend on the delay (the bias-removed
        tables, the low-passed run channels, the statistics and KBF columns: 40 % of the default features
        stage's calls repeated them) is computed by the first call and reused, the same values.
    """
    fs = cfg.sample_rate_Hz
    win, step = cfg.window_samples, cfg.step_samples
    n = len(run_df)
    if channels is None:
        channels = [c for c in used_channels(cfg) if c in run_df.columns]
    missing = [c for c in [*channels, "time_s", "distance_m"] if c not in run_df.columns]
    if missing:
        raise ValueError(f"run {run_meta.get('run_id')}: missing channel(s) {', '.join(sorted(set(missing)))}")
    avail: set[str] | None = set(channels) | {SPEED_CHANNEL}  # speed: the metadata's, else the column's
    memo = {} if shared is None else shared
    # everything the memoised values depend on: the objects themselves (held, so an id is never reused) and
    # the values that choose columns or scale them
    inputs = ((run_df, ref_df, cfg, vehicle), (tabular, tuple(channels), run_meta.get("speed_m_s")))
    held = memo.setdefault("inputs", inputs)
    if not (all(a is b for a, b in zip(held[0], inputs[0])) and held[1] == inputs[1]):
        raise ValueError("featurize_run: `shared` was filled by a call on other inputs")
    if tabular:  # the tabular features use pandas; a light ColumnFrame (pipeline.frames) serves the raw windows only
        run_df = run_df.to_pandas() if isinstance(run_df, ColumnFrame) else run_df
        ref_df = ref_df.to_pandas() if isinstance(ref_df, ColumnFrame) else ref_df

    def usable(*chs: str) -> bool:
        return avail is None or all(c in avail for c in chs)
    if cfg.remove_run_mean:
        if "unbiased" not in memo:
            used = used_channels(cfg)
            memo["unbiased"] = (remove_sensor_bias(run_df, used),
                                _reference_without_bias(ref_df, used) if ref_df is not None else None)
        run_df, ref_df = memo["unbiased"]
    starts = windows.window_starts(n, win, step)
    nw = len(starts)
    time_s = run_df["time_s"].to_numpy(float)
    dist_m = run_df["distance_m"].to_numpy(float)
    speed = float(run_meta.get("speed_m_s") or np.nanmedian(run_df["speed_m_s"]))
    out: dict[str, Any] = {
        "window_start_s": time_s[starts] if nw else np.zeros(0),
        "window_end_s": time_s[starts + win - 1] + 1.0 / fs if nw else np.zeros(0),
        "window_start_m": dist_m[starts] if nw else np.zeros(0),
        "window_end_m": dist_m[starts + win - 1] if nw else np.zeros(0),
    }
    has_ref = ref_df is not None and nw > 0
    ref_aligned: dict[str, np.ndarray] = {}
    if has_ref:
        chans = sorted(c for c in set(cfg.sg_channels) | set(cfg.raw_channels) if usable(c))
        lacking = [c for c in chans if c not in ref_df.columns]  # their S&G columns stay NaN
        chans = [c for c in chans if c not in lacking]  # given channels: S&G needs them in the reference too
        ref_values = np.column_stack([ref_df[c].to_numpy(float) for c in chans] or [np.zeros(len(ref_df))])
        # Delaying the reference by ref_delay_s = reading it speed * delay metres behind.
        aligned = align.align_by_distance(ref_df["distance_m"].to_numpy(float), ref_values,
                                          dist_m - speed * ref_delay_s)
        ref_aligned = {c: aligned[:, i] for i, c in enumerate(chans)}

    # Sprague & Geers against the reference, plain and low-passed, at the best lag per window.
    # The residual lag is the run's misalignment, common to every channel: it is found once per
    # window on the first (broadband) S&G channel, unless shared_lag is off.
    shared_lags = None
    sg_ok = [ch for ch in cfg.sg_channels if ch in ref_aligned]
    if has_ref and cfg.shared_lag and tabular and sg_ok:
        first = sg_ok[0]  # the first usable S&G channel (the configured first one when the run has it)
        shared_lags = align.windowed_lags(ref_aligned[first], run_df[first].to_numpy(float), win, step,
                                          cfg.max_lag_samples)
    for ch in (cfg.sg_channels if tabular else []):
        variants = [("", None)] + [(f"__lp{f:g}Hz", f) for f in cfg.lowpass_Hz]
        for suffix, cutoff in variants:
            key = f"{ch}{suffix}"
            if ch in ref_aligned and has_ref:
                c = run_df[ch].to_numpy(float)
                m = ref_aligned[ch]
                if cutoff is not None:
                    if ("lowpass", ch, cutoff) not in memo:
                        memo["lowpass", ch, cutoff] = _lowpass(c, cutoff, fs)
                    c, m = memo["lowpass", ch, cutoff], _lowpass(m, cutoff, fs)
                res, _lags = align.windowed_aligned(m, c, win, step, cfg.max_lag_samples, lags=shared_lags)
                res = sprague_geers.SGResult(*(np.asarray(r)[:nw] for r in res))
            else:
                nan = np.full(nw, np.nan)
                res = sprague_geers.SGResult(nan, nan, nan)
            out[f"sg_magnitude__{key}"] = res.magnitude
            out[f"sg_phase__{key}"] = res.phase
            out[f"sg_combined__{key}"] = res.combined

    if "free" not in memo:
        memo["free"] = _reference_free(run_df, speed, cfg, vehicle, nw, usable) if tabular else ({}, False)
    free, has_kbf = memo["free"]
    out.update(free)

    meta: dict[str, Any] = {key: run_meta.get(key) for key in
                            ("run_id", "version", "section", "source", "vehicle", "scenario", "irregularity_scale",
                             "pass_index", *VARIANT_COLUMNS)}
    ref_speed = float((ref_meta or {}).get("speed_m_s") or np.nan) if has_ref else np.nan
    meta.update(speed_m_s=speed, reference_run_id=(ref_meta or {}).get("run_id", "") if has_ref else "",
                has_reference=has_ref, has_kbf=has_kbf,
                speed_ratio_to_reference=speed / ref_speed if has_ref else np.nan,
                misalignment_s=float(ref_delay_s) if has_ref else 0.0)
    if "adhesion_level" in run_df.columns and nw:
        levels = run_df["adhesion_level"].to_numpy()
        label, frac = windows.window_labels(levels, win, step)
        out["label"] = np.asarray(label[:nw]).astype("int64")
        out["label_fraction"] = np.asarray(frac[:nw], dtype=float)
        # First change of the true level under wheelset 1 (step runs: the step), for detection delays.
        change = np.flatnonzero(levels[1:] != levels[:-1])
        meta["level_change_s"] = time_s[change[0] + 1] if len(change) else np.nan
        meta["level_change_m"] = dist_m[change[0] + 1] if len(change) else np.nan
    if not tabular:  # what a raw-window model's scorer reads of the table (pipeline.window_scores), no more:
        # each further metadata column cost ~70 us of pandas a run, a third of a CNN's featurizing
        meta = {k: meta[k] for k in RAW_ONLY_META if k in meta}
    # One DataFrame constructor (column-by-column assignment cost ~20 % of a run's features).
    columns = {**{k: np.full(nw, v, dtype=object if isinstance(v, str) or v is None else None)
                  for k, v in meta.items()}, **out}
    order = [c for c in META_COLUMNS if c in columns] + [c for c in columns if c not in META_COLUMNS]
    table = pd.DataFrame({c: columns[c] for c in order})

    raw = _raw_windows(run_df, ref_aligned, len(starts), cfg, usable)
    return RunFeatures(table=table, raw=raw)


def _reference_free(run_df: pd.DataFrame, speed_m_s: float, cfg: FeaturizeConfig, vehicle: VehicleParams,
                    nw: int, usable) -> tuple[dict[str, np.ndarray], bool]:
    """The reference-free columns of :func:`featurize_run` (statistics, ratios, KBF) and ``has_kbf``."""
    fs, win, step = cfg.sample_rate_Hz, cfg.window_samples, cfg.step_samples
    free: dict[str, np.ndarray] = {}
    # Reference-free signal statistics.
    f_kin = speed_m_s / vehicle.kinematic_wavelength_m
    for ch in cfg.stat_channels:
        if not usable(ch):
            free[f"rms__{ch}"] = free[f"band_power__{ch}"] = np.full(nw, np.nan)
            continue
        x = run_df[ch].to_numpy(float)
        free[f"rms__{ch}"] = windows.window_rms(x, win, step)[:nw]
        free[f"band_power__{ch}"] = windows.band_power(x, win, step, fs, f_kin - cfg.band_halfwidth_Hz,
                                                       f_kin + cfg.band_halfwidth_Hz)[:nw]
    # Ratios of two channels' window statistics (e.g. bogie 1 over bogie 2: the front bogie meets the
    # contamination first, and a common scale factor of the vehicle or track cancels).
    for a, b in cfg.ratio_pairs:
        free[f"rms_ratio__{a}__{b}"] = free[f"rms__{a}"] / free[f"rms__{b}"]
        free[f"band_power_ratio__{a}__{b}"] = free[f"band_power__{a}"] / free[f"band_power__{b}"]

    # Kalman-Bucy creep force / moment estimates (reference-free).
    kbf_cols = kbf_window_columns(run_df, speed_m_s, cfg, vehicle, win, step, nw,
                                  skip=not usable(*kbf_channels(asdict(cfg))))
    free.update(kbf_cols)
    has_kbf = bool(kbf_cols) and np.isfinite(next(iter(kbf_cols.values()))).any()
    return free, has_kbf


def remove_sensor_bias(df: pd.DataFrame | ColumnFrame, columns: Iterable[str] | None = None
                       ) -> pd.DataFrame | ColumnFrame:
    """Subtract each sensor channel's run mean (gyro bias ~1 deg/s dwarfs a wheelset's few mrad/s).

    Sensor channels are the measured ones of docs/contracts.md: ``ws*``, ``bogie*`` and ``body_*``
    columns that are not truth-only (creep, gravitational) and not ``true_*``. On straight track
    their true mean is about zero, so the run mean estimates the bias. With ``columns``, only
    those columns (plus time, distance, speed and the level) are kept, which is much cheaper.
    A :class:`pipeline.frames.ColumnFrame` in gives one out.
    """
    truth_only = ("_creep_force_N", "_creep_moment_Nm", "_gravitational_force_N")
    keep = list(df.columns) if columns is None else [
        c for c in dict.fromkeys(["time_s", "distance_m", "speed_m_s", "adhesion_level", *columns]) if c in df]
    data = {}
    for c in keep:
        x = df[c].to_numpy()
        if c.startswith(("ws", "bogie", "body_")) and not c.endswith(truth_only):
            x = x.astype(float) - np.nanmean(x.astype(float))
        data[c] = x
    return ColumnFrame(data) if isinstance(df, ColumnFrame) else pd.DataFrame(data, copy=False)


#: references a process keeps: the scorer's reference frames (pipeline.scoring) and, as many, their bias-removed
#: copies here (a 60 s reference of the read columns is ~0.5 MB)
REFERENCES_KEPT = 16
#: the last few references with their bias removed: (the reference frame, columns, the result)
_UNBIASED_REFERENCES: list[tuple[pd.DataFrame, tuple[str, ...], pd.DataFrame]] = []


def _reference_without_bias(ref_df: pd.DataFrame, columns: Iterable[str]) -> pd.DataFrame:
    """:func:`remove_sensor_bias` of a reference, kept for the next runs against the same frame.

    A scorer featurizes the runs of a section one after the other against one reference frame
    (kept by its reader); its bias removal was the same work for each (~2 ms a run). Keyed on the
    frame's identity (held here, so the identity is not reused) and the columns: the frames a
    reader hands out are never modified in place (:func:`featurize_run` works on copies).
    """
    key = tuple(columns)
    for df, cols, out in _UNBIASED_REFERENCES:
        if df is ref_df and cols == key:
            return out
    out = remove_sensor_bias(ref_df, key)
    _UNBIASED_REFERENCES.append((ref_df, key, out))
    del _UNBIASED_REFERENCES[:-REFERENCES_KEPT]
    return out


def used_channels(cfg: FeaturizeConfig) -> list[str]:
    """Every run-file channel that :func:`featurize_run` reads with this config (the KBF's: :func:`kbf_channels`)."""
    return list(dict.fromkeys(cfg.sg_channels + cfg.stat_channels + cfg.raw_channels + list(kbf_channels(asdict(cfg)))))


def _raw_windows(run_df: pd.DataFrame, ref_aligned: Mapping[str, np.ndarray], n_windows: int,
                 cfg: FeaturizeConfig, usable=lambda ch: True) -> np.ndarray:
    """Channel-major raw windows: each raw channel, then its aligned reference (zeros without one).

    A channel that is not ``usable`` (outside the channels given to :func:`featurize_run`) is zeros.
    """
    win, step, dec = cfg.window_samples, cfg.step_samples, cfg.raw_decimate
    length = len(range(0, win, dec))
    raw = np.zeros((n_windows, 2 * len(cfg.raw_channels), length), dtype=np.float32)
    if not n_windows:
        return raw
    for i, ch in enumerate(cfg.raw_channels):
        if not usable(ch):
            continue
        raw[:, 2 * i] = windows.frames(run_df[ch].to_numpy(float), win, step)[:n_windows, ::dec]
        if ch in ref_aligned:
            raw[:, 2 * i + 1] = np.nan_to_num(windows.frames(ref_aligned[ch], win, step)[:n_windows, ::dec])
    return raw


# --------------------------------------------------------------------------- a dataset
@dataclass
class FeatureTable:
    """The feature table of many runs, its raw windows (row-aligned) and each row's run_id."""

    table: pd.DataFrame
    raw: np.ndarray
    window_run_ids: np.ndarray


@dataclass(frozen=True)
class _RunTask:
    dataset: str
    run_id: str
    ref_id: str | None
    cfg: FeaturizeConfig
    vehicle: VehicleParams


def _featurize_task(task: _RunTask) -> list[RunFeatures]:
    """Features of one run of a dataset (plus its deliberately misaligned copies)."""
    cfg, vehicle = task.cfg, task.vehicle
    run_df, run_meta = read_run(task.dataset, task.run_id)
    run_meta = {**run_meta, "run_id": task.run_id}
    ref_df = ref_meta = None
    if task.ref_id is not None:
        ref_df, ref_meta = read_run(task.dataset, task.ref_id)
        ref_meta = {**ref_meta, "run_id": task.ref_id}
    # The table is the union of every sensor set's columns: a run computes those its channels allow.
    # The misaligned copies share what does not depend on the delay (featurize_run's ``shared``).
    shared: dict = {}
    results = [featurize_run(run_df, run_meta, ref_df, ref_meta, cfg, vehicle, shared=shared)]
    if ref_df is not None and run_meta.get("pass_index") in cfg.misalign_passes:
        for delay in cfg.misalignments_s:
            results.append(featurize_run(run_df, run_meta, ref_df, ref_meta, cfg, vehicle, ref_delay_s=delay,
                                         shared=shared))
    return results


def featurize_dataset(cfg: FeaturizeConfig, dataset: str | Path, vehicle: VehicleParams,
                      engine: Engine | None = None, run_ids: Iterable[str] | None = None) -> FeatureTable:
    """Feature table of every latest run (or of ``run_ids``) in an ingested dataset.

    Rows are in run_id order whatever the engine (default: serial, in this process).
    """
    catalogue = latest_runs(read_catalogue(dataset))  # older versions of a changed file stay, unused
    if catalogue.empty:
        raise ValueError(f"dataset {dataset}: the catalogue is empty; run `adhesion ingest` first")
    jobs = plan_references(catalogue, cfg.reference)
    if run_ids is not None:
        wanted = set(run_ids)
        jobs = [j for j in jobs if j[0] in wanted]
    tasks = [_RunTask(str(dataset), rid, ref, cfg, vehicle) for rid, ref in jobs]
    done: dict[int, list[RunFeatures]] = {}
    engine = engine or SerialEngine()
    for i, res in progress(engine.map_unordered(_featurize_task, tasks), "features", total=len(tasks), unit="run"):
        done[i] = res
    results = [r for i in range(len(tasks)) for r in done[i]]
    no_ref = [rid for rid, ref in jobs if ref is None]
    if no_ref:
        log.warning("%d run(s) have no dry reference and get reference-free features only: %s",
                    len(no_ref), ", ".join(no_ref[:5]) + (" ..." if len(no_ref) > 5 else ""))
    tables = [r.table for r in results if len(r.table)]
    if not tables:
        raise ValueError(f"dataset {dataset}: no run is long enough for one {cfg.window_s} s window")
    table = refuse_unsupported(pd.concat(tables, ignore_index=True), catalogue, cfg, vehicle.kinematic_wavelength_m)
    raw = np.concatenate([r.raw for r in results if len(r.table)], axis=0)
    return FeatureTable(table=table, raw=raw, window_run_ids=table["run_id"].to_numpy(str))
