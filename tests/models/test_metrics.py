"""Metrics against hand-computed values, the FAR bound against brute force, hand-computed step delays."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models.labels import low_adhesion_score
from models.metrics import (accuracy, classification_report, confusion_matrix, detection_at_far,
                            detection_at_threshold, macro_f1, per_class_recall, step_detection_delay)


def test_classification_metrics_hand_computed():
    # y_true 0 0 1 1 2 3 / y_pred 0 1 1 1 2 2: per level (TP, FP, FN) = dry (1, 0, 1), wet (2, 1, 0),
    # low (1, 1, 0), very low (0, 0, 1); F1 = 2TP / (2TP + FP + FN) = 2/3, 4/5, 2/3, 0.
    y_true, y_pred = [0, 0, 1, 1, 2, 3], [0, 1, 1, 1, 2, 2]
    assert_allclose(accuracy(y_true, y_pred), 4 / 6, rtol=0, atol=1e-12)
    assert_allclose(macro_f1(y_true, y_pred), (2 / 3 + 4 / 5 + 2 / 3 + 0) / 4, rtol=0, atol=1e-12)
    assert per_class_recall(y_true, y_pred) == {"dry": 0.5, "wet": 1.0, "low": 1.0, "very_low": 0.0}
    assert_array_equal(confusion_matrix(y_true, y_pred), [[1, 1, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 1, 0]])
    # levels absent from a split: averaged over the levels present (a predicted-only level counts 0)
    assert_allclose(macro_f1([0, 0, 1], [0, 1, 1]), 2 / 3, rtol=0, atol=1e-12)
    assert_allclose(macro_f1([0, 0], [0, 3]), (2 / 3 + 0) / 2, rtol=0, atol=1e-12)
    recall = per_class_recall([0, 0, 1], [0, 1, 1])
    assert recall["dry"] == 0.5 and recall["wet"] == 1.0
    assert np.isnan(recall["low"]) and np.isnan(recall["very_low"])
    assert np.isnan(accuracy([], []))


def test_confusion_matrix_always_has_four_levels_and_rejects_unknown():
    cm = confusion_matrix([0, 0, 1], [0, 1, 1])
    assert_array_equal(cm, [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])
    with pytest.raises(ValueError, match="y_pred holds level"):
        confusion_matrix([0, 1], [0, 7])
    with pytest.raises(ValueError, match="2 windows"):
        accuracy([0, 1], [0, 1, 2])


def _brute_force_best(y, s, max_far):
    """Best detection over every candidate threshold (each distinct score and +inf)."""
    pos = np.isin(y, (2, 3))
    best = 0.0
    for t in np.concatenate([np.unique(s), [np.inf]]):
        flagged = s >= t
        if flagged[~pos].mean() <= max_far:
            best = max(best, flagged[pos].mean())
    return best


@pytest.mark.parametrize("seed", range(6))
def test_detection_meets_far_bound_and_is_optimal(seed):
    rng = np.random.default_rng(100 + seed)
    y = rng.integers(0, 4, 400)
    s = np.clip(0.25 * np.isin(y, (2, 3)) + 0.3 * rng.random(400), 0, 1)
    if seed % 2:
        s = np.round(s, 1)  # heavy ties
    result = detection_at_far(y, s, 0.02)
    flagged = s >= result.threshold
    neg = ~np.isin(y, (2, 3))
    assert flagged[neg].mean() <= 0.02
    assert_allclose(result.false_alarm_rate, flagged[neg].mean(), atol=0)
    assert_allclose(result.detection_rate, _brute_force_best(y, s, 0.02), atol=1e-12)
    assert result.n_positive + result.n_negative == 400


def test_detection_hand_computed():
    # 100 negatives scored 0.00..0.99, 4 positives; k = floor(0.02 * 100) = 2 false alarms allowed,
    # so the threshold lies between the 3rd-largest negative 0.97 and the next score above it (0.975)
    y = np.array([0] * 100 + [2, 3, 2, 3])
    s = np.concatenate([np.arange(100) / 100, [0.5, 0.975, 0.99, 1.0]])
    r = detection_at_far(y, s, 0.02)
    assert_allclose(r.threshold, 0.9725, atol=1e-12)
    assert_allclose(r.false_alarm_rate, 0.02, atol=1e-12)
    assert_allclose(r.detection_rate, 0.75, atol=1e-12)
    # the same threshold applied again gives the same rates (two routes)
    again = detection_at_threshold(y, s, r.threshold, 0.02)
    assert (again.detection_rate, again.false_alarm_rate) == (r.detection_rate, r.false_alarm_rate)
    # a threshold of 0.5: negatives 0.50..0.99 flagged (50 of 100), all 4 positives
    half = detection_at_threshold(y, s, 0.5)
    assert_allclose([half.false_alarm_rate, half.detection_rate], [0.5, 1.0], atol=1e-12)


def test_low_adhesion_score_sums_low_and_very_low_columns():
    proba = np.array([[0.1, 0.2, 0.3, 0.4], [0.7, 0.1, 0.2, 0.0]])
    assert_allclose(low_adhesion_score(proba, [0, 1, 2, 3]), [0.7, 0.2], atol=1e-12)
    assert_allclose(low_adhesion_score(proba[:, :3] / proba[:, :3].sum(1, keepdims=True), [0, 1, 2]),
                    [0.5, 0.2], atol=1e-12)


def test_step_delay_hand_computed():
    # window ends every 0.5 s from 20 s at 50 m/s; step at 30 s (distance 1500 m)
    t = 20.0 + 0.5 * np.arange(60)
    x = 50.0 * t
    detected = np.zeros(60, bool)
    detected[[4, 5, 6]] = True  # 22.0-23.0 s: a false alarm before the step, ignored
    detected[[21, 23, 24]] = True  # 30.5, 31.5, 32.0 s: not three in a row
    detected[26:] = True  # from 33.0 s on: sustained
    r = step_detection_delay(t, x, detected, step_time_s=30.0, consecutive=3)
    assert_allclose([r.delay_s, r.delay_m, r.detect_time_s], [3.0, 150.0, 33.0], atol=1e-12)
    r1 = step_detection_delay(t, x, detected, step_time_s=30.0, consecutive=1)
    assert_allclose([r1.delay_s, r1.delay_m], [0.5, 25.0], atol=1e-12)


def test_step_delay_nan_when_never_sustained_and_validates():
    t = np.arange(10.0)
    r = step_detection_delay(t, 10 * t, np.array([0, 1, 1, 0, 1, 1, 0, 1, 1, 0], bool), 0.0, consecutive=3)
    assert np.isnan(r.delay_s) and np.isnan(r.delay_m)
    with pytest.raises(ValueError, match="increasing"):
        step_detection_delay(t[::-1], t, np.ones(10, bool), 0.0)


def test_classification_report_is_json_ready():
    import json

    y = np.array([0, 1, 2, 3, 2, 0])
    proba = np.eye(4)[[0, 1, 2, 3, 1, 0]]
    report = classification_report(y, proba.argmax(1), proba, [0, 1, 2, 3])
    json.dumps(report)
    assert report["confusion_labels"] == ["dry", "wet", "low", "very_low"]
    assert_allclose(report["accuracy"], 5 / 6, atol=1e-12)
    assert report["low_adhesion_detection"]["n_positive"] == 3
