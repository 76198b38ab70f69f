"""Stage ``score``: batch scoring of track sections, partition by partition.

Inputs: an ingested dataset (``--dataset DIR``; or input files ingested on the
way with ``--ingest FILE...``), a model (``--model``: a local model folder or an
MLflow URI such as ``models:/adhesion-classifier@champion``), the reference
library (``--references DIR``: an ingested dataset holding the dry runs by
section; default: the scored dataset itself) and ``configs/score.yaml``.

Outputs under ``--out DIR``:

- ``windows.parquet``: one row per run and window (run_id, section, window start
  and end in time and distance, predicted level, per-class probabilities,
  ``has_reference``);
- ``sections.parquet``: one row per section and distance bin (most likely and
  worst level, confidence, passes, last seen; definitions in :mod:`pipeline.report`);
- ``report.html``: self-contained (PNG plots embedded), :mod:`pipeline.report`;
- ``summary.json`` and the same summary printed at the end;
- ``work/``: one Parquet file per finished partition, written atomically. A
  killed run restarted with the same arguments skips the finished partitions
  and ends identical to an uninterrupted one.

The pure core is :func:`score_partition` (one run in, its window scores out);
:func:`score_task` runs one partition inside a worker of an engine
(:mod:`pipeline.engines`).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, REPO_ROOT, load_config
from pipeline.dataset import read_catalogue
from pipeline.report import LEVEL_NAMES, PROBA_COLUMNS, SectionAccumulator, run_time_of
from pipeline.score_checks import no_windows_message
from railsim.params import AdhesionLevel

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "score.yaml"
WORK_STATE = "state.json"

#: columns of windows.parquet, in order (docs/scoring.md)
WINDOW_COLUMNS = [
    "run_id", "source", "vehicle", "section", "pass_index", "run_time",
    "window_start_s", "window_end_s", "window_start_m", "window_end_m",
    "has_reference", "reference_run_id", "predicted_level", "predicted_label", "confidence",
    *PROBA_COLUMNS, "label",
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


def load_score_config(path: str | Path = DEFAULT_CONFIG) -> ScoreConfig:
    """The score stage config from YAML (unknown keys are an error naming the key)."""
    return load_config(ScoreConfig, path)


# --------------------------------------------------------------------------- the pure core
def model_inputs(model: Any, features: pd.DataFrame, raw: np.ndarray | None) -> Any:
    """The model's input for these windows: raw windows flattened (CNN) or its feature columns.

    Raises ValueError naming the model's missing feature columns (schema mismatch).
    """
    kind = getattr(model, "input_kind", None) or getattr(model, "input_kind_", None)
    if kind == "raw":
        if raw is None:
            raise ValueError("model takes raw windows but the featurizer gave none")
        n_expected = getattr(model, "n_inputs_", None)
        flat = np.asarray(raw, dtype=np.float32).reshape(len(raw), -1)
        if n_expected is not None and flat.shape[1] != int(n_expected):
            raise ValueError(f"model expects {n_expected} raw inputs per window but the features config gives "
                             f"{flat.shape[1]} (raw_channels / window_s / raw_decimate differ from training)")
        return flat
    from pipeline.model_io import check_feature_schema

    columns = getattr(model, "feature_columns_", None) or getattr(model, "feature_columns", None)
    if columns is None:
        raise ValueError(f"model {type(model).__name__} names no feature columns (feature_columns_)")
    check_feature_schema({"feature_columns": list(columns)}, features.columns,
                         source="model/featurizer (check configs/features.yaml against the model's manifest)")
    return features[list(columns)]


def _split_features(result: Any) -> tuple[pd.DataFrame, np.ndarray | None]:
    if hasattr(result, "table"):
        return result.table, getattr(result, "raw", None)
    table, raw = result
    return table, raw


def score_partition(run_df: pd.DataFrame, run_meta: Mapping[str, Any],
                    ref: tuple[pd.DataFrame, Mapping[str, Any]] | None, model: Any, cfg: ScoreConfig,
                    featurize_fn: Callable) -> pd.DataFrame:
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
    model : object
        ``predict_proba`` and ``classes_`` (adhesion levels 0-3), and either
        ``feature_columns_`` or ``input_kind == "raw"`` (see :func:`model_inputs`).
    cfg : ScoreConfig
    featurize_fn : callable
        ``featurize_fn(run_df, run_meta, ref_df, ref_meta)`` returning the
        feature table and raw windows (``pipeline.featurize.featurize_run`` with
        its config and vehicle bound).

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
    has_ref = features["has_reference"].to_numpy(bool) if "has_reference" in features else np.full(n, ref is not None)
    out["has_reference"] = has_ref
    out["reference_run_id"] = (features["reference_run_id"].astype(str).to_numpy() if "reference_run_id" in features
                               else np.full(n, str((ref_meta or {}).get("run_id", "")), dtype=object))
    proba = np.zeros((n, len(LEVEL_NAMES)))
    if n:
        X = model_inputs(model, features, raw)
        p = np.asarray(model.predict_proba(X), dtype=float)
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
    label = features["label"].to_numpy(float) if "label" in features else np.full(n, np.nan)
    out["label"] = np.where(np.isfinite(label), label, -1).astype("int8")  # -1: unlabelled
    return out[WINDOW_COLUMNS]


def _int_or(value: Any, default: int) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return default
    return int(f) if np.isfinite(f) else default


# --------------------------------------------------------------------------- data access in a worker
class DatasetSource:
    """Runs and references from ingested datasets (``pipeline.dataset``), for workers.

    Picklable (paths only); the catalogues are read lazily once per process.
    """

    def __init__(self, dataset: str | Path, references: str | Path | None = None, reference_policy: Any = None):
        self.dataset = str(dataset)
        self.references = str(references or dataset)
        self.reference_policy = reference_policy

    def catalogue(self) -> pd.DataFrame:
        """The runs to score: the latest version of every run in the dataset."""
        return _latest(self.dataset)

    @functools.cached_property
    def _ref_catalogue(self) -> pd.DataFrame:
        return _latest(self.references)

    def read_run(self, run_id: str) -> tuple[pd.DataFrame, dict]:
        from pipeline.dataset import read_run

        df, meta = read_run(self.dataset, run_id)
        return df, {**meta, "run_id": run_id}

    def reference_id(self, run_meta: Mapping[str, Any]) -> str | None:
        from pipeline.featurize import ReferencePolicy, select_reference

        policy = self.reference_policy or ReferencePolicy()
        return select_reference(self._ref_catalogue, run_meta, exclude_run_id=run_meta.get("run_id"), policy=policy)

    def read_reference(self, ref_id: str) -> tuple[pd.DataFrame, dict]:
        from pipeline.dataset import read_run

        df, meta = read_run(self.references, ref_id)
        return df, {**meta, "run_id": ref_id}

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_ref_catalogue"}


def _latest(dataset: str) -> pd.DataFrame:
    from pipeline.dataset import read_catalogue

    cat = read_catalogue(dataset)
    if "is_latest" in cat and len(cat):
        cat = cat[cat["is_latest"].fillna(True).astype(bool)]
    return cat.reset_index(drop=True)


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


class LoadedModel:
    """A model folder's estimator with its manifest: what :func:`model_inputs` needs to know."""

    def __init__(self, model: Any, manifest: Mapping[str, Any], where: str = ""):
        self.model, self.manifest, self.where = model, dict(manifest), where
        self.classes_ = np.asarray(model.classes_)
        self.input_kind = "raw" if self.manifest.get("family") == "cnn" else "features"
        self.feature_columns_ = list(self.manifest.get("feature_columns") or
                                     getattr(model, "feature_names_in_", []) or [])
        self.n_inputs_ = self.manifest.get("n_features_in") if self.input_kind == "raw" else None

    def predict_proba(self, X):
        return self.model.predict_proba(X)


