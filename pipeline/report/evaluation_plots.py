"""The evaluate stage's plots: confusion matrices, the paper-style S&G thresholds, step-detection delays."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES
from pipeline.evaluation import ModelEvaluation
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
