"""Metrics of trained models on the leak-free splits of a feature table (no files, no MLflow).

:func:`evaluate_model` is what the evaluate stage and scheduled retraining both
call: for each split (``configs/splits.yaml``) ``accuracy``, ``macro_f1``,
per-class recall, the confusion matrix, low-adhesion detection at <= 2 % false
alarms, and the step-detection delays. Settings: ``configs/evaluate.yaml``
(:class:`EvaluateConfig`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from models import metrics
from models.labels import is_low_adhesion
from pipeline.config import CONFIG_DIR, load_config
from pipeline.model_io import LoadedModel, ModelInput, model_input
from pipeline.splits import SplitConfig, split_views

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "evaluate.yaml"


@dataclass(frozen=True)
class EvaluateConfig:
    max_false_alarm_rate: float = 0.02
    sustained_windows: int = 3
    models: list[str] = field(default_factory=lambda: ["threshold", "gradient_boosting", "cnn"])

    def __post_init__(self) -> None:
        if not 0.0 < self.max_false_alarm_rate < 1.0:
            raise ValueError(f"max_false_alarm_rate must be in (0, 1), got {self.max_false_alarm_rate!r}")
        if self.sustained_windows < 1:
            raise ValueError("sustained_windows must be >= 1")


def load_evaluate_config(path: str | Path = DEFAULT_CONFIG) -> EvaluateConfig:
    return load_config(EvaluateConfig, path)


def split_metrics(y_true: np.ndarray, proba: np.ndarray, classes: np.ndarray, cfg: EvaluateConfig) -> dict[str, Any]:
    """Classification and low-adhesion detection metrics of one split."""
    pred = classes[np.argmax(proba, axis=1)]
    out = metrics.classification_report(y_true, pred, proba, classes, cfg.max_false_alarm_rate)
    det = out["low_adhesion_detection"]
    out["low_adhesion_detection_rate"] = det["detection_rate"]
    out["low_adhesion_false_alarm_rate"] = det["false_alarm_rate"]
    return out


def step_delays(table: pd.DataFrame, pred: np.ndarray, cfg: EvaluateConfig, rows: np.ndarray) -> pd.DataFrame:
    """Detection delay of every step run among ``rows``: one row per run (NaN: never detected)."""
    sub = table.iloc[rows]
    out = []
    steps = sub[sub["scenario"].astype(str).str.startswith("step") & sub["level_change_s"].notna()]
    for run_id, g in steps.groupby("run_id", sort=True):
        order = np.argsort(g["window_start_s"].to_numpy())
        idx = g.index.to_numpy()[order]
        low = is_low_adhesion(pred[table.index.get_indexer(idx)])
        d = metrics.step_detection_delay(
            g["window_end_s"].to_numpy()[order], g["window_end_m"].to_numpy()[order], low,
            step_time_s=float(g["level_change_s"].iloc[0]), consecutive=cfg.sustained_windows)
        out.append({"run_id": run_id, "speed_m_s": float(g["speed_m_s"].iloc[0]), **d.as_dict()})
    return pd.DataFrame(out)


@dataclass
class ModelEvaluation:
    name: str
    metrics: dict[str, dict[str, Any]]
    delays: pd.DataFrame
    proba: np.ndarray
    classes: np.ndarray


def evaluate_model(name: str, model, manifest: dict[str, Any], table: pd.DataFrame, raw: np.ndarray | None,
                   splits: SplitConfig, cfg: EvaluateConfig) -> ModelEvaluation:
    """All split metrics of one model (pure: no files); its input is built from its manifest's contract."""
    X = model_input(ModelInput.from_manifest(manifest), table, raw)
    proba = np.asarray(model.predict_proba(X), dtype=float)
    ood = model.ood_scores(X) if hasattr(model, "ood_scores") else None  # a LoadedModel with a detector
    classes = np.asarray(model.classes_)
    pred = classes[np.argmax(proba, axis=1)]
    views = split_views(table, splits)
    y = table["label"].to_numpy()
    result: dict[str, dict[str, Any]] = {}
    for split, rows in views.items():
        rows = rows[~pd.isna(y[rows])]
        if len(rows) == 0:
            continue
        result[split] = split_metrics(y[rows].astype(int), proba[rows], classes, cfg)
        if ood is not None:  # share of the split's windows its OOD detector flags (models/ood.py)
            result[split]["ood_flag_rate"] = float(np.mean(ood[1][rows]))
    eval_rows = np.unique(np.concatenate([views[k] for k in ("repeat_track", "unseen_track") if k in views]
                                         or [np.zeros(0, dtype=int)]))
    delays = step_delays(table, pred, cfg, eval_rows)
    finite = delays["delay_s"].dropna() if len(delays) else pd.Series(dtype=float)
    for split_name in list(result):
        if "@" not in split_name and not split_name.startswith("misaligned"):
            rows_in = set(table.iloc[views[split_name]]["run_id"])
            d = delays[delays["run_id"].isin(rows_in)] if len(delays) else delays
            result[split_name]["step_detection_delay_s"] = _median(d["delay_s"]) if len(d) else float("nan")
            result[split_name]["step_detection_delay_m"] = _median(d["delay_m"]) if len(d) else float("nan")
            result[split_name]["step_runs_detected"] = f"{int(d['delay_s'].notna().sum())}/{len(d)}" if len(d) else "0/0"
    summary = {"step_detection_delay_s": _median(finite) if len(finite) else float("nan"),
               "step_detection_delay_m": _median(delays["delay_m"].dropna()) if len(delays) else float("nan")}
    result["_all"] = summary
    return ModelEvaluation(name=name, metrics=result, delays=delays, proba=proba, classes=classes)


