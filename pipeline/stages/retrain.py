"""Stage ``retrain``: scheduled retraining with a guarded champion/challenger promotion.

Made for cron. One call:

1. takes the lock (``--lock``, default ``<work>/retrain.lock``): an ``fcntl.flock``
   on the lock file, released by the kernel when the process dies, so a lock
   file left by a killed retrain is stale by construction and is taken over
   (logged); a live holder makes this call exit 75;
2. ingests the files of the drop folder not yet in the dataset (content hash;
   ingest is idempotent), with ``--channel-map`` for vehicle logs;
3. rebuilds features incrementally: only latest run versions missing from the
   feature table (keyed on run_id and version, so a changed file's new version
   replaces its old windows) are featurised and appended; labels for fleet runs come from the
   channel map's label column (via ingest) or from ``--events``
   (:mod:`pipeline.events`); unlabelled windows are kept (for scoring) but never
   trained on;
4. trains a challenger (:func:`pipeline.training.run`) and evaluates challenger and
   current champion (``models:/adhesion-classifier@champion``) on the same table, each by
   its worst split (``metric: macro_f1_worst``; or a fixed ``benchmark_split``) at the
   threshold fixed on validation (:func:`pipeline.evaluation.comparison_metrics`);
5. logs both metric sets and the decision to MLflow, registers the challenger
   as a new version and moves ``champion`` only if the challenger is not worse
   than the champion by more than ``margin`` (``configs/retrain.yaml``).

Steps 3-5 are journalled in ``<work>/journal.json`` (:mod:`pipeline.journal`): a
retrain killed at any step is finished by the next call, for the runs that were
new to it (they are already in the feature table by then, so without the
journal the next call would find "nothing new").

``--dry-run`` takes no lock and changes nothing: it prints the plan (files to
ingest, runs to featurise, current champion) and exits 4 when there is nothing
new, 0 otherwise.

Exit codes (for the scheduler):

====  =========================================================
0     challenger promoted (or, with --dry-run: there is work to do)
1     error (bad input, config, MLflow unreachable, ...)
3     challenger worse than champion by more than the margin: champion kept
4     nothing new to train on
75    another retrain holds the lock (EX_TEMPFAIL: try again later)
====  =========================================================
"""

from __future__ import annotations

import argparse
import datetime as _dt
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from pipeline import tracking
from pipeline.adapters import load_channel_map
from pipeline.config import CONFIG_DIR, load_config, load_vehicle, repo_path
from pipeline.dataset import latest_runs, read_catalogue, read_feature_table, write_feature_table
from pipeline.engines import make_engine
from pipeline.evaluation import WORST_METRIC, comparison_metrics, evaluate_model, load_evaluate_config
from pipeline.events import apply_events, read_events
from pipeline.feature_config import DEFAULT_SET, load_featurize_config, load_sensor_sets, with_noise_densities
from pipeline.feature_table import featurize_dataset
from pipeline.ingestion import load_ingest_config
from pipeline.ingestion import run as ingest_run
from pipeline.journal import Journal
from pipeline.locks import FileLock, LockedError
from pipeline.model_io import ModelInput, load_model, model_input, read_manifest, save_model
from pipeline.promotion import Decision, decide
from pipeline.sections import run_time_of
from pipeline.splits import load_splits
from pipeline.storage import file_sha256, write_json_atomic
from pipeline import training

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "retrain.yaml"
EXIT_PROMOTED, EXIT_ERROR, EXIT_KEPT, EXIT_NOTHING_NEW, EXIT_LOCKED = 0, 1, 3, 4, 75
DROP_SUFFIXES = (".parquet", ".csv", ".mat", ".h5", ".hdf5", ".txt")


