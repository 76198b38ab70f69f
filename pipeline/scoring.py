"""Batch scoring: one partition per task, its runs read, featurized and predicted together.

The pure per-run core (:func:`score_partition`, :func:`score_runs`) is
:mod:`pipeline.window_scores`, re-exported here. :class:`DatasetSource` reads runs
and their references for workers (only the columns the featurizer reads; catalogues
and references kept per process). :func:`score_task` runs one partition inside a worker of an engine
(:mod:`pipeline.engines`) and writes its windows atomically; planning, resume
and the final merge are :mod:`pipeline.partitions`. Settings:
``configs/score.yaml`` (:class:`ScoreConfig`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from features import windows
from pipeline.config import CONFIG_DIR, load_config, load_vehicle
from pipeline.dataset import latest_rows, latest_runs, read_catalogue, read_run, read_run_row
from pipeline.feature_config import load_featurize_config, with_noise_densities
from pipeline.feature_table import REFERENCES_KEPT, featurize_run, used_channels
from pipeline.kbf_features import estimator_model, steady_state_filter
from pipeline.model_io import LoadedModel
from pipeline.positions import LAT, LON, SectionTable, apply_positions
from pipeline.references import ReferenceCandidates, ReferencePolicy, reference_mask
from pipeline.storage import file_sha256, write_parquet_atomic
from pipeline.window_scores import (WINDOW_COLUMNS, RunWindows, featurize_one, missing_inputs, score_partition,
                                    score_runs, score_table)

__all__ = ["WINDOW_COLUMNS", "RunWindows", "ScoreConfig", "ScoreTask", "DatasetSource", "featurize_one",
           "missing_inputs", "score_partition", "score_runs", "score_table", "score_task", "load_model_cached",
           "load_score_config", "default_featurize_fn", "featurizer_columns", "load_featurizer_configs",
           "warm_worker"]

DEFAULT_CONFIG = CONFIG_DIR / "score.yaml"

@dataclass(frozen=True)
class ScoreConfig:
    """Settings of the score stage (``configs/score.yaml``)."""

    bin_length_m: float = 200.0
    runs_per_partition: int = 8
    samples_per_partition: int | None = 48_000  #: a partition's run samples at most (a longer run: alone)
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
        if self.samples_per_partition is not None and self.samples_per_partition < 1:
            raise ValueError(f"samples_per_partition must be >= 1 or null, got {self.samples_per_partition!r}")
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


class DatasetSource:
    """Runs and references from ingested datasets (``pipeline.dataset``), for workers.

    Picklable (paths only); the catalogues are read lazily once per process. With a
    section table (:mod:`pipeline.positions`), a run or reference that carries GNSS
    fixes but no section id gets its matched section and its chainage as
    ``distance_m``, so the reference is the dry run of the same stretch, whichever run
    it came from; runs with a section id are read exactly as without a table.
    """

    def __init__(self, dataset: str | Path, references: str | Path | None = None, reference_policy: Any = None,
                 positions: SectionTable | None = None, columns: Sequence[str] | None = None,
                 cache_key: str | None = None, light: bool = False):
        self.dataset = str(dataset)
        self.references = str(references or dataset)
        self.reference_policy = reference_policy
        self.positions = positions
        #: run-file columns to read (None: all); the GNSS columns are added with a section table
        self.columns = None if columns is None else tuple(dict.fromkeys([*columns, *((LAT, LON) if positions else ())]))
        #: identity of the catalogues (and section table): with one, each process keeps them and a few
        #: references across the tasks of a scoring call, instead of reading them again per task
        self.cache_key = cache_key
        #: runs as light numpy frames (pipeline.frames), for a featurizer that only cuts raw windows; not with a
        #: section table (map-matching needs pandas)
        self.light = bool(light) and positions is None

    def catalogue(self) -> pd.DataFrame:
        """The runs to score: the latest version of every run in the dataset."""
        return _latest(self.dataset)

    def _memo(self) -> dict:
        if self.cache_key is None:
            return self.__dict__.setdefault("_own_memo", {})
        key = (self.dataset, self.references, self.cache_key, self.columns)
        if key not in _PROCESS_MEMO:
            while len(_PROCESS_MEMO) >= 2:  # a long-lived Dask worker may serve several calls
                _PROCESS_MEMO.pop(next(iter(_PROCESS_MEMO)))
            _PROCESS_MEMO[key] = {}
        return _PROCESS_MEMO[key]

    def _cached(self, name: str, build: Callable[[], Any]) -> Any:
        memo = self._memo()
        if name not in memo:
            memo[name] = build()
        return memo[name]

    @property
    def _ref_catalogue(self) -> pd.DataFrame:
        return self._cached("ref_catalogue", self._build_ref_catalogue)

    def _build_ref_catalogue(self) -> pd.DataFrame:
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

    def _rows(self, dataset: str) -> pd.DataFrame:
        return self._cached(f"rows:{dataset}", lambda: read_catalogue(dataset))

    def _read(self, dataset: str, run_id: str) -> tuple[pd.DataFrame, dict]:
        rows = self._rows(dataset)
        # each run's latest catalogue row, looked up once for all runs (a pandas lookup cost ~10 ms a run)
        latest = self._cached(f"latest:{dataset}", lambda: latest_rows(rows))
        columns = None
        if self.columns is not None and "channels" in rows:
            have = self._cached(f"channels:{dataset}", lambda: _channels_by_run(rows)).get(run_id)
            columns = None if have is None else [c for c in self.columns if c in have]
        kw = {} if columns is None else {"columns": columns}
        df, meta = (read_run_row(dataset, latest[run_id], light=self.light, **kw) if run_id in latest
                    else read_run(dataset, run_id, catalogue=rows, **kw))  # not there: read_run's error
        return apply_positions(df, {**meta, "run_id": run_id}, self.positions)

    def read_run(self, run_id: str) -> tuple[pd.DataFrame, dict]:
        return self._read(self.dataset, run_id)

    def reference_id(self, run_meta: Mapping[str, Any]) -> str | None:
        policy = self.reference_policy or ReferencePolicy()
        # the eligible rows and their columns once, not per run (select_reference's choice: the same code)
        candidates = self._cached("ref_candidates", lambda: ReferenceCandidates(
            self._ref_catalogue[reference_mask(self._ref_catalogue)]))
        return candidates.select(run_meta, exclude_run_id=run_meta.get("run_id"), policy=policy)

    def read_reference(self, ref_id: str) -> tuple[pd.DataFrame, dict]:
        kept = self._cached("references", dict)
        if ref_id not in kept:
            # runs are sorted by section; a section has one reference per speed band: keep a few
            while len(kept) >= REFERENCES_KEPT:
                kept.pop(next(iter(kept)))
            kept[ref_id] = self._read(self.references, ref_id)
        return kept[ref_id]

    def __getstate__(self):  # paths only: each worker reads the catalogues once itself
        return {k: v for k, v in self.__dict__.items() if k != "_own_memo"}


#: per process: the catalogues and references of the current scoring call (DatasetSource.cache_key)
_PROCESS_MEMO: dict[tuple, dict] = {}


def _channels_by_run(rows: pd.DataFrame) -> dict[str, set[str]]:
    """The run-file channels of each run_id (over its versions) from the catalogue; runs without a list left out."""
    out: dict[str, set[str]] = {}
    for rid, ch in zip(rows["run_id"].astype(str), rows["channels"]):
        if ch is None or (isinstance(ch, float) and np.isnan(ch)):
            out.pop(rid, None)
            continue
        out[rid] = out.get(rid, set()) | set(map(str, ch))
    return out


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


def load_model_cached(model_dir: str) -> LoadedModel:
    """A model folder loaded once per process and kept while its manifest (which hashes its files) is unchanged.

    Workers score many partitions with one model; a long-lived Dask worker that outlives a
    retrain that rewrote the folder loads the new model instead of scoring with the old one.
    """
    manifest = Path(model_dir) / "manifest.json"
    return _load_model(str(model_dir), file_sha256(manifest) if manifest.exists() else "")


@functools.lru_cache(maxsize=2)
def _load_model(model_dir: str, manifest_sha256: str) -> LoadedModel:
    # predict only: a CNN predicts in numpy without importing scikit-learn (docs/scoring.md, start-up)
    return LoadedModel.load(model_dir, predict_only=True)


def score_task(task: ScoreTask) -> dict[str, Any]:
    """Score one partition and write its windows atomically to ``task.out_path``.

    The runs are featurized one by one and predicted together (one model call per partition).
    Returns a small summary (runs, windows, track length) that is also stored in
    the partition file's metadata, so a resumed run can count skipped partitions.
    """
    model = load_model_cached(task.model) if isinstance(task.model, (str, Path)) else task.model
    runs, track_m, no_ref = [], 0.0, []
    for run_id in task.run_ids:
        run_df, meta = task.source.read_run(run_id)
        ref_id = task.source.reference_id(meta)
        if ref_id is None:
            no_ref.append(run_id)
        ref = task.source.read_reference(ref_id) if ref_id is not None else None
        runs.append(featurize_one(run_df, meta, ref, task.featurize_fn))
        if "distance_m" in run_df and len(run_df):
            d = run_df["distance_m"].to_numpy(float)
            track_m += float(np.nanmax(d) - np.nanmin(d))
    reports: list[dict] = [{} for _ in runs]
    windows = score_table(runs, model, reports=reports)  # one table for the partition (not one per run)
    missing = {rid: r["missing_inputs"] for rid, r in zip(task.run_ids, reports) if r.get("missing_inputs")}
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


def featurizer_columns(features_config: str | Path, vehicle_config: str | Path, sensors_config: str | Path,
                       tabular: bool = True, channels: Sequence[str] | None = None) -> list[str]:
    """The run-file columns the featurizer of :func:`default_featurize_fn` reads (for ``DatasetSource.columns``);
    with ``channels`` (a model's sensor set), only those of its sensor channels."""
    fcfg, vehicle = load_featurizer_configs(str(features_config), str(vehicle_config), str(sensors_config))
    # a scorer reads only these of a run file's ~80 columns: a whole file costs ~5 times as long
    chans = used_channels(fcfg) if tabular else fcfg.sg_channels + fcfg.stat_channels + fcfg.raw_channels
    if channels is not None:
        chans = [c for c in chans if c in channels]
    return list(dict.fromkeys(["time_s", "distance_m", "speed_m_s", "adhesion_level", *chans]))


def warm_worker(model_dir: str | None, features_config: str, vehicle_config: str, sensors_config: str,
                tabular: bool = True) -> None:
    """Load once per process what every partition needs: the model, the featurizer's configs and, for a
    feature-table model, its KBF (discretisation and Riccati solution, ~0.5 s). An engine's ``setup``."""
    if model_dir is not None:
        model = load_model_cached(model_dir)
        # the first prediction imports more (torch: use_deterministic_algorithms loads torch._dynamo, ~2 s)
        spec = model.input
        n = spec.n_inputs if spec.kind == "raw" else len(spec.feature_columns or ())
        if n:
            zeros = np.zeros((1, n))
            model.predict_proba(zeros if spec.kind == "raw" else pd.DataFrame(zeros, columns=list(spec.feature_columns)))
    fcfg, vehicle = load_featurizer_configs(str(features_config), str(vehicle_config), str(sensors_config))
    if tabular:
        steady_state_filter(estimator_model(vehicle, fcfg), 1.0 / fcfg.sample_rate_Hz, fcfg.kbf_estimator)
        # the tabular featurizer's filters: scipy.signal (~1.9 CPU-s) is imported on first use (features.windows),
        # so import it here once, where forked workers inherit it
        windows.lowpass(np.zeros(64), fcfg.sample_rate_Hz, 0.25 * fcfg.sample_rate_Hz)