def _median(values) -> float:
    values = pd.Series(values, dtype=float).dropna()
    return float(values.median()) if len(values) else float("nan")


def to_metrics_json(evals: list[ModelEvaluation]) -> dict[str, Any]:
    """``{model: {split: {...}, step_detection_delay_s: median, ...}}`` with JSON-safe values."""
    out: dict[str, Any] = {}
    for ev in evals:
        m = {k: v for k, v in ev.metrics.items() if k != "_all"}
        m.update(ev.metrics.get("_all", {}))
        out[ev.name] = _json_safe(m)
    return out


#: the main splits of the DVC summary (``metrics/summary.json``), when present
SUMMARY_SPLITS = ("repeat_track", "unseen_track", "misaligned_1s")
#: the split whose detection and false alarms the summary reports
DETECTION_SPLIT = "unseen_track"


def summary_metrics(metrics_json: dict[str, Any]) -> dict[str, Any]:
    """The short DVC metrics (``metrics/summary/<model>.json``) from the detailed metrics.

    Per model: ``macro_f1_worst`` (the lowest macro-F1 over every split,
    sub-splits such as ``unseen_track@200kmh`` included) and ``worst_split`` (its
    name), ``macro_f1`` on each split of :data:`SUMMARY_SPLITS`, the low-adhesion
    ``detection_rate`` and ``false_alarm_rate`` on :data:`DETECTION_SPLIT` at the
    threshold fixed by ``max_false_alarm_rate`` (configs/evaluate.yaml), and the
    median ``step_delay_s`` [s]. About six numbers per model, so that
    ``dvc metrics show`` and ``dvc exp show`` fit a terminal; the detail stays in
    ``metrics/evaluate.json``.
    """
    out: dict[str, Any] = {}
    for model, m in metrics_json.items():
        f1 = {k: v["macro_f1"] for k, v in m.items() if isinstance(v, dict) and v.get("macro_f1") is not None}
        worst = min(f1, key=lambda k: (f1[k], k)) if f1 else None
        s: dict[str, Any] = {"macro_f1_worst": f1.get(worst), "worst_split": worst}
        s["macro_f1"] = {k: f1[k] for k in SUMMARY_SPLITS if k in f1}
        det = m.get(DETECTION_SPLIT, {}) if isinstance(m.get(DETECTION_SPLIT), dict) else {}
        s["detection_rate"] = det.get("low_adhesion_detection_rate")
        s["false_alarm_rate"] = det.get("low_adhesion_false_alarm_rate")
        s["step_delay_s"] = m.get("step_detection_delay_s")
        out[model] = _json_safe(s)
    return out


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not np.isfinite(obj) else round(float(obj), 6)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def run(cfg: EvaluateConfig, splits: SplitConfig, table: pd.DataFrame, raw: np.ndarray | None,
        models_dir: Path) -> list[ModelEvaluation]:
    """Evaluate every configured model folder under ``models_dir`` that exists."""
    evals = []
    for name in cfg.models:
        folder = models_dir / name
        if not folder.exists():
            log.warning("model %s: %s not found, skipped", name, folder)
            continue
        model = LoadedModel.load(folder)
        evals.append(evaluate_model(name, model, model.manifest, table, raw, splits, cfg))
    if not evals:
        raise ValueError(f"{models_dir}: no trained model folder among {', '.join(cfg.models)}")
    return evals


def format_summary(metrics_json: dict[str, Any]) -> str:
    """A plain table: model x split macro-F1 / accuracy / low-adhesion detection."""
    keys = ["repeat_track", "unseen_track", "repeat_track@100kmh", "repeat_track@200kmh",
            "unseen_track@100kmh", "unseen_track@200kmh", "misaligned_0.1s", "misaligned_1s"]
    lines = [f"{'model':18s} {'split':22s} {'macro_f1':>8s} {'acc':>6s} {'det@2%FA':>8s}"]
    for model, m in metrics_json.items():
        for k in keys:
            if k in m:
                s = m[k]
                det = s.get("low_adhesion_detection_rate")
                lines.append(f"{model:18s} {k:22s} {s['macro_f1']:8.3f} {s['accuracy']:6.3f} "
                             f"{(det if det is not None else float('nan')):8.3f}")
        lines.append(f"{model:18s} {'step delay (median)':22s} {m.get('step_detection_delay_s')!s:>8s} s")
    return "\n".join(lines)
