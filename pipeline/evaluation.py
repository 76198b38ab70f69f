"""Metrics of trained models on the leak-free splits of a feature table (no files, no MLflow).

:func:`evaluate_model` is what the evaluate stage and scheduled retraining both
call: it fixes the decision threshold on P(low) + P(very low) on the validation
windows first (<= 5 % false alarms there), then for each split
(``configs/splits.yaml``) reports ``accuracy``, ``macro_f1``, per-class recall,
the confusion matrix, low-adhesion detection and false alarms at that fixed
threshold, the on-split "oracle" detection (threshold picked on the split itself,
an upper bound only), and the step-detection delays. :func:`run` adds the
``unseen_family`` folds (one refit per fold, :mod:`pipeline.folds`) and
:func:`to_metrics_json` ranks the models by their worst split. Settings:
``configs/evaluate.yaml`` (:class:`EvaluateConfig`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from models import metrics
from models.labels import is_low_adhesion, low_adhesion_score
from pipeline.config import CONFIG_DIR, load_config, repo_path
from pipeline.decision import THRESHOLD_SCOPES, fix_threshold, threshold_groups
from pipeline.folds import FoldPrediction, run_folds
from pipeline.model_io import LoadedModel, ModelInput, model_input
from pipeline.splits import (FAMILY_PREFIX, TEST_SPLITS, Fold, SplitConfig, assign_splits, breakdowns, family_folds,
                             split_views)
from pipeline.training import load_train_config

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "evaluate.yaml"


#: summary keys a champion can be ranked by (higher is better)
CHAMPION_METRICS = ("macro_f1_worst", "detection_rate_worst")


@dataclass(frozen=True)
class EvaluateConfig:
    threshold_false_alarm_rate: float = 0.05
    threshold_scope: str = "pooled"
    oracle_false_alarm_rate: float = 0.02
    sustained_windows: int = 3
    models: list[str] = field(default_factory=lambda: ["threshold", "gradient_boosting", "cnn"])
    champion_metric: str = "macro_f1_worst"
    fold_models: list[str] = field(default_factory=lambda: ["threshold", "gradient_boosting"])
    fold_workers: int = 2
    train_config: str = "configs/train.yaml"

    def __post_init__(self) -> None:
        for name in ("threshold_false_alarm_rate", "oracle_false_alarm_rate"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)!r}")
        if self.sustained_windows < 1:
            raise ValueError("sustained_windows must be >= 1")
        if self.fold_workers < 1:
            raise ValueError("fold_workers must be >= 1")
        if self.threshold_scope not in THRESHOLD_SCOPES:
            raise ValueError(f"threshold_scope must be one of {', '.join(THRESHOLD_SCOPES)}, "
                             f"got {self.threshold_scope!r}")
        if self.champion_metric not in CHAMPION_METRICS:
            raise ValueError(f"champion_metric must be one of {', '.join(CHAMPION_METRICS)} (higher is better), "
                             f"got {self.champion_metric!r}")


def load_evaluate_config(path: str | Path = DEFAULT_CONFIG) -> EvaluateConfig:
    return load_config(EvaluateConfig, path)


def split_metrics(y_true: np.ndarray, proba: np.ndarray, classes: np.ndarray, cfg: EvaluateConfig,
                  threshold: float | None) -> dict[str, Any]:
    """Classification and low-adhesion detection metrics of one split.

    ``low_adhesion_detection`` (and its ``_rate`` / ``_false_alarm_rate``) is at ``threshold``, fixed
    on validation data beforehand; ``low_adhesion_detection_oracle`` picks its threshold on this
    split itself (<= ``oracle_false_alarm_rate``): an upper bound, never a result.
    """
    pred = classes[np.argmax(proba, axis=1)]
    out = metrics.classification_report(y_true, pred, proba, classes, cfg.oracle_false_alarm_rate)
    out["low_adhesion_detection_oracle"] = out.pop("low_adhesion_detection")
    if threshold is None:
        out["low_adhesion_detection"] = None
        out["low_adhesion_detection_rate"] = out["low_adhesion_false_alarm_rate"] = None
        return out
    det = metrics.detection_at_threshold(y_true, low_adhesion_score(proba, classes), threshold,
                                         cfg.threshold_false_alarm_rate)
    out["low_adhesion_detection"] = det.as_dict()
    out["low_adhesion_detection_rate"] = det.detection_rate
    out["low_adhesion_false_alarm_rate"] = det.false_alarm_rate
    return out


def _score_views(views: dict[str, np.ndarray], y: np.ndarray, proba: np.ndarray, classes: np.ndarray,
                 cfg: EvaluateConfig, threshold: float | None,
                 ood_flags: np.ndarray | None = None) -> dict[str, dict[str, Any]]:
    """:func:`split_metrics` of every view (rows into ``y`` and ``proba``) with labelled windows; with
    ``ood_flags`` (per row, the model's OOD detector: models/ood.py) also the share of them it flags."""
    out = {}
    for split, rows in views.items():
        rows = rows[~pd.isna(y[rows])]
        if len(rows):
            out[split] = split_metrics(y[rows].astype(int), proba[rows], classes, cfg, threshold)
            if ood_flags is not None:
                out[split]["ood_flag_rate"] = float(np.mean(ood_flags[rows]))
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
                   splits: SplitConfig, cfg: EvaluateConfig, folds: list[Fold] | None = None,
                   fold_predictions: dict[str, FoldPrediction] | None = None) -> ModelEvaluation:
    """All split metrics of one model (pure: no files); its input is built from its manifest's contract.

    The decision threshold is fixed first, on the validation windows (:func:`fix_threshold`), and
    every split is then scored at it. ``folds`` with ``fold_predictions`` (from
    :func:`pipeline.folds.run_folds`) add the ``unseen_family`` folds, each scored with its own
    fold model at the threshold fixed on its own validation windows.
    """
    X = model_input(ModelInput.from_manifest(manifest), table, raw)
    proba = np.asarray(model.predict_proba(X), dtype=float)
    ood = model.ood.flag(X, extra=table, runs=table["run_id"].astype(str).to_numpy()) \
        if getattr(model, "ood", None) is not None else None  # models/ood.py (a run-aggregated part needs the runs)
    classes = np.asarray(model.classes_)
    pred = classes[np.argmax(proba, axis=1)]
    views = split_views(table, splits)
    y = table["label"].to_numpy()
    val = np.flatnonzero((assign_splits(table, splits) == "validation").to_numpy())
    decision = fix_threshold(y[val], proba[val], classes, cfg.threshold_false_alarm_rate, cfg.threshold_scope,
                             threshold_groups(table, val))
    result = _score_views(views, y, proba, classes, cfg, decision["threshold"],
                          ood_flags=None if ood is None else ood[1])
    eval_rows = np.unique(np.concatenate([views[k] for k in TEST_SPLITS if k in views] or [np.zeros(0, dtype=int)]))
    delays = step_delays(table, pred, cfg, eval_rows)
    finite = delays["delay_s"].dropna() if len(delays) else pd.Series(dtype=float)
    for split_name in list(result):
        if "@" not in split_name and not split_name.startswith("misaligned"):
            rows_in = set(table.iloc[views[split_name]]["run_id"])
            d = delays[delays["run_id"].isin(rows_in)] if len(delays) else delays
            result[split_name]["step_detection_delay_s"] = _median(d["delay_s"]) if len(d) else float("nan")
            result[split_name]["step_detection_delay_m"] = _median(d["delay_m"]) if len(d) else float("nan")
            result[split_name]["step_runs_detected"] = f"{int(d['delay_s'].notna().sum())}/{len(d)}" if len(d) else "0/0"
    summary: dict[str, Any] = {
        "step_detection_delay_s": _median(finite) if len(finite) else float("nan"),
        "step_detection_delay_m": _median(delays["delay_m"].dropna()) if len(delays) else float("nan"),
        "decision_threshold": decision}
    if folds:
        result.update(_fold_metrics(table, y, folds, fold_predictions or {}, cfg, splits.breakdown_min_runs))
        fold_f1 = {f.name: result[f.name]["macro_f1"] for f in folds if f.name in result}
        worst = min(fold_f1, key=lambda k: (fold_f1[k], k)) if fold_f1 else None
        # "value", not "macro_f1": this entry is not a split of its own
        summary["unseen_family_worst"] = {"split": worst, "metric": "macro_f1", "value": fold_f1.get(worst),
                                          "folds_scored": f"{len(fold_f1)}/{len(folds)}"}
    result["_all"] = summary
    return ModelEvaluation(name=name, metrics=result, delays=delays, proba=proba, classes=classes)


