"""Leak-free splits of the feature table by track section and pass (``configs/splits.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, load_config

DEFAULT_SPLITS = CONFIG_DIR / "splits.yaml"


@dataclass(frozen=True)
class SplitConfig:
    """Which sections and passes make the training set and each evaluation split."""

    train_sections: list[str] = field(default_factory=list)
    train_passes: list[int] = field(default_factory=lambda: [0, 1])
    repeat_passes: list[int] = field(default_factory=lambda: [2])
    unseen_sections: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        overlap = set(self.train_sections) & set(self.unseen_sections)
        if overlap:
            raise ValueError(f"sections {sorted(overlap)} are both training and unseen: that would leak")
        if set(self.train_passes) & set(self.repeat_passes):
            raise ValueError("train_passes and repeat_passes overlap: repeat_track would leak")


def load_splits(path: str | Path = DEFAULT_SPLITS) -> SplitConfig:
    return load_config(SplitConfig, path)


def assign_splits(table: pd.DataFrame, cfg: SplitConfig) -> pd.Series:
    """Split name per row: train, repeat_track, unseen_track, misaligned_<d>s, or '' (unused)."""
    section = table["section"].astype(str)
    passes = table["pass_index"].fillna(-1).astype(int)
    mis = table["misalignment_s"].astype(float) if "misalignment_s" in table else pd.Series(0.0, index=table.index)
    in_train = section.isin(cfg.train_sections)
    out = pd.Series("", index=table.index, dtype=object)
    aligned = mis == 0
    out[in_train & passes.isin(cfg.train_passes) & aligned] = "train"
    out[in_train & passes.isin(cfg.repeat_passes) & aligned] = "repeat_track"
    out[section.isin(cfg.unseen_sections) & aligned] = "unseen_track"
    for d in sorted(set(mis[~aligned])):
        out[~aligned & (mis == d) & (in_train | section.isin(cfg.unseen_sections))] = f"misaligned_{d:g}s"
    return out


def split_views(table: pd.DataFrame, cfg: SplitConfig) -> dict[str, np.ndarray]:
    """Row indices of every evaluation split and its breakdowns by speed and irregularity scale.

    Keys: ``repeat_track``, ``unseen_track``, ``misaligned_<d>s`` and, for the first two,
    ``<split>@<speed>kmh`` and ``<split>@scale<scale>``.
    """
    names = assign_splits(table, cfg)
    views: dict[str, np.ndarray] = {}
    # Nominal speed band: nearest 50 km/h (repeat passes run within +-5 %: 95-105 -> 100, 190-210 -> 200).
    speed_kmh = (table["speed_m_s"].astype(float) * 3.6 / 50).round() * 50
    for split in sorted(set(names) - {"", "train"}):
        mask = (names == split).to_numpy()
        views[split] = np.flatnonzero(mask)
        if split.startswith("misaligned"):
            continue
        for v in sorted(set(speed_kmh[mask])):
            views[f"{split}@{int(v)}kmh"] = np.flatnonzero(mask & (speed_kmh == v).to_numpy())
        if "irregularity_scale" in table:
            for s in sorted(set(table.loc[mask, "irregularity_scale"].astype(float))):
                views[f"{split}@scale{s:g}"] = np.flatnonzero(
                    mask & np.isclose(table["irregularity_scale"].astype(float), s))
    return views
