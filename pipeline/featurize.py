"""Stage ``features``: the window feature table.

Inputs: an ingested dataset (``--dataset DIR``, docs/contracts.md section 2) and
``configs/features.yaml``. Outputs: ``--out FILE`` (Parquet, one row per run and
window, docs/contracts.md section 3) and ``--raw-out FILE`` (``.npz`` of the raw
window channels beside the aligned reference, for the CNN; no pickles).

Each run is compared with a dry reference run of the same section at the
nearest speed (never itself, :func:`select_reference`): Sprague & Geers
magnitude/phase/combined per channel, plain and low-passed, at the residual
lag that a cross-correlation finds per window. Reference-free features (KBF
creep force and moment RMS, effective creep coefficient, signal RMS and band
power around the kinematic frequency) are computed for every run; a run with
no reference gets NaN in the reference columns and ``has_reference`` False.
"""

from __future__ import annotations

import argparse
import logging
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

from pipeline.bandwidth import refuse_unsupported
from pipeline.config import CONFIG_DIR, load_config, load_vehicle
from railsim.params import AdhesionLevel, VehicleParams

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "features.yaml"
REFERENCE_SCENARIO = "constant_dry"
META_COLUMNS = [
    "run_id", "section", "source", "vehicle", "scenario", "speed_m_s", "irregularity_scale", "pass_index",
    "window_start_s", "window_end_s", "window_start_m", "window_end_m", "reference_run_id", "has_reference",
    "has_kbf", "misalignment_s",
]


@dataclass(frozen=True)
class ReferencePolicy:
    """How a dry reference run is chosen for a run (same section always)."""

    max_speed_difference: float = 0.10
    same_irregularity_scale: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_speed_difference < 1.0:
            raise ValueError(f"max_speed_difference must be in [0, 1), got {self.max_speed_difference!r}")


@dataclass(frozen=True)
class FeaturizeConfig:
    """Settings of the features stage (``configs/features.yaml``)."""

    window_s: float = 5.0
    step_s: float = 1.0
    sample_rate_Hz: float = 100.0
    max_lag_s: float = 0.5
    sg_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    lowpass_Hz: list[float] = field(default_factory=lambda: [2.0])
    stat_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    band_halfwidth_Hz: float = 1.0
    kbf_sensor_set: str = "full"
    kbf_wheelsets: list[int] = field(default_factory=lambda: [1, 2])
    raw_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    raw_decimate: int = 2
    accelerometer_offset_m: float = 1.0
    kbf_q_diag: list[float] = field(default_factory=list)
    kbf_r_source: str = "paper"
    noise_density: dict[str, float] = field(default_factory=dict)
    remove_run_mean: bool = True
    shared_lag: bool = True
    misalignments_s: list[float] = field(default_factory=list)
    misalign_passes: list[int] = field(default_factory=lambda: [2])
    reference: ReferencePolicy = field(default_factory=ReferencePolicy)

    def __post_init__(self) -> None:
        if self.window_s <= 0 or self.step_s <= 0 or self.sample_rate_Hz <= 0:
            raise ValueError("window_s, step_s and sample_rate_Hz must be positive")
        if self.step_s > self.window_s:
            raise ValueError(f"step_s ({self.step_s}) larger than window_s ({self.window_s}) leaves gaps")
        if self.kbf_sensor_set not in ("full", "reduced"):
            raise ValueError(f"kbf_sensor_set must be 'full' or 'reduced', got {self.kbf_sensor_set!r}")
        if any(k not in (1, 2) for k in self.kbf_wheelsets):
            raise ValueError("kbf_wheelsets: the half-vehicle estimator covers wheelsets 1 and 2 only")
        if self.raw_decimate < 1:
            raise ValueError("raw_decimate must be >= 1")
        if self.kbf_q_diag and len(self.kbf_q_diag) != 18:
            raise ValueError(f"kbf_q_diag must hold the 18 diagonal entries of Q, got {len(self.kbf_q_diag)}")
        if self.kbf_r_source not in ("paper", "sensors"):
            raise ValueError(f"kbf_r_source must be 'paper' (eq. 15) or 'sensors' (noise densities), "
                             f"got {self.kbf_r_source!r}")

    @property
    def window_samples(self) -> int:
        return int(round(self.window_s * self.sample_rate_Hz))

    @property
    def step_samples(self) -> int:
        return int(round(self.step_s * self.sample_rate_Hz))

    @property
    def max_lag_samples(self) -> int:
        return int(round(self.max_lag_s * self.sample_rate_Hz))