def _fold_metrics(table: pd.DataFrame, y: np.ndarray, folds: list[Fold], preds: dict[str, FoldPrediction],
                  cfg: EvaluateConfig, min_runs: int = 1) -> dict[str, dict[str, Any]]:
    """The ``unseen_family`` entries: each fold model on its test windows (and their breakdowns of at least
    ``min_runs`` runs, ``SplitConfig.breakdown_min_runs``)."""
    out: dict[str, dict[str, Any]] = {}
    for fold in folds:
        p = preds.get(fold.name)
        if p is None:
            continue
        n_test = len(fold.test)
        decision = fix_threshold(y[fold.validation], p.proba[n_test:], p.classes, cfg.threshold_false_alarm_rate,
                                 cfg.threshold_scope, threshold_groups(table, fold.validation))
        proba = np.full((len(table), len(p.classes)), np.nan)
        proba[fold.test] = p.proba[:n_test]
        mask = np.zeros(len(table), dtype=bool)
        mask[fold.test] = True
        views = {fold.name: fold.test, **breakdowns(table, fold.name, mask, min_runs)}
        flags = None
        if p.ood_flags is not None:  # the fold model's own OOD detector on its test windows
            flags = np.zeros(len(table), dtype=bool)
            flags[fold.test] = p.ood_flags[:n_test]
        scored = _score_views(views, y, proba, p.classes, cfg, decision["threshold"], ood_flags=flags)
        if fold.name in scored:
            scored[fold.name]["decision_threshold"] = decision
            scored[fold.name]["n_train"] = p.n_train
        out.update(scored)
    return out


