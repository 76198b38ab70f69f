"""Leak-free splits of the feature table (``configs/splits.yaml``).

Every window gets at most one *base* split, from its run's properties alone (section, pass,
vehicle, speed, irregularity scale, run id), never from the rest of the table, so a subset of
the table (a fold) splits exactly like the full table. In order of precedence:

``misaligned_<d>s``
    the repeat passes featurised again with the reference delayed by d seconds;
``unseen_vehicle``
    every run of a held-out vehicle (``vehicle_id``; rows without one are never held out);
``unseen_track``
    sections never trained on;
``interpolated_conditions``
    the training sections at a speed or an irregularity scale inside a held-out band, strictly
    between the trained values (``(lo, hi)`` open intervals);
``repeat_track``
    the repeat passes over the training sections;
``validation``
    the training passes of a hashed subset of runs (or vehicles): never trained on, only used
    to fix the decision threshold beforehand;
``train``
    the rest of the training passes over the training sections.

On top of these, :func:`family_folds` builds the ``unseen_family:<axis>=<value>`` folds
(leave one model-structure family out: trained without it, tested on its windows of the test
splits). Defaults of the dataclasses switch every new split off, so a config without them
behaves as before issue 10.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.config import CONFIG_DIR, load_config

log = logging.getLogger(__name__)

DEFAULT_SPLITS = CONFIG_DIR / "splits.yaml"
#: base splits a model is scored on (train and validation are not)
TEST_SPLITS = ("repeat_track", "unseen_track", "unseen_vehicle", "interpolated_conditions")
FAMILY_PREFIX = "unseen_family"


def _check_fraction(name: str, value: float) -> None:
    if not 0.0 <= value < 1.0:
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")


@dataclass(frozen=True)
class ValidationSplit:
    """Which training runs are held back to fix the decision threshold (not trained on)."""

    by: str = "run"  #: run (hash of run_id) or vehicle (hash of vehicle_id; rows without one: run)
    fraction: float = 0.0  #: expected fraction of runs (or vehicles) held back [-]
    seed: int = 0

    def __post_init__(self) -> None:
        if self.by not in ("run", "vehicle"):
            raise ValueError(f"validation.by must be run or vehicle, got {self.by!r}")
        _check_fraction("validation.fraction", self.fraction)


@dataclass(frozen=True)
class UnseenVehicleSplit:
    """Vehicles held out of training and validation: the named ones plus a hashed fraction."""

    vehicles: list[str] = field(default_factory=list)
    fraction: float = 0.0  #: expected fraction of the other vehicles held out [-]
    seed: int = 0
    never: list[str] = field(default_factory=list)  #: vehicles always left to training (the nominal one)

    def __post_init__(self) -> None:
        _check_fraction("unseen_vehicle.fraction", self.fraction)
        if set(self.vehicles) & set(self.never):
            raise ValueError(f"vehicles {sorted(set(self.vehicles) & set(self.never))} are both held out and never")


@dataclass(frozen=True)
class InterpolatedSplit:
    """Speed and scale bands held out of training: open intervals between the trained values."""

    speed_bands_kmh: list[list[float]] = field(default_factory=list)
    scale_bands: list[list[float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name, bands in (("speed_bands_kmh", self.speed_bands_kmh), ("scale_bands", self.scale_bands)):
            for band in bands:
                if len(band) != 2 or not band[0] < band[1]:
                    raise ValueError(f"interpolated_conditions.{name}: {band!r} is not a [lo, hi] band with lo < hi")


@dataclass(frozen=True)
class FamilySplit:
    """Leave-one-family-out folds over the model-structure axes (issue 10)."""

    axes: list[str] = field(default_factory=list)  #: metadata columns, e.g. damper_model
    test_splits: list[str] = field(default_factory=lambda: list(TEST_SPLITS))

    def __post_init__(self) -> None:
        unknown = sorted(set(self.test_splits) - set(TEST_SPLITS))
        if unknown:
            raise ValueError(f"unseen_family.test_splits: {unknown} are not test splits ({', '.join(TEST_SPLITS)})")


@dataclass(frozen=True)
class SplitConfig:
    """Which runs make the training set, the validation set and each evaluation split."""

    train_sections: list[str] = field(default_factory=list)
    train_passes: list[int] = field(default_factory=lambda: [0, 1])
    repeat_passes: list[int] = field(default_factory=lambda: [2])
    unseen_sections: list[str] = field(default_factory=list)
    validation: ValidationSplit = field(default_factory=ValidationSplit)
    unseen_vehicle: UnseenVehicleSplit = field(default_factory=UnseenVehicleSplit)
    interpolated_conditions: InterpolatedSplit = field(default_factory=InterpolatedSplit)
    unseen_family: FamilySplit = field(default_factory=FamilySplit)
    #: a ``<split>@<speed>kmh`` / ``@scale<s>`` breakdown with fewer runs is not reported (its windows stay in the
    #: split): on a continuous grid the rounding makes slivers, e.g. one repeat pass jittered above 225 km/h alone
    #: in ``@250kmh``, whose macro-F1 would decide a model's worst split. 1: every breakdown (as before)
    breakdown_min_runs: int = 1

    def __post_init__(self) -> None:
        if self.breakdown_min_runs < 1:
            raise ValueError(f"breakdown_min_runs must be >= 1, got {self.breakdown_min_runs!r}")
        overlap = set(self.train_sections) & set(self.unseen_sections)
        if overlap:
            raise ValueError(f"sections {sorted(overlap)} are both training and unseen: that would leak")
        if set(self.train_passes) & set(self.repeat_passes):
            raise ValueError("train_passes and repeat_passes overlap: repeat_track would leak")


def load_splits(path: str | Path = DEFAULT_SPLITS) -> SplitConfig:
    return load_config(SplitConfig, path)


def unit_hash(keys: pd.Series, seed: int, purpose: str = "") -> pd.Series:
    """A deterministic number in [0, 1) per key (sha256 of ``purpose:seed:key``): a draw that never depends
    on which other keys are present, so adding runs (retrain) or dropping a family (a fold) moves no run.
    ``purpose`` keeps two draws with the same seed independent (validation vehicles are not the unseen ones)."""
    uniq = pd.unique(keys.astype(str))
    table = {k: int.from_bytes(hashlib.sha256(f"{purpose}:{seed}:{k}".encode()).digest()[:8], "big") / 2.0**64
             for k in uniq}
    return keys.astype(str).map(table).astype(float)


def _column(table: pd.DataFrame, name: str) -> pd.Series:
    """A metadata column as strings with missing values as None (all None when absent)."""
    if name not in table:
        return pd.Series(None, index=table.index, dtype=object)
    col = table[name]
    return col.astype(object).where(col.notna(), None).map(lambda v: None if v is None else str(v))


def held_out_vehicles(table: pd.DataFrame, cfg: SplitConfig) -> pd.Series:
    """True on the rows of an unseen vehicle (named in the config, or drawn by hash)."""
    uv = cfg.unseen_vehicle
    vid = _column(table, "vehicle_id")
    has = vid.notna()
    out = has & vid.isin(uv.vehicles)
    if uv.fraction > 0 and has.any():
        drawn = unit_hash(vid[has], uv.seed, "unseen_vehicle") < uv.fraction
        out[has] |= drawn & ~vid[has].isin(uv.never)
    return out.astype(bool)


def in_bands(values: pd.Series, bands: list[list[float]]) -> pd.Series:
    """True where a value lies strictly inside one of the ``[lo, hi]`` bands."""
    out = pd.Series(False, index=values.index)
    for lo, hi in bands:
        out |= (values > lo) & (values < hi)
    return out


def interpolated_rows(table: pd.DataFrame, cfg: SplitConfig) -> pd.Series:
    """True where the run's speed or irregularity scale lies in a held-out band."""
    ic = cfg.interpolated_conditions
    out = in_bands(table["speed_m_s"].astype(float) * 3.6, ic.speed_bands_kmh) if "speed_m_s" in table \
        else pd.Series(False, index=table.index)
    if "irregularity_scale" in table:
        out |= in_bands(table["irregularity_scale"].astype(float), ic.scale_bands)
    return out