def load_featurize_config(path: str | Path = DEFAULT_CONFIG) -> FeaturizeConfig:
    """The features stage config from YAML (unknown keys are an error naming the key)."""
    return load_config(FeaturizeConfig, path)


def with_noise_densities(cfg: FeaturizeConfig, sensors_path: str | Path) -> FeaturizeConfig:
    """``cfg`` with the noise density of each sensor kind from ``configs/sensors.yaml`` filled in."""
    import dataclasses

    from pipeline.config import read_yaml

    if cfg.kbf_r_source != "sensors" or cfg.noise_density:
        return cfg
    data = read_yaml(sensors_path)
    try:
        dens = {kind: float(spec["noise_density"]) for kind, spec in data.items() if isinstance(spec, dict)}
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{sensors_path}: every sensor kind needs a numeric noise_density ({exc})") from None
    return dataclasses.replace(cfg, noise_density=dens)


# --------------------------------------------------------------------------- references
def reference_mask(catalogue: pd.DataFrame) -> np.ndarray:
    """Runs that may serve as a dry reference: constant-dry simulated runs, or runs flagged ``dry_reference``."""
    mask = np.zeros(len(catalogue), dtype=bool)
    if "scenario" in catalogue:
        scen = catalogue["scenario"].astype(object)
        has = scen.notna().to_numpy() & (scen.astype(str) != "").to_numpy()
        mask |= has & (scen.astype(str) == REFERENCE_SCENARIO).to_numpy()
    else:
        has = np.zeros(len(catalogue), dtype=bool)
    if "dry_reference" in catalogue:
        flag = catalogue["dry_reference"].astype("boolean").fillna(False).to_numpy(dtype=bool)
        mask |= ~has & flag
    return mask


def select_reference(catalogue: pd.DataFrame, run_row: Mapping[str, Any],
                     exclude_run_id: str | None = None, policy: ReferencePolicy = ReferencePolicy()) -> str | None:
    """The run_id of the dry reference for ``run_row``, or None.

    Candidates: reference-eligible runs (:func:`reference_mask`) of the same
    section, optionally the same irregularity scale, never the run itself, with a
    speed within ``policy.max_speed_difference`` (relative). Among them the nearest
    speed wins, then the lowest ``pass_index`` (the dedicated reference pass), then
    the run_id.
    """
    run_id = run_row.get("run_id")
    exclude = {run_id, exclude_run_id} - {None}
    section = run_row.get("section")
    speed = float(run_row.get("speed_m_s", np.nan))
    if section is None or (isinstance(section, float) and np.isnan(section)) or catalogue.empty \
            or not np.isfinite(speed):
        return None
    mask = reference_mask(catalogue)
    ids = catalogue["run_id"].to_numpy(dtype=object)
    mask &= (catalogue["section"].to_numpy(dtype=object) == section) & ~np.isin(ids, list(exclude))
    scale = run_row.get("irregularity_scale")
    if policy.same_irregularity_scale and "irregularity_scale" in catalogue and scale is not None \
            and not pd.isna(scale):
        mask &= np.isclose(catalogue["irregularity_scale"].to_numpy(dtype=float), float(scale))
    rel = np.abs(catalogue["speed_m_s"].to_numpy(dtype=float) - speed) / speed
    mask &= rel <= policy.max_speed_difference + 1e-12
    if not mask.any():
        return None
    passes = (catalogue["pass_index"].fillna(0).to_numpy(dtype=float) if "pass_index" in catalogue
              else np.zeros(len(catalogue)))
    idx = np.flatnonzero(mask)
    best = min(idx, key=lambda i: (rel[i], passes[i], str(ids[i])))
    return str(ids[best])