@dataclass(frozen=True)
class RetrainConfig:
    """Settings of the retrain stage (``configs/retrain.yaml``)."""

    model: str = "gradient_boosting"
    benchmark_split: str = "repeat_track"
    metric: str = "macro_f1_worst"
    margin: float = 0.01
    train_config: str = "configs/train.yaml"
    splits_config: str = "configs/splits.yaml"
    evaluate_config: str = "configs/evaluate.yaml"
    features_config: str = "configs/features.yaml"
    vehicle_config: str = "configs/vehicles/mk3.yaml"
    sensors_config: str = "configs/sensors.yaml"
    ingest_config: str = "configs/ingest.yaml"

    def __post_init__(self) -> None:
        if self.model not in ("threshold", "gradient_boosting", "cnn"):
            raise ValueError(f"model must be threshold, gradient_boosting or cnn, got {self.model!r}")
        if not (0.0 <= self.margin < 1.0):
            raise ValueError(f"margin must be in [0, 1), got {self.margin!r}")


def load_retrain_config(path: str | Path = DEFAULT_CONFIG) -> RetrainConfig:
    """The retrain config from YAML (unknown keys are an error naming the key)."""
    return load_config(RetrainConfig, path)


# --------------------------------------------------------------------------- steps
class Steps:
    """The library calls retrain makes, one method a step; tests substitute a subclass with stand-ins."""

    def __init__(self, cfg: RetrainConfig, channel_map: str | Path | None = None):
        self.cfg = cfg
        self.channel_map = channel_map

    def pending_files(self, drop: Path, dataset: Path) -> list[Path]:
        """Drop-folder files whose content is not yet in the dataset's catalogue."""
        if not drop.is_dir():
            raise FileNotFoundError(f"drop folder {drop}: not a folder")
        cat = read_catalogue(dataset)
        known = set(cat["content_sha256"].dropna()) if "content_sha256" in cat and len(cat) else set()
        files = sorted(p for p in drop.rglob("*") if p.is_file() and p.suffix.lower() in DROP_SUFFIXES
                       and not p.name.startswith("."))
        return [p for p in files if file_sha256(p) not in known]

    def ingest(self, files: list[Path], dataset: Path) -> list[str]:
        cmap = load_channel_map(self.channel_map) if self.channel_map else None
        summary = ingest_run(load_ingest_config(repo_path(self.cfg.ingest_config)), list(files), dataset,
                             channel_map=cmap)
        for rec in summary.rejected:
            log.warning("rejected %s: %s", rec.get("file"), rec.get("message"))
        return list(summary.ingested)

    def latest_runs(self, dataset: Path) -> pd.DataFrame:
        return latest_runs(read_catalogue(dataset))

    def feature_config(self):
        """The features config of the retrain (with the sensor noise densities)."""
        return with_noise_densities(load_featurize_config(repo_path(self.cfg.features_config)),
                                    repo_path(self.cfg.sensors_config))

    def featurize(self, dataset: Path, run_ids: list[str]) -> tuple[pd.DataFrame, np.ndarray | None]:
        vehicle = load_vehicle(repo_path(self.cfg.vehicle_config))
        with make_engine("local", n_workers=2) as engine:
            res = featurize_dataset(self.feature_config(), dataset, vehicle, engine=engine, run_ids=run_ids)
        return res.table, res.raw

    def train(self, table: pd.DataFrame, raw: np.ndarray | None, out_dir: Path) -> Path:
        tcfg = training.load_train_config(repo_path(self.cfg.train_config))
        splits = load_splits(repo_path(self.cfg.splits_config))
        result = training.run(self.cfg.model, tcfg, splits, table, raw, feature_config=asdict(self.feature_config()),
                              sensor_set=load_sensor_sets()[DEFAULT_SET])  # the champion's set
        save_model(result.model, out_dir, input_spec=result.input, ood=result.ood)
        return out_dir

    def evaluate(self, model_dir: Path, table: pd.DataFrame, raw: np.ndarray | None) -> dict[str, Any]:
        """Metrics of a model folder to compare on (:func:`pipeline.evaluation.comparison_metrics`)."""
        manifest = read_manifest(model_dir)
        ecfg = load_evaluate_config(repo_path(self.cfg.evaluate_config))
        splits = load_splits(repo_path(self.cfg.splits_config))
        ev = evaluate_model(manifest.get("family", self.cfg.model), load_model(model_dir), manifest,
                                     table, raw, splits, ecfg)
        return comparison_metrics(ev.metrics, self.cfg.metric, self.cfg.benchmark_split)

    def champion(self, work: Path) -> tuple[Path, str] | None:
        version = tracking.champion_version()
        if version is None:
            return None
        path = tracking.resolve_model(f"models:/{tracking.REGISTERED_MODEL}/{version}", dst=work / f"champion-v{version}")
        return path, str(version)

    def publish(self, challenger_dir: Path, table: pd.DataFrame, raw: np.ndarray | None, decision: Decision,
                challenger: Mapping[str, Any], champion: Mapping[str, Any] | None, champion_version: str | None,
                context: Mapping[str, Any]) -> str:
        """Log both metric sets and the decision; register the challenger; returns its version."""
        mlflow = tracking.mlflow_module()
        spec = ModelInput.from_manifest(read_manifest(challenger_dir))
        X = model_input(spec, table.iloc[:5], None if raw is None else raw[:5])
        tags = {"stage": "retrain", "decision": "promote" if decision.promote else "keep",
                "decision_reason": decision.reason, "champion_version": str(champion_version or "")}
        with tracking.tracked_run("retrain", params={"retrain": asdict(self.cfg), **dict(context)}, tags=tags):
            mlflow.log_metrics({f"challenger.{k}": float(v) for k, v in challenger.items() if _is_number(v)})
            if champion:
                mlflow.log_metrics({f"champion.{k}": float(v) for k, v in champion.items() if _is_number(v)})
            mlflow.log_dict({"decision": asdict(decision), "challenger": challenger, "champion": champion,
                             "champion_version": champion_version, **dict(context)}, "retrain_decision.json")
            info = tracking.log_model_dir(challenger_dir, X, registered_model_name=tracking.REGISTERED_MODEL)
        return str(info.registered_model_version)

    def promote(self, version: str) -> None:
        tracking.set_champion(version)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(float(v))


