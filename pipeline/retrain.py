"""Stage ``retrain``: scheduled retraining with a guarded champion/challenger promotion.

Made for cron. One call:

1. takes the lock (``--lock``, default ``<work>/retrain.lock``): an ``fcntl.flock``
   on the lock file, released by the kernel when the process dies, so a lock
   file left by a killed retrain is stale by construction and is taken over
   (logged); a live holder makes this call exit 75;
2. ingests the files of the drop folder not yet in the dataset (content hash;
   ingest is idempotent), with ``--channel-map`` for vehicle logs;
3. rebuilds features incrementally: only latest runs missing from the feature
   table are featurised and appended; labels for fleet runs come from the
   channel map's label column (via ingest) or from ``--events``
   (:mod:`pipeline.events`); unlabelled windows are kept (for scoring) but never
   trained on;
4. trains a challenger (:func:`pipeline.train.run`) and evaluates challenger and
   current champion (``models:/adhesion-classifier@champion``) on the same fixed
   benchmark split of the same table (:func:`pipeline.evaluate.evaluate_model`);
5. logs both metric sets and the decision to MLflow, registers the challenger
   as a new version and moves ``champion`` only if the challenger is not worse
   than the champion by more than ``margin`` (``configs/retrain.yaml``).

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
import fcntl
import json
import logging
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, REPO_ROOT, load_config

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "retrain.yaml"
EXIT_PROMOTED, EXIT_ERROR, EXIT_KEPT, EXIT_NOTHING_NEW, EXIT_LOCKED = 0, 1, 3, 4, 75
DROP_SUFFIXES = (".parquet", ".csv", ".mat", ".h5", ".hdf5", ".txt")


@dataclass(frozen=True)
class RetrainConfig:
    """Settings of the retrain stage (``configs/retrain.yaml``)."""

    model: str = "gradient_boosting"
    benchmark_split: str = "repeat_track"
    metric: str = "macro_f1"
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


def _repo_path(p: str | Path) -> Path:
    p = Path(p)
    return p if p.is_absolute() else REPO_ROOT / p


# --------------------------------------------------------------------------- lock
class LockedError(RuntimeError):
    """Another process holds the retrain lock."""


class RetrainLock:
    """An exclusive, non-blocking ``flock`` on ``path``, holding ``{pid, host, started}``.

    The kernel drops the lock when its holder dies, so a leftover file never
    blocks a later retrain (it is reported as stale and taken over).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd: int | None = None
        self.stale_holder: dict | None = None

    def acquire(self) -> "RetrainLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise LockedError(f"{self.path}: another retrain holds the lock "
                              f"(pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
                              f"since {holder.get('started', '?')})") from None
        previous = _read_holder(fd)
        if previous:
            self.stale_holder = previous
            log.warning("%s: stale lock of pid %s (started %s) taken over", self.path, previous.get("pid"),
                        previous.get("started"))
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # an empty file = released cleanly
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "RetrainLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> dict:
    try:
        raw = os.pread(fd, 4096, 0)
        return json.loads(raw) if raw.strip() else {}
    except (OSError, ValueError):
        return {"pid": "?"}


# --------------------------------------------------------------------------- decision
@dataclass(frozen=True)
class Decision:
    """Whether to move ``champion`` to the challenger, and why."""

    promote: bool
    reason: str
    challenger: float
    champion: float | None


def decide(challenger: Mapping[str, Any], champion: Mapping[str, Any] | None, metric: str,
           margin: float) -> Decision:
    """Promote unless the challenger's ``metric`` is below the champion's minus ``margin``.

    Both metric sets must come from the same benchmark split; a NaN or missing
    challenger metric never promotes.
    """
    c = float(challenger.get(metric, math.nan))
    if not math.isfinite(c):
        return Decision(False, f"challenger {metric} is not finite ({c})", c, None)
    if champion is None:
        return Decision(True, "no champion yet", c, None)
    k = float(champion.get(metric, math.nan))
    if not math.isfinite(k):
        return Decision(True, f"champion {metric} is not finite on the benchmark split", c, k)
    if c >= k - margin:
        return Decision(True, f"challenger {metric} {c:.4f} >= champion {k:.4f} - margin {margin:g}", c, k)
    return Decision(False, f"challenger {metric} {c:.4f} < champion {k:.4f} - margin {margin:g}", c, k)


