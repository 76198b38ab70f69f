"""Checks on what a scoring run produced, so that 'nothing scored' is an error, not a success.

Used by the score stage's CLI: a dataset whose runs are all shorter than one feature
window gives zero windows; that ends with this message and a non-zero exit.
"""

from __future__ import annotations

from typing import Any, Mapping

import pandas as pd


def no_windows_message(summary: Mapping[str, Any], catalogue: pd.DataFrame, window_s: float) -> str | None:
    """Why nothing was scored (``None`` when some windows were).

    Parameters
    ----------
    summary : the scoring summary (``runs``, ``windows``)
    catalogue : the scored dataset's catalogue (``run_id``, ``duration_s``)
    window_s : the feature window length [s]
    """
    if summary.get("windows"):
        return None
    n_runs = int(summary.get("runs") or 0)
    if n_runs == 0 or catalogue.empty or "duration_s" not in catalogue:
        return f"nothing scored: the dataset has no run to score ({n_runs} run(s))"
    cat = catalogue[catalogue["is_latest"].astype(bool)] if "is_latest" in catalogue else catalogue
    longest = cat.loc[cat["duration_s"].astype(float).idxmax()]
    return (f"nothing scored: {n_runs} run(s), 0 windows; every run is shorter than one {window_s:g} s "
            f"feature window (longest: {longest['run_id']}, {float(longest['duration_s']):.2f} s). "
            f"Ingest longer recordings, or shorten window_s in the features config")
