"""Helpers shared by the three classifiers: column selection from a feature table."""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: prefixes of the feature columns of the window feature table (docs/contracts.md section 3)
FEATURE_PREFIXES: tuple[str, ...] = (
    "sg_magnitude__", "sg_phase__", "sg_combined__", "kbf_F_rms__", "kbf_M_rms__",
    "creep_coeff_eff__", "creep_ml_", "rms__", "band_power__",
)

#: numeric columns of the feature table that are bookkeeping or truth, never features
NON_FEATURE_COLUMNS: frozenset[str] = frozenset({
    "label", "label_fraction", "pass_index", "window_start_s", "window_end_s",
    "window_start_m", "window_end_m", "has_reference", "adhesion_level", "mu",
})


def is_dataframe(X) -> bool:
    """True for a pandas DataFrame (checked without importing pandas eagerly)."""
    return hasattr(X, "columns") and hasattr(X, "iloc")


def default_feature_columns(columns: Sequence[str], dtypes=None) -> list[str]:
    """Feature columns of a table: those with a contract feature prefix.

    When no column carries a contract prefix (a plain numeric frame), every
    numeric, non-boolean column not in :data:`NON_FEATURE_COLUMNS` is used.
    ``dtypes`` is the frame's ``dtypes`` (needed for that fallback).
    """
    columns = list(columns)
    prefixed = [c for c in columns if str(c).startswith(FEATURE_PREFIXES)]
    if prefixed:
        return prefixed
    if dtypes is None:
        return [c for c in columns if c not in NON_FEATURE_COLUMNS]
    out = []
    for c, dtype in zip(columns, dtypes):
        if c in NON_FEATURE_COLUMNS:
            continue
        kind = np.dtype(dtype).kind if _is_numpy_dtype(dtype) else ""
        if kind in "iuf":
            out.append(c)
    return out


def select_columns(X, columns: Sequence[str], owner: str):
    """``X[columns]`` for a DataFrame, with a ValueError naming missing columns."""
    missing = [c for c in columns if c not in X.columns]
    if missing:
        shown = ", ".join(missing[:8]) + (f" (+{len(missing) - 8} more)" if len(missing) > 8 else "")
        raise ValueError(f"{owner}: feature table lacks column(s) {shown}; "
                         f"the model uses {len(columns)} feature column(s)")
    return X[list(columns)]


def _is_numpy_dtype(dtype) -> bool:
    try:
        np.dtype(dtype)
        return True
    except TypeError:
        return False