def validation_rows(table: pd.DataFrame, cfg: SplitConfig) -> pd.Series:
    """True on the rows whose run (or vehicle) is drawn into the validation set."""
    v = cfg.validation
    if v.fraction <= 0:
        return pd.Series(False, index=table.index)
    keys = table["run_id"].astype(str)
    if v.by == "vehicle":
        vid = _column(table, "vehicle_id")
        keys = vid.where(vid.notna(), "run:" + keys)
    return unit_hash(keys, v.seed, "validation") < v.fraction


def assign_splits(table: pd.DataFrame, cfg: SplitConfig) -> pd.Series:
    """Base split name per row (see the module docstring for the precedence), '' where unused."""
    section = table["section"].astype(str)
    passes = table["pass_index"].fillna(-1).astype(int)
    mis = table["misalignment_s"].astype(float) if "misalignment_s" in table else pd.Series(0.0, index=table.index)
    in_train = section.isin(cfg.train_sections)
    unseen = section.isin(cfg.unseen_sections)
    out = pd.Series("", index=table.index, dtype=object)
    aligned = mis == 0
    out[in_train & passes.isin(cfg.train_passes) & aligned] = "train"
    out[(out == "train") & validation_rows(table, cfg)] = "validation"
    out[in_train & passes.isin(cfg.repeat_passes) & aligned] = "repeat_track"
    out[in_train & aligned & interpolated_rows(table, cfg)] = "interpolated_conditions"
    out[unseen & aligned] = "unseen_track"
    out[(in_train | unseen) & aligned & held_out_vehicles(table, cfg)] = "unseen_vehicle"
    for d in sorted(set(mis[~aligned])):
        out[~aligned & (mis == d) & (in_train | unseen)] = f"misaligned_{d:g}s"
    return out