# --------------------------------------------------------------------------- one run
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
    from features.windows import lowpass

    bad = ~np.isfinite(x)
    if not bad.any():
        return lowpass(x, fs_Hz, cutoff_Hz)
    y = lowpass(np.where(bad, 0.0, x), fs_Hz, cutoff_Hz)
    y[bad] = np.nan
    return y


def featurize_run(run_df: pd.DataFrame, run_meta: Mapping[str, Any], ref_df: pd.DataFrame | None,
                  ref_meta: Mapping[str, Any] | None, cfg: FeaturizeConfig, vehicle: VehicleParams,
                  ref_delay_s: float = 0.0, tabular: bool = True) -> RunFeatures:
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
        window geometry, ids, reference and label columns) for models that read the
        raw windows alone (scoring with the CNN).
    """
    from features import align, sprague_geers, windows

    fs = cfg.sample_rate_Hz
    win, step = cfg.window_samples, cfg.step_samples
    n = len(run_df)
    missing = [c for c in cfg.sg_channels + cfg.stat_channels + cfg.raw_channels + ["time_s", "distance_m"]
               if c not in run_df.columns]
    if missing:
        raise ValueError(f"run {run_meta.get('run_id')}: missing channel(s) {', '.join(sorted(set(missing)))}")
    if cfg.remove_run_mean:
        used = used_channels(cfg, vehicle)
        run_df = remove_sensor_bias(run_df, used)
        ref_df = remove_sensor_bias(ref_df, used) if ref_df is not None else None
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
        chans = sorted(set(cfg.sg_channels) | set(cfg.raw_channels))
        lacking = [c for c in chans if c not in ref_df.columns]
        if lacking:
            raise ValueError(f"reference {ref_meta.get('run_id') if ref_meta else '?'}: missing channel(s) "
                             f"{', '.join(lacking)}")
        ref_values = np.column_stack([ref_df[c].to_numpy(float) for c in chans])
        # Delaying the reference by ref_delay_s = reading it speed * delay metres behind.
        aligned = align.align_by_distance(ref_df["distance_m"].to_numpy(float), ref_values,
                                          dist_m - speed * ref_delay_s)
        ref_aligned = {c: aligned[:, i] for i, c in enumerate(chans)}

    # Sprague & Geers against the reference, plain and low-passed, at the best lag per window.
    # The residual lag is the run's misalignment, common to every channel: it is found once per
    # window on the first (broadband) S&G channel, unless shared_lag is off.
    shared_lags = None
    if has_ref and cfg.shared_lag and tabular:
        first = cfg.sg_channels[0]
        shared_lags = align.windowed_lags(ref_aligned[first], run_df[first].to_numpy(float), win, step,
                                          cfg.max_lag_samples)
    for ch in (cfg.sg_channels if tabular else []):
        variants = [("", None)] + [(f"__lp{f:g}Hz", f) for f in cfg.lowpass_Hz]
        for suffix, cutoff in variants:
            key = f"{ch}{suffix}"
            if has_ref:
                c = run_df[ch].to_numpy(float)
                m = ref_aligned[ch]
                if cutoff is not None:
                    c, m = _lowpass(c, cutoff, fs), _lowpass(m, cutoff, fs)
                res, _lags = align.windowed_aligned(m, c, win, step, cfg.max_lag_samples, lags=shared_lags)
                res = sprague_geers.SGResult(*(np.asarray(r)[:nw] for r in res))
            else:
                nan = np.full(nw, np.nan)
                res = sprague_geers.SGResult(nan, nan, nan)
            out[f"sg_magnitude__{key}"] = res.magnitude
            out[f"sg_phase__{key}"] = res.phase
            out[f"sg_combined__{key}"] = res.combined

    # Reference-free signal statistics.
    f_kin = speed / vehicle.kinematic_wavelength_m
    for ch in (cfg.stat_channels if tabular else []):
        x = run_df[ch].to_numpy(float)
        out[f"rms__{ch}"] = windows.window_rms(x, win, step)[:nw]
        out[f"band_power__{ch}"] = windows.band_power(x, win, step, fs, f_kin - cfg.band_halfwidth_Hz,
                                                      f_kin + cfg.band_halfwidth_Hz)[:nw]

    # Kalman-Bucy creep force / moment estimates (reference-free).
    kbf_cols = _kbf_features(run_df, speed, cfg, vehicle, win, step, nw) if tabular else {}
    out.update(kbf_cols)
    has_kbf = bool(kbf_cols) and np.isfinite(next(iter(kbf_cols.values()))).any()

    meta: dict[str, Any] = {key: run_meta.get(key) for key in
                            ("run_id", "section", "source", "vehicle", "scenario", "irregularity_scale", "pass_index")}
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
    # One DataFrame constructor (column-by-column assignment cost ~20 % of a run's features).
    columns = {**{k: np.full(nw, v, dtype=object if isinstance(v, str) or v is None else None)
                  for k, v in meta.items()}, **out}
    order = [c for c in META_COLUMNS if c in columns] + [c for c in columns if c not in META_COLUMNS]
    table = pd.DataFrame({c: columns[c] for c in order})

    raw = _raw_windows(run_df, ref_aligned, len(starts), cfg)
    return RunFeatures(table=table, raw=raw)


def remove_sensor_bias(df: pd.DataFrame, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """Subtract each sensor channel's run mean (gyro bias ~1 deg/s dwarfs a wheelset's few mrad/s).

    Sensor channels are the measured ones of docs/contracts.md: ``ws*``, ``bogie*`` and ``body_*``
    columns that are not truth-only (creep, gravitational) and not ``true_*``. On straight track
    their true mean is about zero, so the run mean estimates the bias. With ``columns``, only
    those columns (plus time, distance, speed and the level) are kept, which is much cheaper.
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
    return pd.DataFrame(data, copy=False)