# --------------------------------------------------------------------------- the run
@dataclass
class RetrainPaths:
    drop: Path
    dataset: Path
    features: Path
    raw: Path | None
    work: Path
    lock: Path | None = None
    events: Path | None = None


@dataclass
class Outcome:
    exit_code: int
    message: str
    decision: Decision | None = None
    details: dict[str, Any] = field(default_factory=dict)


def run(cfg: RetrainConfig, paths: RetrainPaths, steps: Steps, dry_run: bool = False) -> Outcome:
    """One scheduled retrain (see the module docstring); returns the exit code and what happened."""
    if dry_run:
        return _plan(cfg, paths, steps)
    try:
        lock = FileLock(paths.lock or paths.work / "retrain.lock", job="retrain").acquire()
    except LockedError as exc:
        return Outcome(EXIT_LOCKED, str(exc))
    try:
        return _retrain(cfg, paths, steps)
    finally:
        lock.release()


def _read_features(paths: RetrainPaths) -> tuple[pd.DataFrame | None, np.ndarray | None]:
    if not paths.features.exists():
        return None, None
    raw_path = paths.raw if paths.raw is not None and paths.raw.exists() else None
    table, raw, _ = read_feature_table(paths.features, raw_path)
    return table, raw


def _row_keys(df: pd.DataFrame) -> list[tuple[str, int]]:
    """(run_id, version) of each row; a table or catalogue without versions is version 1 throughout."""
    versions = df["version"].fillna(1).astype(int) if "version" in df else pd.Series(1, index=df.index)
    return list(zip(df["run_id"].astype(str), versions))


def _keys(df: pd.DataFrame | None) -> set[tuple[str, int]]:
    """The set of :func:`_row_keys` (empty for no table)."""
    return set() if df is None or not len(df) else set(_row_keys(df))