def _speed_band_kmh(table: pd.DataFrame) -> pd.Series:
    # Nominal speed band: nearest 50 km/h (repeat passes run within +-5 %: 95-105 -> 100, 190-210 -> 200).
    return (table["speed_m_s"].astype(float) * 3.6 / 50).round() * 50


def _scale_band(table: pd.DataFrame) -> pd.Series:
    # Nearest 0.25 (today's 0.5 and 1.0 stay exact; a continuous 0.3-1.3 fleet gets five bands).
    return (table["irregularity_scale"].astype(float) * 4).round() / 4


def breakdowns(table: pd.DataFrame, name: str, mask: np.ndarray, min_runs: int = 1) -> dict[str, np.ndarray]:
    """``<name>@<speed>kmh`` and ``<name>@scale<s>`` row indices of the rows in ``mask``, each breakdown of at
    least ``min_runs`` runs (``run_id``; each row its own run without one)."""
    views: dict[str, np.ndarray] = {}
    speed = _speed_band_kmh(table).to_numpy()
    for v in sorted(set(speed[mask])):
        views[f"{name}@{int(v)}kmh"] = np.flatnonzero(mask & (speed == v))
    if "irregularity_scale" in table:
        scale = _scale_band(table).to_numpy()
        for s in sorted(set(scale[mask])):
            views[f"{name}@scale{s:g}"] = np.flatnonzero(mask & np.isclose(scale, s))
    if min_runs > 1:
        runs = table["run_id"].to_numpy() if "run_id" in table else np.arange(len(table))
        views = {k: rows for k, rows in views.items() if len(pd.unique(runs[rows])) >= min_runs}
    return views


def split_views(table: pd.DataFrame, cfg: SplitConfig) -> dict[str, np.ndarray]:
    """Row indices of every evaluation split and its breakdowns by speed and irregularity scale.

    Keys: the test splits present, ``misaligned_<d>s`` and, for the test splits,
    ``<split>@<speed>kmh`` and ``<split>@scale<scale>``. Validation and train are not views.
    """
    names = assign_splits(table, cfg)
    views: dict[str, np.ndarray] = {}
    for split in sorted(set(names) - {"", "train", "validation"}):
        mask = (names == split).to_numpy()
        views[split] = np.flatnonzero(mask)
        if not split.startswith("misaligned"):
            views.update(breakdowns(table, split, mask, cfg.breakdown_min_runs))
    return views


@dataclass(frozen=True)
class Fold:
    """One leave-one-family-out fold: train without ``axis == value``, test on its windows."""

    name: str  #: ``unseen_family:<axis>=<value>``
    axis: str
    value: str
    keep: np.ndarray  #: bool per table row: the rows the fold's model may see (every other family)
    test: np.ndarray  #: row indices of the family's windows in the test splits
    validation: np.ndarray  #: row indices of the validation windows of the other families


def family_folds(table: pd.DataFrame, cfg: SplitConfig) -> tuple[list[Fold], list[str]]:
    """Every ``unseen_family`` fold of the table, and a line for each fold that cannot be made.

    A fold exists for EVERY value present on each configured axis (a column absent or all
    missing, as on real runs, gives none). Its model is trained on the table without the
    family's rows (so the ``train`` rows of the others), its threshold fixed on the other
    families' validation rows, and it is tested on the family's rows of ``test_splits``.
    """
    names = assign_splits(table, cfg).to_numpy()
    test_pool = np.isin(names, cfg.unseen_family.test_splits)
    folds, skipped = [], []
    for axis in cfg.unseen_family.axes:
        col = _column(table, axis)
        values = sorted(set(col.dropna()))
        for value in values:
            name = f"{FAMILY_PREFIX}:{axis}={value}"
            family = (col == value).to_numpy()
            keep = ~family
            if not (keep & (names == "train")).any():
                skipped.append(f"{name}: no training windows without {axis}={value} ({axis} has only {values})")
                continue
            test = np.flatnonzero(family & test_pool)
            if len(test) == 0:
                skipped.append(f"{name}: no windows of {axis}={value} in {', '.join(cfg.unseen_family.test_splits)}")
                continue
            folds.append(Fold(name, axis, value, keep, test, np.flatnonzero(keep & (names == "validation"))))
    for line in skipped:
        log.warning("fold skipped: %s", line)
    return folds, skipped