@functools.lru_cache(maxsize=2)
def _load_model_cached(model_dir: str) -> LoadedModel:
    from pipeline.model_io import load_model, read_manifest

    return LoadedModel(load_model(model_dir), read_manifest(model_dir), where=str(model_dir))


def score_task(task: ScoreTask) -> dict[str, Any]:
    """Score one partition and write its windows atomically to ``task.out_path``.

    Returns a small summary (runs, windows, track length) that is also stored in
    the partition file's metadata, so a resumed run can count skipped partitions.
    """
    from pipeline.storage import write_parquet_atomic

    model = _load_model_cached(task.model) if isinstance(task.model, (str, Path)) else task.model
    frames, track_m, no_ref = [], 0.0, []
    ref_cache: dict[str, tuple] = {}
    for run_id in task.run_ids:
        run_df, meta = task.source.read_run(run_id)
        ref_id = task.source.reference_id(meta)
        ref = None
        if ref_id is not None:
            if ref_id not in ref_cache:
                ref_cache.clear()  # runs are sorted by section: keep only the current reference
                ref_cache[ref_id] = task.source.read_reference(ref_id)
            ref = ref_cache[ref_id]
        else:
            no_ref.append(run_id)
        frames.append(score_partition(run_df, meta, ref, model, task.cfg, task.featurize_fn))
        if "distance_m" in run_df and len(run_df):
            d = run_df["distance_m"].to_numpy(float)
            track_m += float(np.nanmax(d) - np.nanmin(d))
    windows = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=WINDOW_COLUMNS)
    summary = {"index": task.index, "runs": len(task.run_ids), "windows": int(len(windows)),
               "track_m": track_m, "runs_without_reference": no_ref}
    write_parquet_atomic(windows, task.out_path, metadata={"partition": summary})
    return summary


