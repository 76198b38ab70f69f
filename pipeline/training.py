"""Fitting a classifier family on the training split of a feature table (no files, no MLflow).

:func:`run` is what the train stage and scheduled retraining both call:
training rows (train split, labelled, majority level above the configured
fraction), the model's input built by :func:`pipeline.model_io.model_input`
from the family's input contract, and a fit grouped by run. Settings:
``configs/train.yaml`` (:class:`TrainConfig`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from models.factory import FAMILIES, make_model, model_class
from models.ood import AGGREGATES, MahalanobisOOD
from pipeline.config import CONFIG_DIR, ConfigError, build_dataclass, read_yaml
from pipeline.feature_config import SPEED_CHANNEL, SensorSet, channels_of_columns, column_channels, kbf_channels
from pipeline.model_io import ModelInput, feature_columns_of, model_input
from pipeline.splits import SplitConfig, assign_splits

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "train.yaml"
MODEL_NAMES = tuple(FAMILIES)


@dataclass(frozen=True)
class ThresholdSettings:
    feature: str = "sg_magnitude__bogie1_lateral_acc_m_s2"


@dataclass(frozen=True)
class GradientBoostingSettings:
    max_iter: int = 300
    learning_rate: float = 0.08
    max_leaf_nodes: int = 31
    min_samples_leaf: int = 20
    l2_regularization: float = 1.0
    max_features: float = 1.0  # share of the features each split considers
    calibration: str = "isotonic"
    cv: int = 3          # calibration folds; 1: one grouped hold-out split (models/classifier.py)
    ordinal: bool = False  # one binary booster per level threshold (Frank & Hall; models/classifier.py)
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
class OODSettings:
    """The out-of-distribution detector fitted beside every model (models/ood.py)."""

    quantile: float = 0.99             # threshold: this quantile of the validation windows' distances
    validation_fraction: float = 0.2   # share of the training runs held out to set it
    holdout_by: str = "run"            # run | vehicle: what is held out whole (vehicle: runs without one by run)
    consistency: bool = False          # also the KBF innovation part (models/ood.py) where the set has its channels
    cross_fit: bool = False            # threshold from every group held out once (MahalanobisOOD.fit_cross)
    aggregate: str = "window"          # window | run: the consistency part flags windows, or runs by their median
    feature_aggregate: str = "window"  # the same for the feature-space part

    def __post_init__(self) -> None:
        if not 0.5 <= self.quantile < 1.0 or not 0.0 < self.validation_fraction < 1.0:
            raise ValueError(f"ood: quantile must be in [0.5, 1) and validation_fraction in (0, 1), got {self!r}")
        if self.holdout_by not in ("run", "vehicle"):
            raise ValueError(f"ood.holdout_by must be run or vehicle, got {self.holdout_by!r}")
        for key in ("aggregate", "feature_aggregate"):
            if getattr(self, key) not in AGGREGATES:
                raise ValueError(f"ood.{key} must be one of {', '.join(AGGREGATES)}, got {getattr(self, key)!r}")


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
    ood: OODSettings = field(default_factory=OODSettings)
    #: per sensor set, keys of ``gradient_boosting`` that differ for that set's model
    gradient_boosting_by_set: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        known = {f.name for f in dataclasses.fields(GradientBoostingSettings)}
        for name, over in self.gradient_boosting_by_set.items():
            if not isinstance(over, dict) or set(over) - known:
                raise ValueError(f"gradient_boosting_by_set.{name}: expected a mapping of gradient_boosting keys "
                                 f"({', '.join(sorted(known))}), got {over!r}")
        if not 0.5 <= self.min_label_fraction <= 1.0:
            raise ValueError(f"min_label_fraction must be in [0.5, 1], got {self.min_label_fraction!r}")


#: the key by which a train config names the file it overrides (:func:`read_with_base`)
BASE_KEY = "base"


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s keys replaced; mappings are merged key by key, everything else replaced."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def read_with_base(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The YAML mapping of ``path``, where a top-level ``base: FILE`` (relative to it) names a config whose
    keys this one overrides: mappings key by key (``gradient_boosting: {ordinal: true}`` changes one setting),
    anything else whole (configs/train_fleet.yaml). A base may have a base; a cycle is a ConfigError."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"{path}: base cycle: {' -> '.join(map(str, (*_seen, path)))}")
    data = read_yaml(path)
    if BASE_KEY not in data:
        return data
    base = data.pop(BASE_KEY)
    if not isinstance(base, str):
        raise ConfigError(f"{path}: {BASE_KEY}: expected a file name, got {base!r}")
    return _merged(read_with_base(path.parent / base, (*_seen, path)), data)


def load_train_config(path: str | Path = DEFAULT_CONFIG) -> TrainConfig:
    """The train config of ``path``; it may override a ``base`` file (:func:`read_with_base`)."""
    return build_dataclass(TrainConfig, read_with_base(path), source=str(path))


def feature_columns(table: pd.DataFrame, cfg: TrainConfig) -> list[str]:
    """The tabular model inputs: numeric columns with a configured prefix, plus the extras."""
    cols = [c for c in table.columns if any(c.startswith(p) for p in cfg.feature_prefixes)]
    cols += [c for c in cfg.extra_features if c in table.columns and c not in cols]
    return [c for c in cols if pd.api.types.is_numeric_dtype(table[c])]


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


def build_model(name: str, cfg: TrainConfig, n_channels: int | None = None, columns: list[str] | None = None,
                sensor_set: str | None = None):
    """A fresh, unfitted estimator of family ``name`` with the configured settings (for ``sensor_set``).

    ``columns`` fixes the gradient-boosting model's inputs to the feature columns chosen by
    :func:`feature_columns` (its own default would drop the extras such as ``speed_m_s``).
    """
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}: expected one of {', '.join(MODEL_NAMES)}")
    params: dict[str, Any] = asdict(getattr(cfg, name))
    if name == "gradient_boosting" and sensor_set in cfg.gradient_boosting_by_set:
        params = asdict(dataclasses.replace(cfg.gradient_boosting, **cfg.gradient_boosting_by_set[sensor_set]))
    if name == "cnn":
        params["n_channels"] = n_channels
    if name == "gradient_boosting" and columns is not None:
        params["feature_columns"] = list(columns)
    return make_model(name, random_state=cfg.random_state, **params)


@dataclass
class TrainResult:
    model: Any
    name: str
    input: ModelInput  #: the model's input contract (for its manifest)
    n_train: int
    fit_seconds: float
    train_accuracy: float
    ood: MahalanobisOOD | None = None  #: the out-of-distribution detector (None: not fitted)


def set_columns(name: str, columns: list[str], sensor_set: SensorSet, feature_config: Mapping[str, Any] | None,
                table: pd.DataFrame) -> list[str]:
    """The feature columns of ``columns`` that ``sensor_set``'s channels compute; ValueError when it cannot train.

    A set whose columns hold no finite value (its channels are not in the training runs, e.g.
    ``body_imu`` before the simulator records a body yaw rate) is refused in one line.
    """
    if feature_config is None:
        raise ValueError(f"sensor set {sensor_set.name}: the feature table records no features config "
                         f"(rebuild it with `adhesion features`)")
    if model_class(name).input_kind == "raw":
        lacking = [c for c in feature_config.get("raw_channels") or [] if c not in sensor_set.channels]
        if lacking:
            raise ValueError(f"{name} for sensor set {sensor_set.name}: its raw channels {', '.join(lacking)} "
                             f"are not in the set (configs/features.yaml raw_channels)")
        return columns
    cols = sensor_set.columns(columns, feature_config)
    needs = column_channels(feature_config)
    filled = {ch for c in cols if np.isfinite(pd.to_numeric(table[c], errors="coerce")).any() for ch in needs[c]}
    absent = [ch for ch in sensor_set.channels if ch != SPEED_CHANNEL and ch not in filled]
    if absent or not cols:
        raise ValueError(f"sensor set {sensor_set.name}: no training run records {', '.join(absent) or 'its channels'} "
                         f"(every feature column of it is NaN): cannot train a model for this set")
    return cols


#: relative cost of one fit, to start the costliest first on a pool (longest-processing-time order) [-]
FIT_COST = {"cnn": 2, "gradient_boosting": 1, "threshold": 0}


def run(name: str, cfg: TrainConfig, splits: SplitConfig, table: pd.DataFrame,
        raw: np.ndarray | None = None, feature_config: Mapping[str, Any] | None = None,
        sensor_set: SensorSet | None = None, diagnostics: bool = True) -> TrainResult:
    """Fit model ``name`` on the training rows of ``table`` (pure: no files, no MLflow).

    ``feature_config`` (``asdict`` of the :class:`pipeline.feature_config.FeaturizeConfig` that
    built ``table``) goes into the model's input contract, so scoring can refuse other features.
    ``sensor_set``: fit on the columns its channels compute (None: every feature column); the
    set's name and the channels the model reads go into the contract. An out-of-distribution
    detector (:mod:`models.ood`) is fitted on the same inputs: on the training runs less a held-out
    ``cfg.ood.validation_fraction`` of them, whose distances set its threshold. ``diagnostics=False``
    (the ``unseen_family`` fold refits, which report their detector's flag rate) skips the training
    accuracy (NaN): the fitted model is the same.
    """
    columns = feature_columns(table, cfg)
    if sensor_set is not None:
        columns = set_columns(name, columns, sensor_set, feature_config, table)
    idx = training_rows(table, splits, cfg, name)
    n_inputs = int(np.prod(raw.shape[1:])) if raw is not None else None
    spec = ModelInput.for_family(name, columns, feature_config, n_inputs=n_inputs)
    X_all = model_input(spec, table, raw)
    X = X_all.iloc[idx] if isinstance(X_all, pd.DataFrame) else X_all[idx]
    y = table["label"].to_numpy()[idx].astype(int)
    n_channels = raw.shape[1] if (name == "cnn" and raw is not None) else None
    model = build_model(name, cfg, n_channels=n_channels, columns=columns,
                        sensor_set=sensor_set.name if sensor_set else None)
    t0 = time.perf_counter()
    # Windows of one run are correlated: calibration folds and the CNN's early-stopping
    # split must keep whole runs on one side.
    groups = table["run_id"].to_numpy()[idx]
    model.fit(X, y, groups=groups)
    fit_s = time.perf_counter() - t0
    acc = float(np.mean(model.predict(X) == y)) if diagnostics else float("nan")
    if feature_config is not None:  # the set and the channels the fitted model reads
        used = list(feature_config.get("raw_channels") or []) if spec.kind == "raw" else \
            list(channels_of_columns(feature_columns_of(model) or columns, feature_config))
        spec = dataclasses.replace(spec, sensor_set_name=sensor_set.name if sensor_set else None,
                                   channels=tuple(used))
    # the detector reads what the model reads (its manifest records those columns: the threshold reads one)
    X_ood = X[feature_columns_of(model)] if isinstance(X, pd.DataFrame) and feature_columns_of(model) else X
    ood = fit_ood(np.asarray(X_ood, dtype=float), ood_groups(table.iloc[idx], cfg), cfg,
                  n_raw_channels=raw.shape[1] if spec.kind == "raw" else 0,
                  consistency=consistency_table(table.iloc[idx], cfg, sensor_set, feature_config),
                  runs=table["run_id"].astype(str).to_numpy()[idx])
    return TrainResult(model=model, name=name, input=spec, n_train=len(idx), fit_seconds=fit_s,
                       train_accuracy=acc, ood=ood)


def ood_groups(rows: pd.DataFrame, cfg: TrainConfig) -> np.ndarray:
    """What the OOD threshold holds out whole per training row: the run, or its vehicle (``ood.holdout_by``)."""
    runs = rows["run_id"].astype(str).to_numpy()
    if cfg.ood.holdout_by != "vehicle" or "vehicle_id" not in rows:
        return runs
    veh = rows["vehicle_id"]
    return np.where(veh.notna(), "vehicle:" + veh.astype(str), runs)


def consistency_table(rows: pd.DataFrame, cfg: TrainConfig, sensor_set: SensorSet | None,
                      feature_config: Mapping[str, Any] | None) -> pd.DataFrame | None:
    """The KBF innovation columns (``ood_*``) of the training rows, where the set records the KBF's channels."""
    cols = [c for c in rows.columns if c.startswith("ood_") and np.isfinite(rows[c].to_numpy(float)).any()]
    kbf_in = feature_config is None or sensor_set is None or set(kbf_channels(feature_config)) <= set(sensor_set.channels)
    return rows[cols] if cfg.ood.consistency and cols and kbf_in else None


def fit_ood(X: np.ndarray, groups: np.ndarray, cfg: TrainConfig, n_raw_channels: int = 0,
            consistency: pd.DataFrame | None = None, runs: np.ndarray | None = None) -> MahalanobisOOD | None:
    """The OOD detector on ``X`` (training windows): fitted on most groups, threshold on the held-out rest.

    Groups (runs or vehicles, :func:`ood_groups`) are held out whole (seeded by ``random_state``);
    None when there are fewer than two. ``consistency`` (the rows' ``ood_*`` columns): the
    model-mismatch part is fitted on the same split (:meth:`MahalanobisOOD.with_consistency`).
    ``runs`` (the run of each row; None: the groups): the run thresholds come from the held-out runs'
    medians, and each part is aggregated as ``ood.aggregate`` / ``ood.feature_aggregate`` say.
    """
    uniq = np.unique(groups)
    if len(uniq) < 2:
        return None
    runs = np.asarray(groups if runs is None else runs)
    if cfg.ood.cross_fit:  # every group held out once (group K-fold, k = 1 / validation_fraction)
        k, q, seed = int(round(1.0 / cfg.ood.validation_fraction)), cfg.ood.quantile, cfg.random_state
        det = MahalanobisOOD.fit_cross(X, groups, q, k, seed, n_raw_channels=n_raw_channels, runs=runs)
        if consistency is not None:
            part = MahalanobisOOD.fit_cross(consistency.to_numpy(float), groups, q, k, seed, runs=runs)
            det = det.with_consistency(part, consistency.columns)
    else:
        rng = np.random.default_rng(cfg.random_state)
        n_val = min(len(uniq) - 1, max(1, int(round(cfg.ood.validation_fraction * len(uniq)))))
        val = np.isin(groups, rng.permutation(uniq)[:n_val])
        det = MahalanobisOOD.fit(X[~val], X[val], quantile=cfg.ood.quantile, n_raw_channels=n_raw_channels,
                                 runs_val=runs[val])
        if consistency is not None:
            C = consistency.to_numpy(float)
            det = det.with_consistency(MahalanobisOOD.fit(C[~val], C[val], quantile=cfg.ood.quantile,
                                                          runs_val=runs[val]), consistency.columns)
    return det.with_aggregate(cfg.ood.feature_aggregate, cfg.ood.aggregate)
