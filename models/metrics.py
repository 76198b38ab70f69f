"""Evaluation metrics over the four adhesion levels: pure functions of label and score arrays.

Classification: accuracy, macro-F1, per-class recall, a 4 x 4 confusion
matrix, from :mod:`sklearn.metrics` (with the level set fixed and the input
checked here). What scikit-learn lacks is written here: detection (low + very
low against dry + wet), the detection rate at a false-alarm rate of at most 2 %
per window with the score threshold that achieves it (and the rates of a
threshold fixed beforehand); and for step runs, the delay from the step to the
first sustained detection, in seconds and metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn import metrics as skm

from models.labels import ALL_LEVELS, LEVEL_NAMES, is_low_adhesion, low_adhesion_score


def _labels(y, name: str) -> np.ndarray:
    arr = np.asarray(y)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    return arr.astype(np.int64)


def _pair(y_true, y_pred):
    yt, yp = _labels(y_true, "y_true"), _labels(y_pred, "y_pred")
    if yt.shape != yp.shape:
        raise ValueError(f"y_true has {yt.shape[0]} windows but y_pred has {yp.shape[0]}")
    return yt, yp


def confusion_matrix(y_true, y_pred, labels=ALL_LEVELS) -> np.ndarray:
    """Counts C[i, j] of windows of true level ``labels[i]`` predicted as ``labels[j]``.

    :func:`sklearn.metrics.confusion_matrix` with all four levels always as rows and
    columns (zeros where absent); labels outside ``labels`` raise ValueError (scikit-learn
    would drop them silently).
    """
    yt, yp = _pair(y_true, y_pred)
    labels = np.asarray(labels, dtype=np.int64)
    for name, arr in (("y_true", yt), ("y_pred", yp)):
        unknown = np.setdiff1d(np.unique(arr), labels)
        if unknown.size:
            raise ValueError(f"{name} holds level(s) {unknown.tolist()} outside {labels.tolist()}")
    return skm.confusion_matrix(yt, yp, labels=labels)


def accuracy(y_true, y_pred) -> float:
    """Fraction of windows whose predicted level equals the true level [-] (NaN when empty)."""
    yt, yp = _pair(y_true, y_pred)
    return float(skm.accuracy_score(yt, yp)) if yt.size else float("nan")


def per_class_recall(y_true, y_pred, labels=ALL_LEVELS) -> dict[str, float]:
    """Recall of each level by name (``{"dry": ..., "very_low": ...}``); NaN for a level with no true windows."""
    yt, yp = _pair(y_true, y_pred)
    recall = skm.recall_score(yt, yp, labels=list(labels), average=None, zero_division=np.nan)
    return {_name(level): float(r) for level, r in zip(labels, recall)}


def macro_f1(y_true, y_pred, labels=None) -> float:
    """Unweighted mean of per-level F1 [-] (:func:`sklearn.metrics.f1_score`, ``average="macro"``).

    ``labels=None`` averages over the levels present in ``y_true`` or ``y_pred``,
    so a split without very-low windows is not charged a zero for it; a level that
    is only predicted counts with F1 = 0.
    """
    yt, yp = _pair(y_true, y_pred)
    if labels is None:
        labels = np.union1d(yt, yp)
    if len(labels) == 0:
        return float("nan")
    return float(skm.f1_score(yt, yp, labels=list(labels), average="macro", zero_division=0.0))


@dataclass(frozen=True)
class DetectionResult:
    """Low-adhesion detection at a bounded false-alarm rate."""

    detection_rate: float  #: fraction of low/very-low windows with score >= threshold [-]
    false_alarm_rate: float  #: fraction of dry/wet windows with score >= threshold [-]
    threshold: float  #: decision threshold on P(low) + P(very low) [-]
    max_false_alarm_rate: float  #: the bound asked for [-]
    n_positive: int  #: low/very-low windows
    n_negative: int  #: dry/wet windows

    def as_dict(self) -> dict:
        """Plain dict (JSON-ready)."""
        return asdict(self)


def detection_at_far(y_true, score, max_false_alarm_rate: float = 0.02) -> DetectionResult:
    """Highest detection rate of low adhesion whose per-window false-alarm rate is <= the bound.

    Parameters
    ----------
    y_true : array of shape (n,)
        True levels (positives: low, very low; negatives: dry, wet). [-]
    score : array of shape (n,)
        Low-adhesion score, e.g. P(low) + P(very low) from
        :func:`models.labels.low_adhesion_score`; larger means more likely low. [-]
    max_false_alarm_rate : float, default 0.02
        Bound on the fraction of negative windows flagged. [-]

    Returns
    -------
    DetectionResult
        A window is flagged when ``score >= threshold``.

    Notes
    -----
    With the negative scores sorted descending, :math:`s_{(1)} \\ge s_{(2)} \\ge \\dots`,
    and :math:`k = \\lfloor \\text{FAR}_{max} \\, n_{neg} \\rfloor` allowed false
    alarms, any threshold :math:`\\le s_{(k+1)}` flags at least :math:`k + 1`
    negatives, so the lowest admissible threshold (hence the highest detection
    rate) lies just above :math:`s_{(k+1)}`. We take the midpoint between
    :math:`s_{(k+1)}` and the next larger score of any window, which flags the
    same windows here and generalises better than a value glued to a sample.
    Ties are handled by construction: every flagged negative is strictly above
    :math:`s_{(k+1)}`, so at most :math:`k` are flagged. NaN scores are never
    flagged. With no negatives the threshold is the lowest score.
    """
    yt = _labels(y_true, "y_true")
    s = np.asarray(score, dtype=float)
    if s.shape != yt.shape:
        raise ValueError(f"score has shape {s.shape} but y_true has {yt.shape}")
    if not 0.0 <= max_false_alarm_rate <= 1.0:
        raise ValueError(f"max_false_alarm_rate must be in [0, 1], got {max_false_alarm_rate!r}")
    threshold = threshold_above(s, false_alarm_cut(yt, s, max_false_alarm_rate))
    return detection_at_threshold(yt, s, threshold, max_false_alarm_rate)


def false_alarm_cut(y_true, score, max_false_alarm_rate: float) -> float:
    """The negative score a threshold must exceed to flag at most ``max_false_alarm_rate`` of the negatives.

    :math:`s_{(k+1)}` of :func:`detection_at_far` (negative scores sorted descending, :math:`k =
    \\lfloor \\text{FAR}_{max} \\, n_{neg} \\rfloor`, NaN scores counted as negatives never flagged); -inf when
    the bound allows flagging every finite negative. ``y_true`` and ``score`` as there, already arrays.
    """
    negative = ~is_low_adhesion(y_true)
    s_neg = np.sort(score[negative & np.isfinite(score)])[::-1]
    k = int(np.floor(max_false_alarm_rate * int(negative.sum()) + 1e-9))
    return float(s_neg[k]) if k < s_neg.size else float("-inf")


def threshold_above(score, cut: float) -> float:
    """The threshold that flags exactly the finite scores above ``cut`` (-inf: all of them).

    Midway between ``cut`` and the next larger score (:func:`detection_at_far`'s placement), just above
    ``cut`` when none is larger, the lowest finite score for -inf (NaN when there is none).
    """
    finite = score[np.isfinite(score)]
    if cut == float("-inf"):
        return float(finite.min()) if finite.size else float("nan")
    above = finite[finite > cut]
    return float(0.5 * (cut + above.min())) if above.size else float(np.nextafter(cut, np.inf))


def detection_at_threshold(y_true, score, threshold: float,
                           max_false_alarm_rate: float = float("nan")) -> DetectionResult:
    """Detection and false-alarm rates of a threshold chosen elsewhere (e.g. on training windows).

    :func:`detection_at_far` picks the threshold on the windows it scores (the
    best achievable); applying a threshold fixed beforehand shows whether the
    2 % bound still holds on unseen data. A window is flagged when ``score >= threshold``.
    """
    yt = _labels(y_true, "y_true")
    s = np.asarray(score, dtype=float)
    if s.shape != yt.shape:
        raise ValueError(f"score has shape {s.shape} but y_true has {yt.shape}")
    positive = is_low_adhesion(yt)
    flagged = np.isfinite(s) & (s >= threshold)
    n_neg, n_pos = int((~positive).sum()), int(positive.sum())
    far = float(flagged[~positive].mean()) if n_neg else float("nan")
    det = float(flagged[positive].mean()) if n_pos else float("nan")
    return DetectionResult(det, far, float(threshold), float(max_false_alarm_rate), n_pos, n_neg)


@dataclass(frozen=True)
class StepDelay:
    """Delay from an adhesion step to the first sustained detection (NaN when never detected)."""

    delay_s: float  #: [s]
    delay_m: float  #: [m]
    detect_time_s: float  #: time of the first window of the sustained run [s]
    consecutive: int  #: windows in a row required [-]

    def as_dict(self) -> dict:
        """Plain dict (JSON-ready)."""
        return asdict(self)


def step_detection_delay(time_s, distance_m, detected, step_time_s: float, consecutive: int = 3) -> StepDelay:
    """Delay from the step to the first window that starts ``consecutive`` detections in a row.

    Parameters
    ----------
    time_s : array of shape (n,)
        Time of each window, increasing; use the window end (``window_end_s``),
        the moment its data is complete. [s]
    distance_m : array of shape (n,)
        Distance of each window, same convention (``window_end_m``). [m]
    detected : bool array of shape (n,)
        True where the window is classed low adhesion (predicted level low or
        very low, or the score above the FAR threshold). [-]
    step_time_s : float
        Time of the adhesion step. [s]
    consecutive : int, default 3
        Number of consecutive detected windows that counts as sustained. [-]

    Returns
    -------
    StepDelay
        ``delay_s = t_i - t_step`` and ``delay_m = x_i - x(t_step)`` for the
        first window ``i`` with ``t_i >= t_step`` such that windows
        ``i .. i + consecutive - 1`` are all detected; ``x(t_step)`` is
        interpolated linearly in ``(time_s, distance_m)``. NaN when no such run
        exists (detections before the step are ignored: false alarms, not detections).
    """
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(distance_m, dtype=float)
    d = np.asarray(detected, dtype=bool)
    if not (t.shape == x.shape == d.shape) or t.ndim != 1:
        raise ValueError(f"time_s, distance_m, detected must be 1-D of one length, got {t.shape}, {x.shape}, {d.shape}")
    if consecutive < 1:
        raise ValueError(f"consecutive must be >= 1, got {consecutive!r}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("time_s must be strictly increasing")
    nan = float("nan")
    after = t >= step_time_s
    ok = (d & after).astype(np.int64)
    if ok.size < consecutive:
        return StepDelay(nan, nan, nan, int(consecutive))
    run = np.convolve(ok, np.ones(consecutive, dtype=np.int64), mode="valid")  # run[i] = sum ok[i:i+k]
    hits = np.flatnonzero(run == consecutive)
    if hits.size == 0:
        return StepDelay(nan, nan, nan, int(consecutive))
    i = int(hits[0])
    x_step = float(np.interp(step_time_s, t, x))
    return StepDelay(float(t[i] - step_time_s), float(x[i] - x_step), float(t[i]), int(consecutive))


def classification_report(y_true, y_pred, proba=None, classes=None, max_false_alarm_rate: float = 0.02) -> dict:
    """All per-window metrics as one JSON-ready dict.

    Keys: ``n_windows``, ``accuracy``, ``macro_f1``, ``recall`` (by level name),
    ``confusion_matrix`` (4 x 4 nested list, rows true dry..very_low, columns
    predicted), ``confusion_labels``, and, when ``proba`` and ``classes`` are
    given, ``low_adhesion_detection`` (:class:`DetectionResult` as a dict).
    """
    report = {
        "n_windows": int(np.asarray(y_true).shape[0]),
        "accuracy": accuracy(y_true, y_pred),
        "macro_f1": macro_f1(y_true, y_pred),
        "recall": per_class_recall(y_true, y_pred),
        "confusion_matrix": confusion_matrix(y_true, y_pred).tolist(),
        "confusion_labels": list(LEVEL_NAMES),
    }
    if proba is not None:
        if classes is None:
            raise ValueError("classification_report: proba needs classes (the model's classes_)")
        score = low_adhesion_score(proba, classes)
        report["low_adhesion_detection"] = detection_at_far(y_true, score, max_false_alarm_rate).as_dict()
    return report


def _name(level) -> str:
    level = int(level)
    return LEVEL_NAMES[level] if 0 <= level < len(LEVEL_NAMES) else str(level)