def _missing_runs(steps: Steps, dataset: Path, table: pd.DataFrame | None) -> list[str]:
    """Latest run versions of the dataset that the feature table lacks (a new version counts as missing)."""
    return sorted({rid for rid, _ in _keys(steps.latest_runs(dataset)) - _keys(table)})


def _plan(cfg: RetrainConfig, paths: RetrainPaths, steps: Steps) -> Outcome:
    files = steps.pending_files(paths.drop, paths.dataset)
    table, _ = _read_features(paths)
    missing = _missing_runs(steps, paths.dataset, table) if paths.dataset.exists() else []
    details = {"files_to_ingest": [str(p) for p in files], "runs_to_featurize": missing}
    if not files and not missing:
        return Outcome(EXIT_NOTHING_NEW, "dry run: nothing new (no pending drop files, features up to date)",
                       details=details)
    return Outcome(EXIT_PROMOTED, f"dry run: would ingest {len(files)} file(s), featurise at least {len(missing)} "
                   f"run(s), train a {cfg.model} challenger and compare it on "
                   f"{'its worst split' if cfg.metric == WORST_METRIC else cfg.benchmark_split} "
                   f"({cfg.metric}, margin {cfg.margin:g})", details=details)


def _retrain(cfg: RetrainConfig, paths: RetrainPaths, steps: Steps) -> Outcome:
    """The steps of one retrain, journalled (:mod:`pipeline.journal`): a call killed at any step is
    finished by the next call, for the data that was new to it."""
    t0 = time.perf_counter()
    journal = Journal(paths.work)
    table, raw = _read_features(paths)
    if journal.unfinished:
        log.warning("%s: resuming the retrain started %s (new runs: %s)", journal.path, journal.data.get("started"),
                    ", ".join(journal.context.get("new_runs", [])) or "none")
        files, ingested = [], list(journal.context.get("ingested", []))
    else:
        files = steps.pending_files(paths.drop, paths.dataset)
        ingested = steps.ingest(files, paths.dataset) if files else []
    table, raw = _drop_superseded(steps, paths, table, raw)
    missing = _missing_runs(steps, paths.dataset, table)
    if not journal.unfinished:
        if not missing:
            return Outcome(EXIT_NOTHING_NEW, f"nothing new: {len(files)} drop file(s), {len(ingested)} new run(s), "
                           f"features up to date", details={"ingested": ingested})
        journal.start(new_runs=missing, ingested=ingested)
    new_runs = list(journal.context["new_runs"])
    if missing:  # not yet in the table (a resumed call may find them there already)
        table, raw = _append_features(steps, paths, table, raw, missing)
    journal.mark("features")

    if journal.done("train"):
        challenger_dir = Path(journal.done("train")["challenger_dir"])
    else:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ") + f"-{os.getpid()}"
        # Folder named model_dir: MLflow keeps the artifact under its basename, and
        # pipeline.tracking.resolve_model looks for artifacts/model_dir.
        challenger_dir = steps.train(table, raw, paths.work / f"challenger-{stamp}" / "model_dir")
        journal.mark("train", challenger_dir=str(challenger_dir))
    ch_metrics = steps.evaluate(challenger_dir, table, raw)
    champ = steps.champion(paths.work)
    champ_metrics = steps.evaluate(champ[0], table, raw) if champ else None
    decision = decide(ch_metrics, champ_metrics, cfg.metric, cfg.margin)
    bench_runs = sorted(set(table["run_id"].astype(str)))  # same table for both models
    bench = f"worst split (challenger {ch_metrics.get('worst_split')})" if cfg.metric == WORST_METRIC \
        else cfg.benchmark_split
    context = {"ingested_runs": len(ingested), "featurized_runs": len(new_runs), "benchmark_split": bench,
               "benchmark_windows": int(ch_metrics.get("n_windows", -1)), "table_runs": len(bench_runs)}
    if journal.done("publish"):
        version = journal.done("publish")["version"]
    else:
        version = steps.publish(challenger_dir, table, raw, decision, ch_metrics, champ_metrics,
                                champ[1] if champ else None, context)
        journal.mark("publish", version=version)
    if decision.promote:
        steps.promote(version)
    details = {"decision": asdict(decision), "challenger": ch_metrics, "champion": champ_metrics,
               "challenger_version": version, "champion_version": champ[1] if champ else None,
               "elapsed_s": time.perf_counter() - t0, "new_runs": new_runs, **context}
    write_json_atomic(details, paths.work / "last_retrain.json")
    journal.finish()
    if decision.promote:
        return Outcome(EXIT_PROMOTED, f"promoted version {version}: {decision.reason}", decision, details)
    return Outcome(EXIT_KEPT, f"kept champion version {champ[1] if champ else '?'} (challenger registered as "
                   f"version {version}): {decision.reason}", decision, details)