def used_channels(cfg: FeaturizeConfig, vehicle: VehicleParams) -> list[str]:
    """Every run-file channel that :func:`featurize_run` reads with this config."""
    kbf = list(_estimator_model(vehicle, cfg).measurement_names)
    ws = [f"ws{k}_{q}" for k in cfg.kbf_wheelsets for q in ("lateral_disp_m", "yaw_rate_rad_s")]
    return list(dict.fromkeys(cfg.sg_channels + cfg.stat_channels + cfg.raw_channels + kbf + ws))


def _raw_windows(run_df: pd.DataFrame, ref_aligned: Mapping[str, np.ndarray], n_windows: int,
                 cfg: FeaturizeConfig) -> np.ndarray:
    """Channel-major raw windows: each raw channel, then its aligned reference (zeros without one)."""
    from features.windows import frames

    win, step, dec = cfg.window_samples, cfg.step_samples, cfg.raw_decimate
    length = len(range(0, win, dec))
    raw = np.zeros((n_windows, 2 * len(cfg.raw_channels), length), dtype=np.float32)
    if not n_windows:
        return raw
    for i, ch in enumerate(cfg.raw_channels):
        raw[:, 2 * i] = frames(run_df[ch].to_numpy(float), win, step)[:n_windows, ::dec]
        if ch in ref_aligned:
            raw[:, 2 * i + 1] = np.nan_to_num(frames(ref_aligned[ch], win, step)[:n_windows, ::dec])
    return raw


