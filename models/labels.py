"""Adhesion-level labels for the classifiers, on top of :class:`railsim.params.AdhesionLevel`.

The majority true level of each window is computed in ``features`` (column
``label`` of the feature table, docs/contracts.md section 3); this module only
names the levels, groups them into the binary low-adhesion question and turns
class probabilities into a low-adhesion score.
"""

from __future__ import annotations

import numpy as np

from railsim.params import AdhesionLevel

#: the four levels in integer order (0 dry, 1 wet, 2 low, 3 very low)
ALL_LEVELS: tuple[int, ...] = tuple(int(level) for level in AdhesionLevel)

#: lower-case names in level order (``dry``, ``wet``, ``low``, ``very_low``)
LEVEL_NAMES: tuple[str, ...] = tuple(level.label for level in AdhesionLevel)

#: the levels counted as "low adhesion" in the detection metrics (low, very low)
LOW_ADHESION_LEVELS: tuple[int, ...] = (int(AdhesionLevel.LOW), int(AdhesionLevel.VERY_LOW))


def level_name(level: "int | str | AdhesionLevel") -> str:
    """Lower-case name of a level given as integer, name or enum (``3 -> "very_low"``)."""
    return AdhesionLevel.parse(_as_python_int(level)).label


def parse_levels(values) -> np.ndarray:
    """Integer level array (int64) from integers or names; raises ValueError naming a bad value."""
    arr = np.asarray(values, dtype=object).ravel()
    out = np.empty(arr.shape[0], dtype=np.int64)
    for i, value in enumerate(arr):
        out[i] = int(AdhesionLevel.parse(_as_python_int(value)))
    return out


def is_low_adhesion(levels) -> np.ndarray:
    """Boolean array: True where the level is low or very low (the positives of detection)."""
    arr = np.asarray(levels)
    return np.isin(arr.astype(np.int64, copy=False), LOW_ADHESION_LEVELS)


def low_adhesion_score(proba, classes) -> np.ndarray:
    """P(low) + P(very low) per row from a ``predict_proba`` matrix and its ``classes_`` [-].

    Classes missing from ``classes`` contribute zero (a model never trained on
    very low gives only P(low)).
    """
    proba = np.asarray(proba, dtype=float)
    classes = np.asarray(classes)
    if proba.ndim != 2 or proba.shape[1] != classes.shape[0]:
        raise ValueError(f"proba has shape {proba.shape} but there are {classes.shape[0]} classes")
    columns = is_low_adhesion(classes)
    return proba[:, columns].sum(axis=1)


def _as_python_int(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    return value
