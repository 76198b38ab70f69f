"""Batch scoring, the pure core: one run in, its window scores out; one partition per task.

:func:`score_partition` featurizes a run against its reference (the same
featurizer the model was trained on), builds the model's input from its
contract (:mod:`pipeline.model_io`) and tabulates the class probabilities.
:func:`score_task` runs one partition inside a worker of an engine
(:mod:`pipeline.engines`) and writes its windows atomically; planning, resume
and the final merge are :mod:`pipeline.partitions`. Settings:
``configs/score.yaml`` (:class:`ScoreConfig`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES
from pipeline.config import CONFIG_DIR, load_config, load_vehicle
from pipeline.dataset import latest_runs, read_catalogue, read_run
from pipeline.feature_config import load_featurize_config, with_noise_densities
from pipeline.feature_table import featurize_run
from pipeline.model_io import LoadedModel, model_input
from pipeline.positions import SectionTable, apply_positions
from pipeline.references import ReferencePolicy, reference_mask, select_reference
from pipeline.sections import PROBA_COLUMNS, run_time_of
from pipeline.storage import write_parquet_atomic
from railsim.params import AdhesionLevel

DEFAULT_CONFIG = CONFIG_DIR / "score.yaml"

#: columns of windows.parquet, in order (docs/scoring.md)
WINDOW_COLUMNS = [
    "run_id", "source", "vehicle", "section", "pass_index", "run_time",
    "window_start_s", "window_end_s", "window_start_m", "window_end_m",
    "has_reference", "reference_run_id", "predicted_level", "predicted_label", "confidence",
    *PROBA_COLUMNS, "ood_score", "ood", "label",
]


@dataclass(frozen=True)
class ScoreConfig:
    """Settings of the score stage (``configs/score.yaml``)."""

    bin_length_m: float = 200.0
    runs_per_partition: int = 4
    engine: str = "local"
    n_workers: int = 2
    scheduler_timeout_s: float = 10.0
    features_config: str = "configs/features.yaml"
    vehicle_config: str = "configs/vehicles/mk3.yaml"
    sensors_config: str = "configs/sensors.yaml"
    state_window_h: float | None = 6.0
    state_half_life_h: float | None = 2.0
    timeline_period_h: float = 24.0
    sections_table: str | None = None   #: configs/sections.yaml: map-match runs that carry GNSS, not a section

    def __post_init__(self) -> None:
        if not self.bin_length_m > 0:
            raise ValueError(f"bin_length_m must be positive, got {self.bin_length_m!r}")
        if self.runs_per_partition < 1:
            raise ValueError(f"runs_per_partition must be >= 1, got {self.runs_per_partition!r}")
        if self.engine not in ("local", "dask"):
            raise ValueError(f"engine must be 'local' or 'dask', got {self.engine!r}")
        if self.n_workers < 1:
            raise ValueError(f"n_workers must be >= 1, got {self.n_workers!r}")
        if not self.scheduler_timeout_s > 0:
            raise ValueError("scheduler_timeout_s must be positive")
        for name in ("state_window_h", "state_half_life_h"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be positive or null, got {v!r}")
        if self.state_window_h is not None and self.state_half_life_h is not None \
                and self.state_window_h / self.state_half_life_h > 1000:
            raise ValueError("state_window_h / state_half_life_h must be <= 1000 (the weights would underflow)")
        if not self.timeline_period_h > 0:
            raise ValueError(f"timeline_period_h must be positive, got {self.timeline_period_h!r}")

    def state_keywords(self) -> dict[str, float | None]:
        """The :class:`pipeline.sections.SectionAccumulator` keywords of this config (without ``as_of``)."""
        return {"state_window_h": self.state_window_h, "state_half_life_h": self.state_half_life_h,
                "timeline_period_h": self.timeline_period_h}


def load_score_config(path: str | Path = DEFAULT_CONFIG) -> ScoreConfig:
    """The score stage config from YAML (unknown keys are an error naming the key)."""
    return load_config(ScoreConfig, path)


def _split_features(result: Any) -> tuple[pd.DataFrame, np.ndarray | None]:
    if hasattr(result, "table"):
        return result.table, getattr(result, "raw", None)
    table, raw = result
    return table, raw


def score_partition(run_df: pd.DataFrame, run_meta: Mapping[str, Any],
                    ref: tuple[pd.DataFrame, Mapping[str, Any]] | None, model: Any, cfg: ScoreConfig,
                    featurize_fn: Callable, report: dict | None = None) -> pd.DataFrame:
    """Window scores of one run: featurize against its reference, predict, tabulate.

    Parameters
    ----------
    run_df : DataFrame
        The run in the docs/contracts.md run-file format (100 Hz).
    run_meta : mapping
        Its metadata (run_id, source, vehicle, section, pass_index, ...).
    ref : (DataFrame, mapping) or None
        The section's dry reference run and its metadata; None scores with the
        reference-free features only (rows get ``has_reference`` False).
    model : LoadedModel
        ``predict_proba``, ``classes_`` (adhesion levels 0-3) and ``input``, the model's
        input contract (:class:`pipeline.model_io.ModelInput`).
    cfg : ScoreConfig
    featurize_fn : callable
        ``featurize_fn(run_df, run_meta, ref_df, ref_meta)`` returning the
        feature table and raw windows (``pipeline.feature_table.featurize_run`` with
        its config and vehicle bound).
    report : dict, optional
        Filled with ``missing_inputs``: the model's input columns that are NaN in every window
        of the run for a reason other than a missing reference (e.g. the KBF columns of a run
        whose logger lacks the wheelset sensors), so the summary can flag them.

    Returns
    -------
    DataFrame
        One row per window with the columns :data:`WINDOW_COLUMNS`.
    """
    run_id = str(run_meta.get("run_id"))
    ref_df, ref_meta = ref if ref is not None else (None, None)
    try:
        features, raw = _split_features(featurize_fn(run_df, run_meta, ref_df, ref_meta))
    except KeyError as exc:
        raise ValueError(f"run {run_id}: missing channel {exc}") from None
    n = len(features)
    out = pd.DataFrame({
        "run_id": np.full(n, run_id, dtype=object),
        "source": str(run_meta.get("source", "")),
        "vehicle": str(run_meta.get("vehicle", "")),
        "section": str(run_meta.get("section", "") or ""),
        "pass_index": _int_or(run_meta.get("pass_index"), -1),
        "run_time": run_time_of(run_meta),
    })
    for c in ("window_start_s", "window_end_s", "window_start_m", "window_end_m"):
        out[c] = features[c].to_numpy(float) if n else np.zeros(0)
    if "matched_section" in run_df and n:  # a map-matched run (pipeline.positions): the section of each window
        centre_s = 0.5 * (out["window_start_s"].to_numpy(float) + out["window_end_s"].to_numpy(float))
        t = run_df["time_s"].to_numpy(float)
        sec = run_df["matched_section"].to_numpy(object)[np.clip(np.searchsorted(t, centre_s), 0, len(t) - 1)]
        out["section"] = np.where(sec != "", sec, out["section"].to_numpy(object))
    has_ref = features["has_reference"].to_numpy(bool) if "has_reference" in features else np.full(n, ref is not None)
    out["has_reference"] = has_ref
    out["reference_run_id"] = (features["reference_run_id"].astype(str).to_numpy() if "reference_run_id" in features
                               else np.full(n, str((ref_meta or {}).get("run_id", "")), dtype=object))
    proba = np.zeros((n, len(LEVEL_NAMES)))
    ood_score, ood = np.full(n, np.nan), np.zeros(n, dtype=bool)  # NaN / False: the model has no detector
    if n:
        X = model_input(model.input, features, raw)
        if report is not None:
            report["missing_inputs"] = missing_inputs(X, has_reference=bool(has_ref.any()))
        p = np.asarray(model.predict_proba(X), dtype=float)
        flags = model.ood_scores(X) if hasattr(model, "ood_scores") else None  # models/ood.py
        if flags is not None:
            ood_score, ood = flags
        classes = [int(c) for c in getattr(model, "classes_", range(p.shape[1]))]
        for j, c in enumerate(classes):
            if not 0 <= c < len(LEVEL_NAMES):
                raise ValueError(f"model class {c} is not an adhesion level 0-3")
            proba[:, c] = p[:, j]
    level = proba.argmax(axis=1).astype("int8")
    out["predicted_level"] = level
    out["predicted_label"] = [AdhesionLevel(int(v)).label for v in level]
    out["confidence"] = proba.max(axis=1) if n else np.zeros(0)
    for j, col in enumerate(PROBA_COLUMNS):
        out[col] = proba[:, j]
    out["ood_score"], out["ood"] = ood_score, ood
    label = features["label"].to_numpy(float) if "label" in features else np.full(n, np.nan)
    out["label"] = np.where(np.isfinite(label), label, -1).astype("int8")  # -1: unlabelled
    return out[WINDOW_COLUMNS]


#: feature columns that are NaN by design when a run has no dry reference (flagged as reference-free instead)
_REFERENCE_COLUMNS = ("sg_", "speed_ratio_to_reference")


def missing_inputs(X: Any, has_reference: bool) -> list[str]:
    """Columns of a feature-table input that hold no finite value at all (reference columns aside when
    the run has no reference); raw-window inputs have none."""
    if not isinstance(X, pd.DataFrame):
        return []
    empty = [str(c) for c in X.columns if not np.isfinite(pd.to_numeric(X[c], errors="coerce")).any()]
    return empty if has_reference else [c for c in empty if not c.startswith(_REFERENCE_COLUMNS)]


def _int_or(value: Any, default: int) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return default
    return int(f) if np.isfinite(f) else default


class DatasetSource:
    """Runs and references from ingested datasets (``pipeline.dataset``), for workers.

    Picklable (paths only); the catalogues are read lazily once per process. With a
    section table (:mod:`pipeline.positions`), a run or reference that carries GNSS
    fixes but no section id gets its matched section and its chainage as
    ``distance_m``, so the reference is the dry run of the same stretch, whichever run
    it came from; runs with a section id are read exactly as without a table.
    """

    def __init__(self, dataset: str | Path, references: str | Path | None = None, reference_policy: Any = None,
                 positions: SectionTable | None = None):
        self.dataset = str(dataset)
        self.references = str(references or dataset)
        self.reference_policy = reference_policy
        self.positions = positions

    def catalogue(self) -> pd.DataFrame:
        """The runs to score: the latest version of every run in the dataset."""
        return _latest(self.dataset)

    @functools.cached_property
    def _ref_catalogue(self) -> pd.DataFrame:
        cat = _latest(self.references)
        if self.positions is None or cat.empty:
            return cat
        cat = cat.copy()
        section = cat["section"].astype(object) if "section" in cat else pd.Series(None, index=cat.index, dtype=object)
        todo = reference_mask(cat) & ~section.map(lambda v: isinstance(v, str) and v != "").to_numpy(bool)
        for i in map(int, todo.nonzero()[0]):  # dry runs without a section id: their matched section
            section.iloc[i] = self.read_reference(str(cat["run_id"].iloc[i]))[1].get("section")
        cat["section"] = section
        return cat

    @functools.cached_property
    def _run_rows(self) -> pd.DataFrame:
        return read_catalogue(self.dataset)

    @functools.cached_property
    def _reference_rows(self) -> pd.DataFrame:
        return read_catalogue(self.references)

    def read_run(self, run_id: str) -> tuple[pd.DataFrame, dict]:
        df, meta = read_run(self.dataset, run_id, catalogue=self._run_rows)
        return apply_positions(df, {**meta, "run_id": run_id}, self.positions)

    def reference_id(self, run_meta: Mapping[str, Any]) -> str | None:
        policy = self.reference_policy or ReferencePolicy()
        return select_reference(self._ref_catalogue, run_meta, exclude_run_id=run_meta.get("run_id"), policy=policy)

    def read_reference(self, ref_id: str) -> tuple[pd.DataFrame, dict]:
        df, meta = read_run(self.references, ref_id, catalogue=self._reference_rows)
        return apply_positions(df, {**meta, "run_id": ref_id}, self.positions)

    def __getstate__(self):  # paths only: each worker reads the catalogues once itself
        return {k: v for k, v in self.__dict__.items() if k not in _CACHED}


_CACHED = ("_ref_catalogue", "_run_rows", "_reference_rows")
_REFERENCES_KEPT = 4  #: references a worker keeps in memory (a 60 s reference is ~6,000 rows)


def _latest(dataset: str) -> pd.DataFrame:
    return latest_runs(read_catalogue(dataset))


@dataclass(frozen=True)
class ScoreTask:
    """One partition: which runs, where its output goes, and how to score them."""

    index: int
    run_ids: tuple[str, ...]
    out_path: str
    source: Any
    model: Any              # a model object, or a local model folder (loaded once per process)
    cfg: ScoreConfig
    featurize_fn: Callable


@functools.lru_cache(maxsize=2)
def load_model_cached(model_dir: str) -> LoadedModel:
    """A model folder loaded once per process (workers score many partitions with one model)."""
    return LoadedModel.load(model_dir)


def score_task(task: ScoreTask) -> dict[str, Any]:
    """Score one partition and write its windows atomically to ``task.out_path``.

    Returns a small summary (runs, windows, track length) that is also stored in
    the partition file's metadata, so a resumed run can count skipped partitions.
    """
    model = load_model_cached(task.model) if isinstance(task.model, (str, Path)) else task.model
    frames, track_m, no_ref, missing = [], 0.0, [], {}
    ref_cache: dict[str, tuple] = {}
    for run_id in task.run_ids:
        run_df, meta = task.source.read_run(run_id)
        ref_id = task.source.reference_id(meta)
        ref = None
        if ref_id is not None:
            if ref_id not in ref_cache:
                # runs are sorted by section; a section has one reference per speed band: keep a few
                if len(ref_cache) >= _REFERENCES_KEPT:
                    ref_cache.pop(next(iter(ref_cache)))
                ref_cache[ref_id] = task.source.read_reference(ref_id)
            ref = ref_cache[ref_id]
        else:
            no_ref.append(run_id)
        report: dict = {}
        frames.append(score_partition(run_df, meta, ref, model, task.cfg, task.featurize_fn, report=report))
        if report.get("missing_inputs"):
            missing[run_id] = report["missing_inputs"]
        if "distance_m" in run_df and len(run_df):
            d = run_df["distance_m"].to_numpy(float)
            track_m += float(np.nanmax(d) - np.nanmin(d))
    windows = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=WINDOW_COLUMNS)
    summary = {"index": task.index, "runs": len(task.run_ids), "windows": int(len(windows)),
               "track_m": track_m, "runs_without_reference": no_ref, "runs_with_missing_inputs": missing}
    write_parquet_atomic(windows, task.out_path, metadata={"partition": summary})
    return summary


def default_featurize_fn(features_config: str | Path, vehicle_config: str | Path,
                         sensors_config: str | Path, tabular: bool = True,
                         channels: tuple[str, ...] | None = None) -> Callable:
    """``pipeline.feature_table.featurize_run`` with its configs and vehicle bound (picklable).

    ``tabular=False`` builds only the raw windows (and window geometry): enough for a
    raw-window model such as the CNN, at a fraction of the cost. ``channels``: the model's
    (its manifest's), so only the columns it reads are computed (None: what each run has).
    """
    return functools.partial(_featurize_with_configs, str(features_config), str(vehicle_config), str(sensors_config),
                             tabular=tabular, channels=channels)


@functools.lru_cache(maxsize=4)
def load_featurizer_configs(features_config: str, vehicle_config: str, sensors_config: str):
    """(FeaturizeConfig with the sensor noise densities filled in, VehicleParams), as the features stage."""
    fcfg = with_noise_densities(load_featurize_config(features_config), sensors_config)
    return fcfg, load_vehicle(vehicle_config)


def _featurize_with_configs(features_config: str, vehicle_config: str, sensors_config: str,
                            run_df, run_meta, ref_df, ref_meta, tabular: bool = True,
                            channels: tuple[str, ...] | None = None):
    fcfg, vehicle = load_featurizer_configs(features_config, vehicle_config, sensors_config)
    return featurize_run(run_df, run_meta, ref_df, ref_meta, fcfg, vehicle, tabular=tabular, channels=channels)
