"""Stage ``evaluate``: every trained model on every leak-free split.

Inputs: ``--features``, ``--raw``, ``--models DIR`` (one sub-folder per model
family, as written by ``adhesion train``), ``configs/evaluate.yaml`` and
``configs/splits.yaml`` (and ``configs/train.yaml`` for the ``unseen_family`` fold
trainings). Outputs: ``--metrics FILE`` (the detail, JSON: for each model the decision
threshold fixed on the validation windows, a dict per split and per fold with ``accuracy``,
``macro_f1``, per-class recall, the confusion matrix, low-adhesion detection and false
alarms at that threshold and the on-split oracle, plus ``step_detection_delay_s`` / ``_m``
medians and the champion ``selection``), ``--summary DIR`` (the DVC metrics:
``DIR/<model>.json``, a few numbers per model, :func:`pipeline.evaluation.summary_metrics`,
so that ``dvc metrics show`` prints one row per model), ``--table FILE`` (the README's
Markdown table) and PNG plots under ``--plots DIR``.
The same numbers and plots go to MLflow. The metrics are :mod:`pipeline.evaluation`,
the plots :mod:`pipeline.report.evaluation_plots`.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from pipeline import tracking
from pipeline.dataset import read_feature_table
from pipeline.decision import THRESHOLD_SCOPES
from pipeline.evaluation import (DEFAULT_CONFIG, EvaluateConfig, format_summary, load_evaluate_config, run,
                                 summary_metrics, to_metrics_json)
from pipeline.model_io import load_model
from pipeline.report.evaluation_plots import markdown_table, plot_confusion, plot_delays, plot_sg_thresholds
from pipeline.splits import DEFAULT_SPLITS, SplitConfig, load_splits
from pipeline.storage import write_json_atomic, write_text_atomic


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--features", required=True, type=Path, help="feature table (.parquet)")
    p.add_argument("--raw", type=Path, default=None, help="raw windows (.npz; for the cnn)")
    p.add_argument("--models", required=True, type=Path, help="folder with one trained model folder per family")
    p.add_argument("--metrics", required=True, type=Path, help="detailed metrics JSON to write")
    p.add_argument("--summary", type=Path, default=None, metavar="DIR",
                   help="folder for the short metrics, one DIR/<model>.json each (the DVC metrics)")
    p.add_argument("--plots", required=True, type=Path, help="folder for the PNG plots")
    p.add_argument("--table", type=Path, default=None, help="Markdown table of every split to write (README)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="evaluate config (default: %(default)s)")
    p.add_argument("--splits", type=Path, default=DEFAULT_SPLITS, help="splits config (default: %(default)s)")
    p.add_argument("--threshold-scope", choices=THRESHOLD_SCOPES, default=None,
                   help="override the config's threshold_scope: the false-alarm bound on all validation windows "
                        "(pooled) or on each validation vehicle (vehicle)")
    p.add_argument("--train-config", type=Path, default=None,
                   help="override the config's train_config: the recipe the fold refits use (the train stage's own)")
    p.add_argument("--no-mlflow", action="store_true", help="do not log to MLflow")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_evaluate_config(args.config)
    if args.threshold_scope is not None:
        cfg = replace(cfg, threshold_scope=args.threshold_scope)
    if args.train_config is not None:
        cfg = replace(cfg, train_config=str(args.train_config.resolve()))
    splits = load_splits(args.splits)
    table, raw, meta = read_feature_table(args.features, args.raw)
    evals = run(cfg, splits, table, raw, args.models, feature_config=meta.get("config"))
    metrics_json = to_metrics_json(evals, cfg.champion_metric)
    write_json_atomic(metrics_json, args.metrics)
    if args.table is not None:
        write_text_atomic(markdown_table(metrics_json), args.table)
    if args.summary is not None:
        for model, summary in summary_metrics(metrics_json).items():
            write_json_atomic(summary, args.summary / f"{model}.json")
    plots = []
    for ev in evals:
        split = "unseen_track" if "unseen_track" in ev.metrics else next(iter(ev.metrics))
        plots.append(plot_confusion(ev, ev.metrics[split], args.plots / f"confusion_{ev.name}.png",
                                    f"{ev.name}, {split}"))
    if (args.models / "threshold").exists():
        plots.append(plot_sg_thresholds(table, load_model(args.models / "threshold"),
                                        args.plots / "sg_magnitude_thresholds.png"))
    plots.append(plot_delays(evals, args.plots / "detection_delay.png"))
    print(format_summary(metrics_json))
    champion = min(metrics_json, key=lambda k: metrics_json[k]["selection"]["rank"])
    print(f"champion by {cfg.champion_metric}: {champion}")
    if not args.no_mlflow:
        log_evaluation(args, cfg, splits, metrics_json, plots)
    return 0


def log_evaluation(args, cfg: EvaluateConfig, splits: SplitConfig, metrics_json: dict[str, Any],
                   plots: list[Path]) -> None:
    mlflow = tracking.mlflow_module()
    tags = {"stage": "evaluate", "features_dvc_md5": tracking.dvc_md5(args.features)}
    with tracking.tracked_run("evaluate", params={"evaluate": asdict(cfg), "splits": asdict(splits)}, tags=tags):
        flat = {}
        for model, m in metrics_json.items():
            for split, s in m.items():
                if isinstance(s, dict):
                    for key in ("macro_f1", "accuracy", "low_adhesion_detection_rate",
                                "low_adhesion_false_alarm_rate", "threshold", "rank"):
                        if s.get(key) is not None:
                            flat[f"{model}.{_metric_name(split)}.{key}"] = s[key]
                elif isinstance(s, (int, float)) and s is not None:
                    flat[f"{model}.{split}"] = s
        mlflow.log_metrics(flat)
        mlflow.log_artifact(str(args.metrics))
        for p in plots:
            mlflow.log_artifact(str(p), artifact_path="plots")


def _metric_name(split: str) -> str:
    """An MLflow metric name part (letters, digits, ``_-. /``) from a split name."""
    return split.replace("@", ".").replace(":", ".").replace("=", "-")