def _median(values) -> float:
    values = pd.Series(values, dtype=float).dropna()
    return float(values.median()) if len(values) else float("nan")


def to_metrics_json(evals: list[ModelEvaluation], champion_metric: str = "macro_f1_worst") -> dict[str, Any]:
    """``{model: {split: {...}, step_detection_delay_s: median, ..., selection: {...}}}``, JSON-safe.

    ``selection`` ranks the models by ``champion_metric`` (a key of :func:`summary_metrics`,
    higher is better); a model scored on fewer ``unseen_family`` folds than another (its fold
    trainings switched off) ranks after every complete one, whatever its number: its worst
    split would otherwise leave out the splits that find simulator artefacts.
    """
    out: dict[str, Any] = {}
    for ev in evals:
        m = {k: v for k, v in ev.metrics.items() if k != "_all"}
        m.update(ev.metrics.get("_all", {}))
        out[ev.name] = _json_safe(m)
    n_folds = {name: sum(1 for k in m if k.startswith(FAMILY_PREFIX + ":") and "@" not in k)
               for name, m in out.items()}
    short = summary_metrics(out)
    most = max(n_folds.values(), default=0)
    value = {name: short[name].get(champion_metric) for name in out}
    order = sorted(out, key=lambda n: (n_folds[n] < most, -(value[n] if value[n] is not None else -np.inf), n))
    for rank, name in enumerate(order, start=1):
        out[name]["selection"] = {"rank": rank, "metric": champion_metric, "value": value[name],
                                  "complete": n_folds[name] == most, "unseen_family_folds": n_folds[name]}
    return out


#: the main splits of the DVC summary (``metrics/summary/<model>.json``), when present
SUMMARY_SPLITS = TEST_SPLITS


def worst_split(model_metrics: dict[str, Any], metric: str = "macro_f1") -> tuple[str | None, float | None]:
    """(name, value) of the split with the lowest ``metric``, every split and breakdown included."""
    vals = {k: v[metric] for k, v in model_metrics.items()
            if isinstance(v, dict) and isinstance(v.get(metric), (int, float)) and np.isfinite(v[metric])}
    worst = min(vals, key=lambda k: (vals[k], k)) if vals else None
    return worst, vals.get(worst)


#: the comparison metric of each model's worst split (``adhesion retrain``, the champion rank)
WORST_METRIC = "macro_f1_worst"


def comparison_metrics(model_metrics: dict[str, Any], metric: str, benchmark_split: str) -> dict[str, Any]:
    """What ``adhesion retrain`` compares: the worst split's metrics (``metric: macro_f1_worst``, with
    ``worst_split`` naming it) or those of ``benchmark_split``.

    The worst is over every split and breakdown the model is scored on; the ``unseen_family`` folds
    are not among them there: they score a training recipe by refitting it, and a champion is one
    fitted model whose recipe is not stored with it.
    """
    if metric == WORST_METRIC:
        split, value = worst_split(model_metrics)
        if split is None:
            raise ValueError("no split has labelled windows in the feature table: nothing to compare on")
        return {**model_metrics[split], WORST_METRIC: value, "worst_split": split}
    if benchmark_split not in model_metrics:
        raise ValueError(f"benchmark split {benchmark_split!r} has no labelled windows in the feature "
                         f"table (splits: {', '.join(k for k in model_metrics if not k.startswith('_'))})")
    return dict(model_metrics[benchmark_split])