# --------------------------------------------------------------------------- steps (real stages)
class Steps:
    """The stages retrain calls; tests substitute a subclass with stand-ins."""

    def __init__(self, cfg: RetrainConfig, channel_map: str | Path | None = None):
        self.cfg = cfg
        self.channel_map = channel_map

    def pending_files(self, drop: Path, dataset: Path) -> list[Path]:
        """Drop-folder files whose content is not yet in the dataset's catalogue."""
        from pipeline.dataset import read_catalogue
        from pipeline.storage import file_sha256

        if not drop.is_dir():
            raise FileNotFoundError(f"drop folder {drop}: not a folder")
        cat = read_catalogue(dataset)
        known = set(cat["content_sha256"].dropna()) if "content_sha256" in cat and len(cat) else set()
        files = sorted(p for p in drop.rglob("*") if p.is_file() and p.suffix.lower() in DROP_SUFFIXES
                       and not p.name.startswith("."))
        return [p for p in files if file_sha256(p) not in known]

    def ingest(self, files: list[Path], dataset: Path) -> list[str]:
        from pipeline import ingest

        cmap = None
        if self.channel_map:
            from pipeline.adapters import load_channel_map

            cmap = load_channel_map(self.channel_map)
        summary = ingest.run(ingest.load_ingest_config(_repo_path(self.cfg.ingest_config)), list(files), dataset,
                             channel_map=cmap)
        for rec in summary.rejected:
            log.warning("rejected %s: %s", rec.get("file"), rec.get("message"))
        return list(summary.ingested)

    def latest_runs(self, dataset: Path) -> pd.DataFrame:
        from pipeline.dataset import latest_runs, read_catalogue

        return latest_runs(read_catalogue(dataset))

    def featurize(self, dataset: Path, run_ids: list[str]) -> tuple[pd.DataFrame, np.ndarray | None]:
        from pipeline import featurize
        from pipeline.config import load_vehicle

        fcfg = featurize.with_noise_densities(featurize.load_featurize_config(_repo_path(self.cfg.features_config)),
                                              _repo_path(self.cfg.sensors_config))
        vehicle = load_vehicle(_repo_path(self.cfg.vehicle_config))
        res = featurize.run(fcfg, dataset, vehicle, workers=2, run_ids=run_ids)
        return res.table, res.raw

    def train(self, table: pd.DataFrame, raw: np.ndarray | None, out_dir: Path) -> Path:
        from pipeline import train
        from pipeline.model_io import save_model
        from pipeline.splits import load_splits

        tcfg = train.load_train_config(_repo_path(self.cfg.train_config))
        splits = load_splits(_repo_path(self.cfg.splits_config))
        result = train.run(self.cfg.model, tcfg, splits, table, raw)
        save_model(result.model, out_dir)
        return out_dir

    def evaluate(self, model_dir: Path, table: pd.DataFrame, raw: np.ndarray | None) -> dict[str, Any]:
        """Metrics of a model folder on the benchmark split."""
        from pipeline import evaluate
        from pipeline.model_io import load_model
        from pipeline.splits import load_splits

        manifest = json.loads((Path(model_dir) / "manifest.json").read_text())
        ecfg = evaluate.load_evaluate_config(_repo_path(self.cfg.evaluate_config))
        splits = load_splits(_repo_path(self.cfg.splits_config))
        ev = evaluate.evaluate_model(manifest.get("family", self.cfg.model), load_model(model_dir), manifest,
                                     table, raw, splits, ecfg)
        if self.cfg.benchmark_split not in ev.metrics:
            raise ValueError(f"benchmark split {self.cfg.benchmark_split!r} has no labelled windows in the feature "
                             f"table (splits: {', '.join(k for k in ev.metrics if not k.startswith('_'))})")
        return dict(ev.metrics[self.cfg.benchmark_split])

    def champion(self, work: Path) -> tuple[Path, str] | None:
        from pipeline import tracking

        version = tracking.champion_version()
        if version is None:
            return None
        path = tracking.resolve_model(f"models:/{tracking.REGISTERED_MODEL}/{version}", dst=work / f"champion-v{version}")
        return path, str(version)

    def publish(self, challenger_dir: Path, table: pd.DataFrame, raw: np.ndarray | None, decision: Decision,
                challenger: Mapping[str, Any], champion: Mapping[str, Any] | None, champion_version: str | None,
                context: Mapping[str, Any]) -> str:
        """Log both metric sets and the decision; register the challenger; returns its version."""
        from pipeline import tracking
        from pipeline.evaluate import model_input

        mlflow = tracking.mlflow_module()
        manifest = json.loads((challenger_dir / "manifest.json").read_text())
        X = model_input(None, manifest, table.iloc[:5], None if raw is None else raw[:5])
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
        from pipeline import tracking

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
        lock = RetrainLock(paths.lock or paths.work / "retrain.lock").acquire()
    except LockedError as exc:
        return Outcome(EXIT_LOCKED, str(exc))
    try:
        return _retrain(cfg, paths, steps)
    finally:
        lock.release()


def _read_features(paths: RetrainPaths) -> tuple[pd.DataFrame | None, np.ndarray | None]:
    if not paths.features.exists():
        return None, None
    table = pd.read_parquet(paths.features)
    raw = None
    if paths.raw is not None and paths.raw.exists():
        from pipeline.featurize import load_raw_windows

        raw, run_ids = load_raw_windows(paths.raw)
        if len(run_ids) != len(table) or not np.array_equal(run_ids, table["run_id"].to_numpy(str)):
            raise ValueError(f"{paths.raw}: raw windows do not match the rows of {paths.features} (rebuild features)")
    return table, raw