def default_featurize_fn(features_config: str | Path, vehicle_config: str | Path,
                         sensors_config: str | Path, tabular: bool = True) -> Callable:
    """``pipeline.featurize.featurize_run`` with its configs and vehicle bound (picklable).

    ``tabular=False`` builds only the raw windows (and window geometry): enough for a
    raw-window model such as the CNN, at a fraction of the cost.
    """
    return functools.partial(_featurize_with_configs, str(features_config), str(vehicle_config), str(sensors_config),
                             tabular=tabular)


@functools.lru_cache(maxsize=4)
def load_featurizer_configs(features_config: str, vehicle_config: str, sensors_config: str):
    """(FeaturizeConfig with the sensor noise densities filled in, VehicleParams), as the features stage."""
    from pipeline.config import load_vehicle
    from pipeline.featurize import load_featurize_config, with_noise_densities

    fcfg = with_noise_densities(load_featurize_config(features_config), sensors_config)
    return fcfg, load_vehicle(vehicle_config)


def _featurize_with_configs(features_config: str, vehicle_config: str, sensors_config: str,
                            run_df, run_meta, ref_df, ref_meta, tabular: bool = True):
    from pipeline.featurize import featurize_run

    fcfg, vehicle = load_featurizer_configs(features_config, vehicle_config, sensors_config)
    return featurize_run(run_df, run_meta, ref_df, ref_meta, fcfg, vehicle, tabular=tabular)


# --------------------------------------------------------------------------- orchestration
def plan_partitions(catalogue: pd.DataFrame, runs_per_partition: int) -> list[tuple[str, ...]]:
    """Runs grouped into partitions, sorted by (section, run_id) so a worker reuses its reference."""
    if catalogue.empty:
        return []
    cat = catalogue.assign(_section=catalogue.get("section", pd.Series("", index=catalogue.index))
                           .fillna("").astype(str))
    ids = cat.sort_values(["_section", "run_id"])["run_id"].astype(str).tolist()
    return [tuple(ids[i:i + runs_per_partition]) for i in range(0, len(ids), runs_per_partition)]