def _kbf_features(run_df: pd.DataFrame, speed_m_s: float, cfg: FeaturizeConfig, vehicle: VehicleParams,
                  win: int, step: int, nw: int) -> dict[str, np.ndarray]:
    from features import kbf, windows

    model = _estimator_model(vehicle, cfg)
    names = list(model.measurement_names)
    cols: dict[str, np.ndarray] = {}
    if any(n not in run_df.columns for n in names):
        for k in cfg.kbf_wheelsets:
            cols[f"kbf_F_rms__ws{k}_N"] = np.full(nw, np.nan)
            cols[f"kbf_M_rms__ws{k}_Nm"] = np.full(nw, np.nan)
            cols[f"creep_coeff_eff__ws{k}_N"] = np.full(nw, np.nan)
        return cols
    Y = np.column_stack([run_df[n].to_numpy(float) for n in names])
    est = kbf.forces_from_states(_steady_state_filter(model, 1.0 / cfg.sample_rate_Hz).run(Y))
    for k in cfg.kbf_wheelsets:
        F = est[f"ws{k}_F_N"]
        M = est[f"ws{k}_M_Nm"]
        cols[f"kbf_F_rms__ws{k}_N"] = windows.window_rms(F, win, step)[:nw]
        cols[f"kbf_M_rms__ws{k}_Nm"] = windows.window_rms(M, win, step)[:nw]
        cols[f"creep_coeff_eff__ws{k}_N"] = windows.creep_coefficient(
            M, run_df[f"ws{k}_lateral_disp_m"].to_numpy(float), run_df[f"ws{k}_yaw_rate_rad_s"].to_numpy(float),
            speed_m_s, win, step, conicity=vehicle.conicity, wheel_radius_m=vehicle.wheel_radius_m,
            contact_semi_distance_m=vehicle.contact_semi_distance_m)[:nw]
    return cols


def _estimator_model(vehicle: VehicleParams, cfg: FeaturizeConfig):
    """The KBF half-vehicle model for the configured sensor set (cached per process)."""
    key = (vehicle, cfg.kbf_sensor_set, tuple(cfg.kbf_q_diag), cfg.kbf_r_source, tuple(sorted(cfg.noise_density.items())))
    model = _MODEL_CACHE.get(key)
    if model is None:
        from features import kbf_model

        names = kbf_model.FULL_MEASUREMENTS if cfg.kbf_sensor_set == "full" else kbf_model.REDUCED_MEASUREMENTS
        q_diag = list(cfg.kbf_q_diag) or None
        if cfg.kbf_r_source == "sensors":
            if not cfg.noise_density:
                raise ValueError("kbf_r_source 'sensors' needs the sensor noise densities (configs/sensors.yaml)")
            r_diag = kbf_model.r_diag_from_noise_density(names, cfg.noise_density)
        else:
            r_diag = None if cfg.kbf_sensor_set == "full" else kbf_model.REDUCED_R_DIAG
        model = kbf_model.build_model(vehicle, names, q_diag=q_diag, r_diag=r_diag,
                                      accelerometer_offset_m=cfg.accelerometer_offset_m)
        _MODEL_CACHE[key] = model
    return model


_MODEL_CACHE: dict = {}
_FILTER_CACHE: dict = {}


def _steady_state_filter(model, dt_s: float):
    """The sampled steady-state KBF of ``model``, cached.

    The estimator model does not depend on speed (creep forces are states), so the
    discretisation and the DARE (about 0.5 s) are done once per process, not per run.
    """
    key = (id(model), dt_s)
    filt = _FILTER_CACHE.get(key)
    if filt is None:
        from features import kbf

        filt = _FILTER_CACHE[key] = kbf.sampled_filter(model, dt_s)
    return filt


# --------------------------------------------------------------------------- the stage
@dataclass
class FeatureTable:
    table: pd.DataFrame
    raw: np.ndarray
    window_run_ids: np.ndarray