def _missing_runs(steps: Steps, dataset: Path, table: pd.DataFrame | None) -> list[str]:
    cat = steps.latest_runs(dataset)
    have = set(table["run_id"].astype(str)) if table is not None else set()
    return sorted(set(cat["run_id"].astype(str)) - have) if len(cat) else []


def _plan(cfg: RetrainConfig, paths: RetrainPaths, steps: Steps) -> Outcome:
    files = steps.pending_files(paths.drop, paths.dataset)
    table, _ = _read_features(paths)
    missing = _missing_runs(steps, paths.dataset, table) if paths.dataset.exists() else []
    details = {"files_to_ingest": [str(p) for p in files], "runs_to_featurize": missing}
    if not files and not missing:
        return Outcome(EXIT_NOTHING_NEW, "dry run: nothing new (no pending drop files, features up to date)",
                       details=details)
    return Outcome(EXIT_PROMOTED, f"dry run: would ingest {len(files)} file(s), featurise at least {len(missing)} "
                   f"run(s), train a {cfg.model} challenger and compare it on {cfg.benchmark_split} "
                   f"({cfg.metric}, margin {cfg.margin:g})", details=details)


def _retrain(cfg: RetrainConfig, paths: RetrainPaths, steps: Steps) -> Outcome:
    from pipeline.storage import atomic_path, write_json_atomic, write_parquet_atomic

    t0 = time.perf_counter()
    files = steps.pending_files(paths.drop, paths.dataset)
    ingested = steps.ingest(files, paths.dataset) if files else []
    table, raw = _read_features(paths)
    if table is not None:  # runs superseded by a later version (ingest's -v2 ...) leave the table
        latest = set(steps.latest_runs(paths.dataset)["run_id"].astype(str))
        keep = table["run_id"].astype(str).isin(latest).to_numpy()
        if not keep.all():
            log.info("dropping %d window(s) of superseded run versions", int((~keep).sum()))
            table = table[keep].reset_index(drop=True)
            raw = raw[keep] if raw is not None else None
    missing = _missing_runs(steps, paths.dataset, table)
    if not missing:
        return Outcome(EXIT_NOTHING_NEW, f"nothing new: {len(files)} drop file(s), {len(ingested)} new run(s), "
                       f"features up to date", details={"ingested": ingested})
    new_table, new_raw = steps.featurize(paths.dataset, missing)
    if paths.events is not None:
        from pipeline.events import apply_events, read_events

        dates = new_table["run_id"].map(_run_dates(steps, paths.dataset))
        new_table = apply_events(new_table, read_events(paths.events), run_dates=dates)
    table = new_table if table is None else pd.concat([table, new_table], ignore_index=True)
    if new_raw is not None:
        raw = new_raw if raw is None else np.concatenate([raw, new_raw], axis=0)
    write_parquet_atomic(table, paths.features, metadata={"stage": "features", "updated_by": "retrain"})
    if paths.raw is not None and raw is not None:
        with atomic_path(paths.raw, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, raw=raw, run_id=table["run_id"].to_numpy(str))

    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ") + f"-{os.getpid()}"
    # Folder named model_dir: MLflow keeps the artifact under its basename, and
    # pipeline.tracking.resolve_model looks for artifacts/model_dir.
    challenger_dir = steps.train(table, raw, paths.work / f"challenger-{stamp}" / "model_dir")
    ch_metrics = steps.evaluate(challenger_dir, table, raw)
    champ = steps.champion(paths.work)
    champ_metrics = steps.evaluate(champ[0], table, raw) if champ else None
    decision = decide(ch_metrics, champ_metrics, cfg.metric, cfg.margin)
    bench_runs = sorted(set(table["run_id"].astype(str)))  # same table for both models
    context = {"ingested_runs": len(ingested), "featurized_runs": len(missing), "benchmark_split": cfg.benchmark_split,
               "benchmark_windows": int(ch_metrics.get("n_windows", -1)), "table_runs": len(bench_runs)}
    version = steps.publish(challenger_dir, table, raw, decision, ch_metrics, champ_metrics,
                            champ[1] if champ else None, context)
    if decision.promote:
        steps.promote(version)
    details = {"decision": asdict(decision), "challenger": ch_metrics, "champion": champ_metrics,
               "challenger_version": version, "champion_version": champ[1] if champ else None,
               "elapsed_s": time.perf_counter() - t0, **context}
    write_json_atomic(details, paths.work / "last_retrain.json")
    if decision.promote:
        return Outcome(EXIT_PROMOTED, f"promoted version {version}: {decision.reason}", decision, details)
    return Outcome(EXIT_KEPT, f"kept champion version {champ[1] if champ else '?'} (challenger registered as "
                   f"version {version}): {decision.reason}", decision, details)


def _run_dates(steps: Steps, dataset: Path) -> dict[str, Any]:
    from pipeline.report import run_time_of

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
