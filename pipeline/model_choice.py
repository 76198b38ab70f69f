"""Which of the given models can score a dataset: the richest sensor set its runs' channels cover.

A model's manifest records its sensor set and the run channels its inputs need
(:class:`pipeline.model_io.ModelInput` ``sensor_set_name`` and ``channels``); a folder written
before sensor sets gets them derived from its feature columns (or raw channels) and counts as
``paper_full``. The runs' channels are the catalogue's ``channels`` column (docs/contracts.md 2),
so real recordings are checked before any file is read. :func:`choose_model` returns the first
given model of the richest set (``configs/sensor_sets.yaml`` order) whose channels every run
has, or raises one line saying which channels each set's models lack in how many runs.
One model scores the whole dataset, so that every bin of ``sections.parquet`` comes from the
same model; a fleet with several sensor kinds is scored per kind (one dataset each).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.feature_config import DEFAULT_SET, SensorSet, channels_of_columns
from pipeline.model_io import LoadedModel


def model_channels(model: LoadedModel, feature_config: Mapping[str, Any]) -> tuple[str, ...] | None:
    """The run channels ``model`` needs: recorded in its manifest, else derived (None: cannot tell)."""
    spec = model.input
    if spec.channels is not None:
        return tuple(spec.channels)
    if spec.kind == "raw":
        return tuple(spec.raw_channels or feature_config.get("raw_channels") or ()) or None
    try:
        return channels_of_columns(model.manifest.get("feature_columns") or (), feature_config) or None
    except ValueError:
        return None  # columns of another features config: scoring's own schema check names them


def run_channels(catalogue: pd.DataFrame) -> dict[str, set[str]] | None:
    """run_id -> its channels, from the catalogue's ``channels`` column (None: the column is absent)."""
    if "channels" not in catalogue:
        return None
    return {str(r): set(map(str, c)) if isinstance(c, (list, tuple, np.ndarray)) else set()
            for r, c in zip(catalogue["run_id"], catalogue["channels"])}


def choose_model(models: Sequence[LoadedModel], catalogue: pd.DataFrame, feature_config: Mapping[str, Any],
                 sets: Mapping[str, SensorSet]) -> LoadedModel:
    """The first of ``models`` with the richest set whose channels every run of ``catalogue`` has.

    Raises ValueError, one line: for each set, its models' channels that runs lack and in how many.
    """
    if not models:
        raise ValueError("no model given")
    runs = run_channels(catalogue)
    order = list(sets)

    def rank(m: LoadedModel) -> int:
        name = m.input.sensor_set_name or DEFAULT_SET
        return order.index(name) if name in order else len(order)

    problems = []
    for m in sorted(models, key=rank):  # stable: the given order within a set
        need = model_channels(m, feature_config)
        if runs is None or need is None:
            return m  # nothing to check against: the featurizer names a missing channel per run
        lacking: dict[str, int] = {}
        for chans in runs.values():
            for ch in set(need) - chans:
                lacking[ch] = lacking.get(ch, 0) + 1
        if not lacking:
            return m
        by_count: dict[int, list[str]] = {}
        for ch, n in sorted(lacking.items()):
            by_count.setdefault(n, []).append(ch)
        problems.append(f"{m.input.sensor_set_name or DEFAULT_SET} ({m.where or m.manifest.get('family')}) needs "
                        + ", ".join(f"{', '.join(chs)} (missing in {n} of {len(runs)} runs)"
                                    for n, chs in sorted(by_count.items(), reverse=True)))
    raise ValueError("no given model's sensor set is covered by the runs' channels: " + "; ".join(problems))