def summary_metrics(metrics_json: dict[str, Any]) -> dict[str, Any]:
    """The short DVC metrics (``metrics/summary/<model>.json``) from the detailed metrics.

    Per model: ``macro_f1_worst`` (the lowest macro-F1 over every split, sub-splits
    such as ``unseen_track@200kmh`` and the ``unseen_family`` folds included) and
    ``worst_split`` (its name), ``macro_f1`` on each split of :data:`SUMMARY_SPLITS`
    present plus ``unseen_family`` (the worst fold), at the decision threshold fixed on
    validation data (``threshold``) the lowest ``detection_rate_worst`` and the highest
    ``false_alarm_rate_worst`` over the splits (breakdowns left out), the median
    ``step_delay_s`` [s] and the champion ``rank``. About ten numbers per model, so that
    ``dvc metrics show`` and ``dvc exp show`` fit a terminal; the detail stays in
    ``metrics/evaluate.json``.
    """
    out: dict[str, Any] = {}
    for model, m in metrics_json.items():
        worst, value = worst_split(m)
        s: dict[str, Any] = {"macro_f1_worst": value, "worst_split": worst}
        s["macro_f1"] = {k: m[k]["macro_f1"] for k in SUMMARY_SPLITS if isinstance(m.get(k), dict)}
        fam = m.get("unseen_family_worst")
        if isinstance(fam, dict) and fam.get("value") is not None:
            s["macro_f1"]["unseen_family"] = fam["value"]
        top = [v for k, v in m.items() if isinstance(v, dict) and "@" not in k and "macro_f1" in v]
        det = [v["low_adhesion_detection_rate"] for v in top if v.get("low_adhesion_detection_rate") is not None]
        far = [v["low_adhesion_false_alarm_rate"] for v in top if v.get("low_adhesion_false_alarm_rate") is not None]
        s["detection_rate_worst"] = min(det) if det else None
        s["false_alarm_rate_worst"] = max(far) if far else None
        thr = m.get("decision_threshold")
        s["threshold"] = thr.get("threshold") if isinstance(thr, dict) else None
        s["step_delay_s"] = m.get("step_detection_delay_s")
        if isinstance(m.get("selection"), dict):
            s["rank"] = m["selection"]["rank"]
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
        models_dir: Path, feature_config: dict[str, Any] | None = None) -> list[ModelEvaluation]:
    """Evaluate every configured model folder under ``models_dir`` that exists.

    With ``unseen_family`` folds in the table, the models of ``fold_models`` are first refitted
    once per fold (:func:`pipeline.folds.run_folds`, ``configs/train.yaml`` of ``train_config``).
    """
    present = [name for name in cfg.models if (models_dir / name).exists()]
    for name in sorted(set(cfg.models) - set(present)):
        log.warning("model %s: %s not found, skipped", name, models_dir / name)
    if not present:
        raise ValueError(f"{models_dir}: no trained model folder among {', '.join(cfg.models)}")
    folds, _ = family_folds(table, splits)
    fold_models = [m for m in cfg.fold_models if m in present] if folds else []
    preds = run_folds(fold_models, folds, load_train_config(repo_path(cfg.train_config)), splits, table, raw,
                      feature_config, n_workers=cfg.fold_workers) if fold_models else {}
    evals = []
    for name in present:
        folder = models_dir / name
        model = LoadedModel.load(folder)  # with its OOD detector, where the folder has one
        evals.append(evaluate_model(name, model, model.manifest, table, raw, splits, cfg,
                                    folds=folds, fold_predictions=preds.get(name, {})))
    return evals


def format_summary(metrics_json: dict[str, Any]) -> str:
    """A plain table: model x split macro-F1 / accuracy / detection and false alarms at the fixed threshold."""
    lines = [f"{'model':18s} {'split':40s} {'macro_f1':>8s} {'acc':>6s} {'det':>6s} {'FA':>6s}"]
    for model, m in metrics_json.items():
        for k, s in m.items():
            if isinstance(s, dict) and "macro_f1" in s and "@" not in k:
                det, fa = s.get("low_adhesion_detection_rate"), s.get("low_adhesion_false_alarm_rate")
                lines.append(f"{model:18s} {k:40s} {s['macro_f1']:8.3f} {s['accuracy']:6.3f} {_num(det):>6s} "
                             f"{_num(fa):>6s}")
        thr = (m.get("decision_threshold") or {}).get("threshold")
        sel = m.get("selection") or {}
        lines.append(f"{model:18s} {'threshold (fixed on validation)':40s} {_num(thr):>8s}")
        lines.append(f"{model:18s} {'step delay (median)':40s} {_num(m.get('step_detection_delay_s')):>8s} s")
        if sel:
            lines.append(f"{model:18s} {'rank by ' + str(sel['metric']):40s} {sel['rank']:>8d}"
                         + ("" if sel.get("complete", True) else "  (fewer unseen_family folds)"))
    return "\n".join(lines)


def _num(v) -> str:
    return "-" if v is None else f"{float(v):.3f}"