def _featurize_task(args) -> list[RunFeatures]:
    dataset, run_id, ref_id, cfg, vehicle = args
    from pipeline.dataset import read_run

    run_df, run_meta = read_run(dataset, run_id)
    run_meta = {**run_meta, "run_id": run_id}
    ref_df = ref_meta = None
    if ref_id is not None:
        ref_df, ref_meta = read_run(dataset, ref_id)
        ref_meta = {**ref_meta, "run_id": ref_id}
    results = [featurize_run(run_df, run_meta, ref_df, ref_meta, cfg, vehicle)]
    if ref_df is not None and run_meta.get("pass_index") in cfg.misalign_passes:
        for delay in cfg.misalignments_s:
            results.append(featurize_run(run_df, run_meta, ref_df, ref_meta, cfg, vehicle, ref_delay_s=delay))
    return results


def plan(catalogue: pd.DataFrame, cfg: FeaturizeConfig) -> list[tuple[str, str | None]]:
    """(run_id, reference run_id or None) for every run of the catalogue, in a stable order."""
    rows = catalogue.sort_values("run_id").to_dict("records")
    references = catalogue[reference_mask(catalogue)]  # once, not per run
    return [(str(r["run_id"]), select_reference(references, r, policy=cfg.reference)) for r in rows]


def run(cfg: FeaturizeConfig, dataset: str | Path, vehicle: VehicleParams, workers: int = 1,
        run_ids: Iterable[str] | None = None) -> FeatureTable:
    """Feature table of every run (or ``run_ids``) in an ingested dataset."""
    from pipeline.dataset import read_catalogue
    from pipeline.progress import progress

    catalogue = read_catalogue(dataset)
    if "is_latest" in catalogue:
        catalogue = catalogue[catalogue["is_latest"].astype(bool)]  # older versions of a changed file stay, unused
    if catalogue.empty:
        raise ValueError(f"dataset {dataset}: the catalogue is empty; run `adhesion ingest` first")
    jobs = plan(catalogue, cfg)
    if run_ids is not None:
        wanted = set(run_ids)
        jobs = [j for j in jobs if j[0] in wanted]
    tasks = [(str(dataset), rid, ref, cfg, vehicle) for rid, ref in jobs]
    results: list[RunFeatures] = []
    if workers > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for res in progress(pool.map(_featurize_task, tasks, chunksize=4), "features", total=len(tasks), unit="run"):
                results.extend(res)
    else:
        for t in progress(tasks, "features", total=len(tasks), unit="run"):
            results.extend(_featurize_task(t))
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


def write_outputs(result: FeatureTable, out: Path, raw_out: Path | None, cfg: FeaturizeConfig) -> None:
    from pipeline.storage import atomic_path, code_version, write_parquet_atomic

    write_parquet_atomic(result.table, out, metadata={"stage": "features", "config": asdict(cfg),
                                                      "code_version": code_version()})
    if raw_out is not None:
        with atomic_path(raw_out, suffix=".npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, raw=result.raw, run_id=result.window_run_ids.astype("U"),
                         channels=np.array([f"{p}{c}" for c in cfg.raw_channels for p in ("", "ref:")]))


def load_raw_windows(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(raw windows, run_id per window) from ``--raw-out``; never unpickles."""
    with np.load(path, allow_pickle=False) as data:
        return data["raw"], data["run_id"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="ingested dataset folder")
    p.add_argument("--out", required=True, type=Path, help="feature table to write (.parquet)")
    p.add_argument("--raw-out", type=Path, default=None, help="raw windows for the CNN (.npz)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="features config (default: %(default)s)")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle parameters YAML (default: configs/vehicles/mk3.yaml)")
    p.add_argument("--sensors", type=Path, default=CONFIG_DIR / "sensors.yaml",
                   help="sensor noise densities for the KBF's R when kbf_r_source is 'sensors' (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="processes (default: %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    cfg = with_noise_densities(load_featurize_config(args.config), args.sensors)
    vehicle = load_vehicle(args.vehicle) if args.vehicle else load_vehicle()
    result = run(cfg, args.dataset, vehicle, workers=args.workers)
    write_outputs(result, args.out, args.raw_out, cfg)
    t = result.table
    print(f"features: {len(t)} windows from {t['run_id'].nunique()} runs "
          f"({int((~t['has_reference']).sum())} windows without reference) -> {args.out}")
    return 0
