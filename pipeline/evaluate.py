"""Stage ``evaluate``: every trained model on every leak-free split.

Inputs: ``--features``, ``--raw``, ``--models DIR`` (one sub-folder per model
family, as written by ``adhesion train``), ``configs/evaluate.yaml`` and
``configs/splits.yaml``. Outputs: ``--metrics FILE`` (DVC metrics JSON: for each
model a dict per split with ``accuracy``, ``macro_f1``, per-class recall, the
confusion matrix, low-adhesion detection at <= 2 % false alarms, plus
``step_detection_delay_s`` / ``_m`` medians) and PNG plots under ``--plots DIR``.
The same numbers and plots go to MLflow.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, load_config
from pipeline.splits import DEFAULT_SPLITS, SplitConfig, load_splits, split_views

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "evaluate.yaml"
LEVEL_NAMES = ["dry", "wet", "low", "very_low"]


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


def model_input(model, manifest: dict[str, Any], table: pd.DataFrame, raw: np.ndarray | None):
    """The X a loaded model expects: its feature columns, or the flattened raw windows."""
    if manifest.get("family") == "cnn":
        if raw is None:
            raise ValueError("the cnn model needs the raw windows (--raw)")
        return raw.reshape(len(raw), -1)
    cols = manifest.get("feature_columns") or list(getattr(model, "feature_names_in_", []))
    missing = [c for c in cols if c not in table.columns]
    if missing:
        raise ValueError(f"feature table lacks column(s) the model was trained on: {', '.join(missing[:5])}")
    return table[cols]


def split_metrics(y_true: np.ndarray, proba: np.ndarray, classes: np.ndarray, cfg: EvaluateConfig) -> dict[str, Any]:
    """Classification and low-adhesion detection metrics of one split."""
    from models import metrics

    pred = classes[np.argmax(proba, axis=1)]
    out = metrics.classification_report(y_true, pred, proba, classes, cfg.max_false_alarm_rate)
    det = out["low_adhesion_detection"]
    out["low_adhesion_detection_rate"] = det["detection_rate"]
    out["low_adhesion_false_alarm_rate"] = det["false_alarm_rate"]
    return out


def step_delays(table: pd.DataFrame, pred: np.ndarray, cfg: EvaluateConfig, rows: np.ndarray) -> pd.DataFrame:
    """Detection delay of every step run among ``rows``: one row per run (NaN: never detected)."""
    from models import metrics
    from models.labels import is_low_adhesion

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
    """All split metrics of one model (pure: no files)."""
    X = model_input(model, manifest, table, raw)
    proba = np.asarray(model.predict_proba(X), dtype=float)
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


# --------------------------------------------------------------------------- plots
def plot_confusion(ev: ModelEvaluation, split_metrics_: dict[str, Any], path: Path, title: str) -> Path:
    from pipeline.plotting import pyplot

    plt = pyplot()
    cm = np.asarray(split_metrics_["confusion_matrix"], dtype=float)
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(4.8, 4.2), dpi=110)
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{int(cm[i, j])}\n{norm[i, j]:.0%}", ha="center", va="center", fontsize=8,
                    color="white" if norm[i, j] > 0.6 else "black")
    ax.set_xticks(range(4), LEVEL_NAMES, rotation=30)
    ax.set_yticks(range(4), LEVEL_NAMES)
    ax.set_xlabel("predicted level")
    ax.set_ylabel("true level")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    from pipeline.plotting import save_png

    return save_png(fig, path, dpi=110)


def plot_sg_thresholds(table: pd.DataFrame, threshold_model, path: Path, section: str | None = None,
                       speed_kmh: float = 200.0) -> Path:
    """The paper's Fig. 7 from our data: S&G magnitude over time per constant level and the step run."""
    from pipeline.plotting import pyplot

    plt = pyplot()
    feature = getattr(threshold_model, "feature", "sg_magnitude__bogie1_lateral_acc_m_s2")
    t = table[(table["misalignment_s"] == 0) & table["has_reference"]]
    t = t[((t["speed_m_s"] * 3.6) - speed_kmh).abs() < 8]
    if section is None and len(t):
        section = sorted(t["section"].unique())[0]
    t = t[(t["section"] == section) & (t["pass_index"] >= 1)]
    if "irregularity_scale" in t and len(t):
        t = t[np.isclose(t["irregularity_scale"], t["irregularity_scale"].max())]
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    colours = {"constant_dry": "C0", "constant_wet": "C1", "constant_low": "C2", "constant_very_low": "C3"}
    for scen, g in t.groupby("scenario"):
        if not (scen.startswith("constant") or scen.startswith("step")):
            continue
        g = g[g["pass_index"] == g["pass_index"].min()].sort_values("window_start_s")
        mid = 0.5 * (g["window_start_s"] + g["window_end_s"])
        style = dict(color=colours.get(scen, "k"), lw=1.4) if scen.startswith("constant") else dict(color="k", lw=2, ls="--")
        ax.plot(mid, g[feature], label=scen.replace("constant_", ""), **style)
    for thr in np.atleast_1d(getattr(threshold_model, "thresholds_", [])):
        ax.axhline(float(thr), color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("window centre [s]")
    ax.set_ylabel("S&G magnitude M, bogie 1 lateral acc. [-]")
    ax.set_title(f"S&G magnitude against the dry reference, section {section}, {speed_kmh:g} km/h "
                 "(dotted: fitted thresholds)", fontsize=9)
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from pipeline.plotting import save_png

    return save_png(fig, path, dpi=110)


def plot_delays(evals: list[ModelEvaluation], path: Path) -> Path:
    from pipeline.plotting import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    data, labels = [], []
    for ev in evals:
        if len(ev.delays):
            d = ev.delays["delay_s"].to_numpy(float)
            never = int(np.isnan(d).sum())
            data.append(d[np.isfinite(d)])
            labels.append(f"{ev.name}\n({never} missed)")
    if data:
        ax.boxplot(data, tick_labels=labels, showmeans=True)
    ax.axhline(2.5, color="C3", lw=0.8, ls="--", label="goal 2.5 s")
    ax.set_ylabel("step detection delay [s]")
    ax.set_title("Dry to very low step: delay to the first sustained detection", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    from pipeline.plotting import save_png

    return save_png(fig, path, dpi=110)


# --------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--features", required=True, type=Path, help="feature table (.parquet)")
    p.add_argument("--raw", type=Path, default=None, help="raw windows (.npz; for the cnn)")
    p.add_argument("--models", required=True, type=Path, help="folder with one trained model folder per family")
    p.add_argument("--metrics", required=True, type=Path, help="metrics JSON to write")
    p.add_argument("--plots", required=True, type=Path, help="folder for the PNG plots")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="evaluate config (default: %(default)s)")
    p.add_argument("--splits", type=Path, default=DEFAULT_SPLITS, help="splits config (default: %(default)s)")
    p.add_argument("--no-mlflow", action="store_true", help="do not log to MLflow")


def run(cfg: EvaluateConfig, splits: SplitConfig, table: pd.DataFrame, raw: np.ndarray | None,
        models_dir: Path) -> list[ModelEvaluation]:
    from pipeline.model_io import load_model, read_manifest

    evals = []
    for name in cfg.models:
        folder = models_dir / name
        if not folder.exists():
            log.warning("model %s: %s not found, skipped", name, folder)
            continue
        model = load_model(folder)
        evals.append(evaluate_model(name, model, read_manifest(folder), table, raw, splits, cfg))
    if not evals:
        raise ValueError(f"{models_dir}: no trained model folder among {', '.join(cfg.models)}")
    return evals


def run_cli(args: argparse.Namespace) -> int:
    from pipeline.model_io import load_model
    from pipeline.storage import write_json_atomic
    from pipeline.train import read_inputs

    cfg = load_evaluate_config(args.config)
    splits = load_splits(args.splits)
    table, raw = read_inputs(args.features, args.raw)
    evals = run(cfg, splits, table, raw, args.models)
    metrics_json = to_metrics_json(evals)
    write_json_atomic(metrics_json, args.metrics)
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
    if not args.no_mlflow:
        log_evaluation(args, cfg, splits, metrics_json, plots)
    return 0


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


def log_evaluation(args, cfg: EvaluateConfig, splits: SplitConfig, metrics_json: dict[str, Any],
                   plots: list[Path]) -> None:
    from pipeline import tracking

    mlflow = tracking.mlflow_module()
    tags = {"stage": "evaluate", "features_dvc_md5": tracking.dvc_md5(args.features)}
    with tracking.tracked_run("evaluate", params={"evaluate": asdict(cfg), "splits": asdict(splits)}, tags=tags):
        flat = {}
        for model, m in metrics_json.items():
            for split, s in m.items():
                if isinstance(s, dict):
                    for key in ("macro_f1", "accuracy", "low_adhesion_detection_rate"):
                        if s.get(key) is not None:
                            flat[f"{model}.{split.replace('@', '.')}.{key}"] = s[key]
                elif isinstance(s, (int, float)) and s is not None:
                    flat[f"{model}.{split}"] = s
        mlflow.log_metrics(flat)
        mlflow.log_artifact(str(args.metrics))
        for p in plots:
            mlflow.log_artifact(str(p), artifact_path="plots")
