"""The evaluate stage's plots (confusion matrices, the paper-style S&G thresholds, step-detection delays) and
the README's results tables."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES
from pipeline.evaluation import ModelEvaluation, summary_metrics
from pipeline.report.plotting import pyplot, save_png


def plot_confusion(ev: ModelEvaluation, split_metrics_: dict[str, Any], path: Path, title: str) -> Path:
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
    return save_png(fig, path, dpi=110)


def plot_sg_thresholds(table: pd.DataFrame, threshold_model, path: Path, section: str | None = None,
                       speed_kmh: float = 200.0) -> Path:
    """The paper's Fig. 7 from our data: S&G magnitude over time per constant level and the step run."""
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
    return save_png(fig, path, dpi=110)


def plot_delays(evals: list[ModelEvaluation], path: Path) -> Path:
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
    return save_png(fig, path, dpi=110)


def _cell(s: dict[str, Any] | None) -> str:
    if not isinstance(s, dict):
        return "-"
    det, fa = s.get("low_adhesion_detection_rate"), s.get("low_adhesion_false_alarm_rate")
    rates = "-" if det is None else f"{det:.3f} @ {fa:.3f}"
    return f"{s['macro_f1']:.3f} / {rates}"


def markdown_table(metrics_json: dict[str, Any], baseline: str = "threshold") -> str:
    """The README's results tables from ``metrics/evaluate.json``.

    First table: one row per model (the paper's ``baseline`` first) with its worst split, its
    worst ``unseen_family`` fold, the worst detection and false-alarm rates over the splits at
    the decision threshold fixed on validation data, that threshold, the median step delay and the
    champion rank.
    Second: one row per split, fold and speed breakdown (the ``@scale`` breakdowns stay in the
    JSON), cells ``macro-F1 / detection @ false alarms`` at the fixed threshold.
    """
    models = sorted(metrics_json, key=lambda m: (m != baseline, metrics_json[m].get("selection", {}).get("rank", 0)))
    label = {m: f"{m} (baseline)" if m == baseline else m for m in models}
    short = summary_metrics(metrics_json)
    lines = ["| model | macro-F1 worst split | unseen_family worst | detection worst | false alarms worst "
             "| threshold (fixed on validation) | step delay [s] | rank |", "|---|---|---|---|---|---|---|---|"]
    for m in models:
        s, fam = short[m], metrics_json[m].get("unseen_family_worst") or {}
        worst = "-" if s["macro_f1_worst"] is None else f"{s['macro_f1_worst']:.3f} ({s['worst_split']})"
        fam_cell = "-" if fam.get("value") is None else f"{fam['value']:.3f} ({fam['split']})"
        lines.append(f"| {label[m]} | {worst} | {fam_cell} | {_fmt(s['detection_rate_worst'])} | "
                     f"{_fmt(s['false_alarm_rate_worst'])} | {_fmt(s['threshold'])} | {_fmt(s['step_delay_s'])} | "
                     f"{s.get('rank', '-')} |")
    splits: list[str] = []
    for m in models:
        splits += [k for k, v in metrics_json[m].items()
                   if isinstance(v, dict) and "macro_f1" in v and "@scale" not in k and k not in splits]
    splits.sort(key=lambda k: (k.split("@")[0], "@" in k, k))
    lines += ["", "| split | " + " | ".join(label[m] for m in models) + " |", "|---|" + "---|" * len(models)]
    for k in splits:
        lines.append(f"| {k} | " + " | ".join(_cell(metrics_json[m].get(k)) for m in models) + " |")
    return "\n".join(lines) + "\n"


def _fmt(v) -> str:
    return "-" if v is None else f"{float(v):.3f}"
