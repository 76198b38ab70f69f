"""Stage ``train``: fit one classifier family on the training split of the feature table.

Inputs: ``--features`` (feature table), ``--raw`` (raw windows, for the CNN),
``configs/train.yaml`` and ``configs/splits.yaml``. Output: ``--out DIR``, a
model folder in :mod:`pipeline.model_io` format plus ``mlflow.json`` (the MLflow
run id and registry version: the small DVC-tracked file that links the DVC and
MLflow lineages). Logs the resolved config, the git revision, the features'
DVC hash, training metrics and the model (with its signature) to MLflow.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, load_config
from pipeline.splits import DEFAULT_SPLITS, SplitConfig, assign_splits, load_splits

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "train.yaml"
MODEL_NAMES = ("threshold", "gradient_boosting", "cnn")


@dataclass(frozen=True)
class ThresholdSettings:
    feature: str = "sg_magnitude__bogie1_lateral_acc_m_s2"


@dataclass(frozen=True)
class GradientBoostingSettings:
    max_iter: int = 300
    learning_rate: float = 0.08
    max_leaf_nodes: int = 31
    l2_regularization: float = 1.0
    calibration: str = "isotonic"
    n_threads: int = 1


@dataclass(frozen=True)
class CNNSettings:
    max_epochs: int = 25
    batch_size: int = 128
    lr: float = 0.002
    patience: int = 4
    validation_fraction: float = 0.15
    n_threads: int = 1


@dataclass(frozen=True)
class TrainConfig:
    random_state: int = 0
    feature_prefixes: list[str] = field(default_factory=lambda: ["sg_magnitude__", "kbf_"])
    extra_features: list[str] = field(default_factory=lambda: ["speed_m_s"])
    min_label_fraction: float = 0.8
    register: bool = True
    threshold: ThresholdSettings = field(default_factory=ThresholdSettings)
    gradient_boosting: GradientBoostingSettings = field(default_factory=GradientBoostingSettings)
    cnn: CNNSettings = field(default_factory=CNNSettings)

    def __post_init__(self) -> None:
        if not 0.5 <= self.min_label_fraction <= 1.0:
            raise ValueError(f"min_label_fraction must be in [0.5, 1], got {self.min_label_fraction!r}")


def load_train_config(path: str | Path = DEFAULT_CONFIG) -> TrainConfig:
    return load_config(TrainConfig, path)


def feature_columns(table: pd.DataFrame, cfg: TrainConfig) -> list[str]:
    """The tabular model inputs: numeric columns with a configured prefix, plus the extras."""
    cols = [c for c in table.columns if any(c.startswith(p) for p in cfg.feature_prefixes)]
    cols += [c for c in cfg.extra_features if c in table.columns and c not in cols]
    return [c for c in cols if pd.api.types.is_numeric_dtype(table[c])]


def model_inputs(name: str, table: pd.DataFrame, raw: np.ndarray | None, columns: list[str]):
    """X for model family ``name``: the feature columns, or the flattened raw windows for the CNN."""
    if name == "cnn":
        if raw is None:
            raise ValueError("the cnn model needs the raw windows (--raw)")
        if len(raw) != len(table):
            raise ValueError(f"raw windows ({len(raw)}) and feature rows ({len(table)}) do not match")
        return raw.reshape(len(raw), -1)
    return table[columns]


def training_rows(table: pd.DataFrame, splits: SplitConfig, cfg: TrainConfig, name: str) -> np.ndarray:
    """Row indices used for fitting: the train split, labelled, majority level >= min fraction.

    The threshold baseline is fitted from constant-adhesion runs only, as in the paper.
    """
    if "label" not in table:
        raise ValueError("the feature table has no 'label' column: nothing to train on")
    mask = (assign_splits(table, splits) == "train") & table["label"].notna()
    mask &= table["label_fraction"].astype(float) >= cfg.min_label_fraction
    if name == "threshold":
        mask &= table["scenario"].astype(str).str.startswith("constant")
    idx = np.flatnonzero(mask.to_numpy())
    if len(idx) == 0:
        raise ValueError("no training windows: check configs/splits.yaml against the simulated sections")
    return idx


def build_model(name: str, cfg: TrainConfig, n_channels: int | None = None, columns: list[str] | None = None):
    """A fresh, unfitted estimator of family ``name`` with the configured settings.

    ``columns`` fixes the gradient-boosting model's inputs to the feature columns chosen by
    :func:`feature_columns` (its own default would drop the extras such as ``speed_m_s``).
    """
    from models.factory import make_model

    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}: expected one of {', '.join(MODEL_NAMES)}")
    params: dict[str, Any] = asdict(getattr(cfg, name))
    if name == "cnn":
        params["n_channels"] = n_channels
    if name == "gradient_boosting" and columns is not None:
        params["feature_columns"] = list(columns)
    return make_model(name, random_state=cfg.random_state, **params)


@dataclass
class TrainResult:
    model: Any
    name: str
    columns: list[str]
    n_train: int
    fit_seconds: float
    train_accuracy: float


def run(name: str, cfg: TrainConfig, splits: SplitConfig, table: pd.DataFrame,
        raw: np.ndarray | None = None) -> TrainResult:
    """Fit model ``name`` on the training rows of ``table`` (pure: no files, no MLflow)."""
    columns = feature_columns(table, cfg)
    idx = training_rows(table, splits, cfg, name)
    X_all = model_inputs(name, table, raw, columns)
    X = X_all.iloc[idx] if isinstance(X_all, pd.DataFrame) else X_all[idx]
    y = table["label"].to_numpy()[idx].astype(int)
    n_channels = raw.shape[1] if (name == "cnn" and raw is not None) else None
    model = build_model(name, cfg, n_channels=n_channels, columns=columns)
    t0 = time.perf_counter()
    # Windows of one run are correlated: calibration folds and the CNN's early-stopping
    # split must keep whole runs on one side.
    groups = table["run_id"].to_numpy()[idx]
    model.fit(X, y, groups=groups)
    fit_s = time.perf_counter() - t0
    acc = float(np.mean(model.predict(X) == y))
    return TrainResult(model=model, name=name, columns=columns if name != "cnn" else [], n_train=len(idx),
                       fit_seconds=fit_s, train_accuracy=acc)


def read_inputs(features: Path, raw: Path | None) -> tuple[pd.DataFrame, np.ndarray | None]:
    from pipeline.featurize import load_raw_windows

    table = pd.read_parquet(features)
    raw_arr = None
    if raw is not None:
        raw_arr, run_ids = load_raw_windows(raw)
        if len(run_ids) != len(table) or not np.array_equal(run_ids, table["run_id"].to_numpy(str)):
            raise ValueError(f"{raw}: raw windows do not match the rows of {features} (rebuild features)")
    return table, raw_arr


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--features", required=True, type=Path, help="feature table (.parquet)")
    p.add_argument("--raw", type=Path, default=None, help="raw windows (.npz; needed by the cnn)")
    p.add_argument("--model", required=True, choices=MODEL_NAMES, help="model family")
    p.add_argument("--out", required=True, type=Path, help="model folder to write")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="train config (default: %(default)s)")
    p.add_argument("--splits", type=Path, default=DEFAULT_SPLITS, help="splits config (default: %(default)s)")
    p.add_argument("--no-mlflow", action="store_true", help="do not log to MLflow")


def run_cli(args: argparse.Namespace) -> int:
    from pipeline.model_io import save_model
    from pipeline.storage import write_json_atomic

    cfg = load_train_config(args.config)
    splits = load_splits(args.splits)
    table, raw = read_inputs(args.features, args.raw)
    result = run(args.model, cfg, splits, table, raw)
    save_model(result.model, args.out)
    info: dict[str, Any] = {"model": args.model, "n_train": result.n_train, "fit_seconds": round(result.fit_seconds, 2),
                            "train_accuracy": result.train_accuracy}
    if not args.no_mlflow:
        info.update(log_training(args, cfg, splits, result, table, raw))
    write_json_atomic(info, args.out / "mlflow.json")
    print(f"train {args.model}: {result.n_train} windows, {result.fit_seconds:.1f} s, "
          f"train accuracy {result.train_accuracy:.3f} -> {args.out}"
          + (f" (MLflow run {info.get('mlflow_run_id')}, version {info.get('registry_version')})"
             if 'mlflow_run_id' in info else ""))
    return 0


def log_training(args, cfg: TrainConfig, splits: SplitConfig, result: TrainResult, table: pd.DataFrame,
                 raw: np.ndarray | None) -> dict[str, Any]:
    """Log config, lineage, metrics and the model to MLflow; returns ids for mlflow.json."""
    from pipeline import tracking

    mlflow = tracking.mlflow_module()
    tags = {"stage": "train", "model": result.name, "features_dvc_md5": tracking.dvc_md5(args.features)}
    if args.raw is not None:
        tags["raw_dvc_md5"] = tracking.dvc_md5(args.raw)
    with tracking.tracked_run(f"train-{result.name}", params={"train": asdict(cfg), "splits": asdict(splits),
                                                               "model": result.name}, tags=tags) as mrun:
        mlflow.log_metrics({"train_accuracy": result.train_accuracy, "n_train": result.n_train,
                            "fit_seconds": result.fit_seconds})
        X = model_inputs(result.name, table, raw, result.columns)
        example = X.iloc[:5] if isinstance(X, pd.DataFrame) else X[:5]
        info = tracking.log_model_dir(args.out, example,
                                      registered_model_name=tracking.REGISTERED_MODEL if cfg.register else None)
        out = {"mlflow_run_id": mrun.info.run_id, "model_uri": info.model_uri,
               "tracking_uri": tracking.tracking_uri()}
        version = getattr(info, "registered_model_version", None)
        if version is not None:
            out["registry_version"] = str(version)
        return out