def _drop_superseded(steps: Steps, paths: RetrainPaths, table: pd.DataFrame | None, raw: np.ndarray | None):
    """The table without the windows of run versions that a later version superseded."""
    if table is None:
        return table, raw
    latest = _keys(steps.latest_runs(paths.dataset))
    keep = np.array([k in latest for k in _row_keys(table)], dtype=bool)
    if keep.all():
        return table, raw
    log.info("dropping %d window(s) of superseded run versions", int((~keep).sum()))
    return table[keep].reset_index(drop=True), raw[keep] if raw is not None else None


def _append_features(steps: Steps, paths: RetrainPaths, table: pd.DataFrame | None, raw: np.ndarray | None,
                     run_ids: list[str]) -> tuple[pd.DataFrame, np.ndarray | None]:
    """Featurise ``run_ids``, label them from the events file, append them and write the table."""
    new_table, new_raw = steps.featurize(paths.dataset, run_ids)
    if paths.events is not None:
        dates = new_table["run_id"].map(_run_dates(steps, paths.dataset))
        new_table = apply_events(new_table, read_events(paths.events), run_dates=dates)
    table = new_table if table is None else pd.concat([table, new_table], ignore_index=True)
    if new_raw is not None:
        raw = new_raw if raw is None else np.concatenate([raw, new_raw], axis=0)
    fcfg = steps.feature_config()
    write_feature_table(table, paths.features, raw, paths.raw, raw_channels=fcfg.raw_channels,
                        metadata={"config": asdict(fcfg), "updated_by": "retrain"})
    return table, raw


def _run_dates(steps: Steps, dataset: Path) -> dict[str, Any]:
    cat = steps.latest_runs(dataset)
    return {str(r["run_id"]): run_time_of(r) for r in cat.to_dict("records")}


# --------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drop", required=True, type=Path, help="drop folder of new input files")
    p.add_argument("--dataset", required=True, type=Path, help="ingested dataset folder (updated in place)")
    p.add_argument("--features", required=True, type=Path, help="feature table (.parquet; appended to)")
    p.add_argument("--raw", type=Path, default=None, help="raw windows (.npz; needed for a cnn challenger)")
    p.add_argument("--work", required=True, type=Path, help="work folder (challenger models, last_retrain.json)")
    p.add_argument("--lock", type=Path, default=None, help="lock file (default: WORK/retrain.lock)")
    p.add_argument("--events", type=Path, default=None, help="events file with known levels (CSV/Parquet)")
    p.add_argument("--channel-map", type=Path, default=None, help="channel map for vehicle logger files")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="retrain config (default: %(default)s)")
    p.add_argument("--dry-run", action="store_true", help="print the plan; change nothing; exit 4 if nothing new")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_retrain_config(args.config)
    paths = RetrainPaths(drop=args.drop, dataset=args.dataset, features=args.features, raw=args.raw, work=args.work,
                         lock=args.lock, events=args.events)
    outcome = run(cfg, paths, Steps(cfg, channel_map=args.channel_map), dry_run=args.dry_run)
    print(f"retrain: {outcome.message} (exit {outcome.exit_code})")
    for key in ("files_to_ingest", "runs_to_featurize"):
        if key in outcome.details:
            print(f"  {key}: {len(outcome.details[key])}")
    return outcome.exit_code