def fingerprint(parts: Sequence[tuple[str, ...]], cfg: ScoreConfig, model_id: str, extra: Mapping | None = None) -> str:
    """Hash of what determines the outputs: partitions, config, model identity."""
    payload = json.dumps({"parts": [list(p) for p in parts], "cfg": asdict(cfg), "model": model_id,
                          "extra": dict(extra or {})}, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


@dataclass
class ScoreResult:
    windows_path: Path
    sections_path: Path
    report_path: Path
    summary: dict[str, Any] = field(default_factory=dict)


def run(cfg: ScoreConfig, source: Any, model: Any, out: str | Path, featurize_fn: Callable,
        engine: Any = None, model_id: str = "", restart: bool = False, report: bool = True) -> ScoreResult:
    """Score every run of ``source`` into ``out`` (resumable; see the module docstring).

    ``engine`` is an :class:`pipeline.engines.Engine` (default: serial).
    """
    from pipeline.engines import SerialEngine
    from pipeline.progress import progress
    from pipeline.storage import write_json_atomic

    t0 = time.perf_counter()
    out = Path(out)
    work = out / "work"
    parts = plan_partitions(source.catalogue(), cfg.runs_per_partition)
    if not parts:
        raise ValueError("nothing to score: the dataset's catalogue is empty")
    fp = fingerprint(parts, cfg, model_id or _model_identity(model))
    state_path = work / WORK_STATE
    if state_path.exists():
        state = json.loads(state_path.read_text())
        if state.get("fingerprint") != fp:
            if not restart:
                raise ValueError(f"{work}: work folder of a different scoring run (other data, model or config); "
                                 f"pass --restart to discard it or choose another --out")
            shutil.rmtree(work)
    elif restart and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    write_json_atomic({"fingerprint": fp, "partitions": len(parts)}, state_path)

    paths = [work / f"part-{i:05d}.parquet" for i in range(len(parts))]
    todo = [ScoreTask(i, p, str(paths[i]), source, model, cfg, featurize_fn)
            for i, p in enumerate(parts) if not paths[i].exists()]
    skipped = len(parts) - len(todo)
    if skipped:
        log.info("resuming: %d of %d partitions already done", skipped, len(parts))
    engine = engine or SerialEngine()
    for _ in progress(engine.map_unordered(score_task, todo), "score", total=len(todo), unit="partition"):
        pass

    result = finalize(out, paths, cfg, report=report)
    s = result.summary
    s.update({"partitions": len(parts), "partitions_resumed": skipped, "engine": getattr(engine, "name", "?"),
              "elapsed_s": time.perf_counter() - t0})
    s["track_km_per_min"] = (s["track_km"] / (s["elapsed_s"] / 60.0)) if s["elapsed_s"] > 0 else float("nan")
    write_json_atomic(s, out / "summary.json")
    return result


def finalize(out: Path, part_paths: Sequence[Path], cfg: ScoreConfig, report: bool = True) -> ScoreResult:
    """Stream the partition files into windows.parquet, aggregate sections, write the report."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from pipeline.storage import atomic_path, read_parquet_metadata, write_parquet_atomic

    acc = SectionAccumulator(cfg.bin_length_m)
    totals = {"runs": 0, "windows": 0, "track_m": 0.0}
    no_ref: list[str] = []
    level_counts = np.zeros(len(LEVEL_NAMES), dtype=np.int64)
    windows_path = out / "windows.parquet"
    writer = None
    with atomic_path(windows_path) as tmp:
        try:
            for p in part_paths:  # partition order = (section, run_id) order: deterministic
                meta = read_parquet_metadata(p).get("partition", {})
                totals["runs"] += int(meta.get("runs", 0))
                totals["track_m"] += float(meta.get("track_m", 0.0))
                no_ref.extend(meta.get("runs_without_reference", []))
                table = pq.read_table(p)
                table = table.replace_schema_metadata({k: v for k, v in (table.schema.metadata or {}).items()
                                                       if k != b"adhesion"})
                df = table.to_pandas()
                totals["windows"] += len(df)
                acc.add(df)
                level_counts += np.bincount(df["predicted_level"].to_numpy(int), minlength=len(LEVEL_NAMES))
                if writer is None:
                    writer = pq.ParquetWriter(tmp, table.schema, compression="zstd")
                writer.write_table(table.cast(writer.schema) if table.schema != writer.schema else table)
        finally:
            if writer is not None:
                writer.close()
    sections = acc.result()
    sections_path = write_parquet_atomic(sections, out / "sections.parquet", metadata={"bin_length_m": cfg.bin_length_m})
    summary = {
        "runs": totals["runs"], "windows": totals["windows"], "track_km": totals["track_m"] / 1000.0,
        "sections": int(sections["section"].nunique()) if len(sections) else 0, "bins": int(len(sections)),
        "runs_without_reference": sorted(no_ref),
        "windows_by_level": {LEVEL_NAMES[i]: int(c) for i, c in enumerate(level_counts)},
        "bins_by_worst_level": {LEVEL_NAMES[i]: int((sections["worst_level"] == i).sum()) for i in range(len(LEVEL_NAMES))}
        if len(sections) else {},
    }
    report_path = out / "report.html"
    if report:
        from pipeline.report import write_report

        write_report(sections, summary, report_path)
    return ScoreResult(windows_path, sections_path, report_path, summary)


def _model_identity(model: Any) -> str:
    if isinstance(model, (str, Path)):
        manifest = Path(model) / "manifest.json"
        if manifest.exists():
            from pipeline.storage import file_sha256

            return f"manifest:{file_sha256(manifest)}"
        return str(model)
    return type(model).__name__ + ":" + repr(sorted(vars(model).items()) if hasattr(model, "__dict__") else "")


def format_summary(s: Mapping[str, Any]) -> str:
    """The printed end-of-run summary."""
    lines = [
        f"scored {s['runs']} runs, {s['windows']} windows, {s['track_km']:.1f} track-km "
        f"in {s.get('elapsed_s', float('nan')):.1f} s ({s.get('track_km_per_min', float('nan')):.0f} track-km/min, "
        f"engine {s.get('engine', '?')}, {s.get('partitions_resumed', 0)}/{s.get('partitions', 0)} partitions resumed)",
        f"sections: {s['sections']} ({s['bins']} bins); worst level per bin: "
        + ", ".join(f"{k} {v}" for k, v in s.get("bins_by_worst_level", {}).items()),
        "windows by predicted level: " + ", ".join(f"{k} {v}" for k, v in s["windows_by_level"].items()),
    ]
    if s["runs_without_reference"]:
        nr = s["runs_without_reference"]
        lines.append(f"FLAG: {len(nr)} run(s) scored without a dry reference (reference-free features only): "
                     + ", ".join(nr[:5]) + (" ..." if len(nr) > 5 else ""))
    return "\n".join(lines)


# --------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="ingested dataset folder (docs/contracts.md 2)")
    p.add_argument("--ingest", nargs="+", type=Path, default=None, metavar="FILE",
                   help="input files to ingest into --dataset before scoring")
    p.add_argument("--channel-map", type=Path, default=None, help="channel map for --ingest vehicle files")
    p.add_argument("--model", required=True,
                   help="model folder or MLflow URI (e.g. models:/adhesion-classifier@champion)")
    p.add_argument("--references", type=Path, default=None,
                   help="reference library: ingested dataset with the dry runs by section (default: --dataset)")
    p.add_argument("--out", required=True, type=Path, help="output folder (windows.parquet, sections.parquet, ...)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="score config (default: %(default)s)")
    p.add_argument("--engine", choices=("local", "dask"), default=None, help="override the config's engine")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (default with --engine dask: a LocalCluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, help="override the config's n_workers")
    p.add_argument("--restart", action="store_true", help="discard a work folder left by a different scoring run")
    p.add_argument("--no-report", action="store_true", help="skip report.html")


def _repo_path(p: str | Path) -> Path:
    p = Path(p)
    return p if p.is_absolute() else REPO_ROOT / p


def run_cli(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from pipeline.engines import make_engine
    from pipeline.tracking import resolve_model

    cfg = load_score_config(args.config)
    if args.engine:
        cfg = replace(cfg, engine=args.engine)
    if args.workers:
        cfg = replace(cfg, n_workers=args.workers)
    if args.scheduler and cfg.engine != "dask":
        raise ValueError("--scheduler needs --engine dask")
    if args.ingest:
        from pipeline.ingest import load_ingest_config
        from pipeline.ingest import run as ingest_run

        cmap = None
        if args.channel_map:
            from pipeline.ingest import load_channel_map

            cmap = load_channel_map(args.channel_map)
        summary = ingest_run(load_ingest_config(), list(args.ingest), args.dataset, channel_map=cmap)
        print(f"ingest: {len(summary.ingested)} ingested, {len(summary.duplicates)} already there, "
              f"{len(summary.rejected)} rejected (see {args.dataset / 'rejects.jsonl'})")
    if not (args.dataset / "catalogue.parquet").exists():
        raise FileNotFoundError(f"dataset {args.dataset}: no catalogue.parquet (run `adhesion ingest` first)")
    model_dir = resolve_model(args.model, dst=args.out / "model" if ":/" in str(args.model) else None)
    fcfg_path = _repo_path(cfg.features_config)
    fcfg, _ = load_featurizer_configs(str(fcfg_path), str(_repo_path(cfg.vehicle_config)),
                                      str(_repo_path(cfg.sensors_config)))  # fail early on a bad config
    # Load the model here: a bad model folder fails before any worker starts, and forked local
    # workers inherit the loaded model (and its imports) instead of each paying for them.
    loaded = _load_model_cached(str(model_dir))
    # Import the featurizer's numerics here too: forked local workers then inherit them instead of
    # each importing scipy.signal & co. (~1.5 s per worker, the bulk of the fixed start-up).
    import features.align, features.kbf, features.windows, pipeline.featurize  # noqa: E401, F401
    source = DatasetSource(args.dataset, args.references, reference_policy=fcfg.reference)
    featurize_fn = default_featurize_fn(fcfg_path, _repo_path(cfg.vehicle_config), _repo_path(cfg.sensors_config),
                                        tabular=loaded.input_kind != "raw")
    with make_engine(cfg.engine, n_workers=cfg.n_workers, scheduler=args.scheduler,
                     timeout_s=cfg.scheduler_timeout_s) as engine:
        result = run(cfg, source, str(model_dir), args.out, featurize_fn, engine=engine,
                     model_id=":".join([_model_identity(str(model_dir)), file_digest(fcfg_path),
                                        file_digest(_repo_path(cfg.vehicle_config)),
                                        file_digest(_repo_path(cfg.sensors_config)),
                                        file_digest(Path(args.references or args.dataset) / "catalogue.parquet")]),
                     restart=args.restart, report=not args.no_report)
    problem = no_windows_message(result.summary, read_catalogue(args.dataset), fcfg.window_s)
    if problem:
        raise ValueError(problem)  # one line and exit 1 (pipeline.cli), never "0 windows" and exit 0
    print(format_summary(result.summary))
    print(f"-> {result.windows_path}, {result.sections_path}" + ("" if args.no_report else f", {result.report_path}"))
    return 0


def file_digest(path: str | Path) -> str:
    """Short SHA-256 of a file (config identity in the work-folder fingerprint)."""
    from pipeline.storage import file_sha256

    return file_sha256(path)[:16]
