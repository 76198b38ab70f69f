"""The decision threshold fixed on validation windows (pipeline/decision.py)."""

import numpy as np
import pytest

from models import metrics
from models.labels import low_adhesion_score
from pipeline.decision import fix_threshold

CLASSES = np.array([0, 1, 2, 3])  # dry, wet, low, very low


def _validation(seed=0, n_vehicles=4, n=400):
    """Windows of ``n_vehicles`` coaches; vehicle k's dry/wet scores sit k * 0.05 higher (a biased coach)."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 4, size=n_vehicles * n)
    groups = np.repeat([f"mk3-{k:03d}" for k in range(n_vehicles)], n)
    shift = np.repeat(np.arange(n_vehicles) * 0.05, n)
    p_low = np.clip(np.where(y >= 2, 0.7, 0.2) + shift + rng.normal(0, 0.1, y.size), 0.0, 1.0)
    proba = np.column_stack([(1 - p_low) / 2, (1 - p_low) / 2, p_low / 2, p_low / 2])
    return y, proba, groups


def test_pooled_is_detection_at_far_on_every_validation_window():
    y, proba, groups = _validation()
    d = fix_threshold(y, proba, CLASSES, 0.05, "pooled", groups)
    ref = metrics.detection_at_far(y, low_adhesion_score(proba, CLASSES), 0.05)
    assert d["threshold"] == ref.threshold and d["validation_false_alarm_rate"] == ref.false_alarm_rate
    assert d["scope"] == "pooled"


def test_vehicle_scope_keeps_the_bound_on_every_vehicle_and_is_the_lowest_such_threshold():
    y, proba, groups = _validation()
    score = low_adhesion_score(proba, CLASSES)
    d = fix_threshold(y, proba, CLASSES, 0.05, "vehicle", groups)
    thr = d["threshold"]
    neg = y < 2

    def worst_far(t):
        return max(np.mean(score[(groups == g) & neg] >= t) for g in np.unique(groups))

    assert worst_far(thr) <= 0.05
    # the second route: brute force over every window's score, the lowest that keeps every coach at <= 5 %
    admissible = [t for t in np.unique(score) if worst_far(t) <= 0.05]
    assert np.array_equal(score >= thr, score >= min(admissible))
    # the biased coach decides, and pooling its windows with the others' lets it exceed the bound
    assert d["deciding_group"] == "mk3-003" and d["n_groups"] == 4
    pooled = fix_threshold(y, proba, CLASSES, 0.05, "pooled", groups)["threshold"]
    assert pooled < thr and np.mean(score[(groups == "mk3-003") & neg] >= pooled) > 0.05


def test_one_vehicle_gives_the_pooled_threshold_and_bad_arguments_say_so():
    y, proba, _ = _validation(n_vehicles=1)
    one = np.full(y.size, "mk3-000")
    assert fix_threshold(y, proba, CLASSES, 0.05, "vehicle", one)["threshold"] == \
        fix_threshold(y, proba, CLASSES, 0.05, "pooled")["threshold"]
    with pytest.raises(ValueError, match="needs the validation windows' vehicles"):
        fix_threshold(y, proba, CLASSES, 0.05, "vehicle")
    with pytest.raises(ValueError, match="scope must be one of pooled, vehicle"):
        fix_threshold(y, proba, CLASSES, 0.05, "per-run", one)


def test_no_dry_or_wet_window_gives_no_threshold():
    y = np.array([2, 3, 3])
    proba = np.tile([0.1, 0.1, 0.4, 0.4], (3, 1))
    assert fix_threshold(y, proba, CLASSES, 0.05, "vehicle", np.array(["a", "a", "b"]))["threshold"] is None
