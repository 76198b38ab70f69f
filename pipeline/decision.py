"""The decision threshold of a classifier's low-adhesion score, fixed on validation windows (pure).

Used by :mod:`pipeline.evaluation` (configs/evaluate.yaml ``threshold_false_alarm_rate``,
``threshold_scope``): every split is scored at a threshold chosen before it is seen.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pandas as pd

from models import metrics
from models.labels import is_low_adhesion, low_adhesion_score

log = logging.getLogger(__name__)

#: how the false-alarm bound is applied to the validation windows: to all of them, or to each vehicle
THRESHOLD_SCOPES = ("pooled", "vehicle")


def fix_threshold(y_val: np.ndarray, proba_val: np.ndarray, classes: np.ndarray, max_false_alarm_rate: float,
                  scope: str = "pooled", groups: np.ndarray | None = None) -> dict[str, Any]:
    """The decision threshold on P(low) + P(very low), fixed on validation windows beforehand.

    ``scope`` ``pooled``: the lowest threshold that flags at most ``max_false_alarm_rate`` of the
    validation dry/wet windows (:func:`models.metrics.detection_at_far`). ``vehicle``: the lowest
    that keeps that bound on every validation vehicle (``groups``, one label per window) with dry/wet
    windows: a window is flagged at ``score >= threshold`` and each vehicle's false-alarm rate falls
    as the threshold rises, so the vehicle whose bound needs the highest threshold decides
    (``deciding_group``). It asks the bound of the worst coach seen, not of their mixture, of a
    threshold that must hold on coaches never seen. Placed as ``detection_at_far`` places it: midway
    between the deciding vehicle's highest negative score that must stay unflagged and the next larger
    score of any validation window. ``threshold`` is None when the validation set holds no dry/wet
    window (then no split gets fixed-threshold rates).
    """
    if scope not in THRESHOLD_SCOPES:
        raise ValueError(f"scope must be one of {', '.join(THRESHOLD_SCOPES)}, got {scope!r}")
    if scope == "vehicle" and groups is None:
        raise ValueError("threshold_scope 'vehicle' needs the validation windows' vehicles")
    y_val = np.asarray(y_val)
    labelled = ~pd.isna(y_val)
    y, p = y_val[labelled].astype(int), proba_val[labelled]
    out: dict[str, Any] = {"chosen_on": "validation", "scope": scope, "n_windows": int(len(y)),
                           "max_false_alarm_rate": max_false_alarm_rate}
    if not (~is_low_adhesion(y)).any():
        log.warning("no dry/wet validation windows: no decision threshold (configs/splits.yaml validation)")
        return {"threshold": None, **out, "n_negative": 0}
    score = low_adhesion_score(p, classes)
    if scope == "vehicle":
        g = np.asarray(groups)[labelled]
        cuts = {str(k): metrics.false_alarm_cut(y[g == k], score[g == k], max_false_alarm_rate)
                for k in pd.unique(g) if (~is_low_adhesion(y[g == k])).any()}
        deciding = max(cuts, key=lambda k: (cuts[k], k))
        cut = cuts[deciding]
        out.update({"n_groups": len(cuts), "deciding_group": deciding})
    else:
        cut = metrics.false_alarm_cut(y, score, max_false_alarm_rate)
    det = metrics.detection_at_threshold(y, score, metrics.threshold_above(score, cut), max_false_alarm_rate)
    out.update({"threshold": det.threshold, "n_negative": det.n_negative, "n_positive": det.n_positive,
                "validation_detection_rate": det.detection_rate, "validation_false_alarm_rate": det.false_alarm_rate})
    return out


def threshold_groups(table: pd.DataFrame, rows: np.ndarray) -> np.ndarray:
    """The vehicle of each of ``rows`` (``vehicle_id``; a run without one is its own group)."""
    run = table["run_id"].astype(str).to_numpy()[rows]
    if "vehicle_id" not in table:
        return run
    veh = table["vehicle_id"].to_numpy()[rows]
    return np.where(pd.isna(veh), run, veh.astype(str))

