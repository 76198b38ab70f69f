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
    y_val = np.asarray(y_val)
    labelled = ~pd.isna(y_val)
    y, p = y_val[labelled].astype(int), proba_val[labelled]
    n_neg = int((~is_low_adhesion(y)).sum())
    base = {"chosen_on": "validation", "scope": scope, "n_windows": int(len(y)),
            "max_false_alarm_rate": max_false_alarm_rate}
    if n_neg == 0:
        log.warning("no dry/wet validation windows: no decision threshold (configs/splits.yaml validation)")
        return {"threshold": None, **base, "n_negative": 0}
    if scope not in THRESHOLD_SCOPES:
        raise ValueError(f"scope must be one of {', '.join(THRESHOLD_SCOPES)}, got {scope!r}")
    score = low_adhesion_score(p, classes)
    det = metrics.detection_at_far(y, score, max_false_alarm_rate)
    out = dict(base)
    if scope == "vehicle":
        if groups is None:
            raise ValueError("threshold_scope 'vehicle' needs the validation windows' vehicles")
        g = np.asarray(groups)[labelled]
        cuts = {str(k): _cut(y[g == k], score[g == k], max_false_alarm_rate)
                for k in pd.unique(g) if (~is_low_adhesion(y[g == k])).any()}
        worst = max(cuts, key=lambda k: (cuts[k], k))
        det = metrics.detection_at_threshold(y, score, _just_above(score, cuts[worst]), max_false_alarm_rate)
        out.update({"n_groups": len(cuts), "deciding_group": worst})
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


def _cut(y: np.ndarray, score: np.ndarray, max_false_alarm_rate: float) -> float:
    """The negative score a threshold must exceed to flag at most the bound's share of the negatives
    (:func:`models.metrics.detection_at_far`'s s_(k+1)); -inf when the bound allows flagging them all."""
    s_neg = np.sort(score[~is_low_adhesion(y) & np.isfinite(score)])[::-1]
    k = int(np.floor(max_false_alarm_rate * int((~is_low_adhesion(y)).sum()) + 1e-9))
    return float(s_neg[k]) if k < s_neg.size else float("-inf")


def _just_above(score: np.ndarray, cut: float) -> float:
    """The lowest threshold that flags no window at or below ``cut``, midway to the next score."""
    finite = score[np.isfinite(score)]
    if cut == float("-inf"):
        return float(finite.min()) if finite.size else float("nan")
    above = finite[finite > cut]
    return float(0.5 * (cut + above.min())) if above.size else float(np.nextafter(cut, np.inf))
