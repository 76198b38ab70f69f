"""ThresholdClassifier: the paper's S&G-magnitude thresholds (sec. IV-A, Fig. 7)."""

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models.threshold import ThresholdClassifier

from models_synthetic import SG, SG_MEANS


def _exact_median_data(medians, spread=0.04):
    """Windows whose class medians are exactly ``medians`` (symmetric offsets around 0)."""
    offsets = np.array([-2, -1, 0, 1, 2]) * spread / 2
    x = np.concatenate([m + offsets for m in medians])
    y = np.repeat(np.arange(len(medians)), len(offsets))
    return x[:, None], y


def test_recovers_midpoints_between_class_medians():
    medians = (0.0, -0.3, -0.5, -0.65)
    X, y = _exact_median_data(medians)
    clf = ThresholdClassifier(feature=0).fit(X, y)
    assert_allclose(clf.medians_, medians, atol=1e-12)
    # hand-computed midpoints of the sorted medians -0.65 < -0.5 < -0.3 < 0
    assert_allclose(clf.thresholds_, [-0.575, -0.4, -0.15], atol=1e-12)
    assert_array_equal(clf.order_, [3, 2, 1, 0])
    assert_array_equal(clf.predict([[-0.7], [-0.45], [-0.2], [0.3]]), [3, 2, 1, 0])


def test_non_monotonic_order_follows_the_medians():
    # very low above low (docs/design.md 4 "What to expect"): sorted -0.5 low, -0.4 very low, -0.3 wet, 0 dry
    X, y = _exact_median_data((0.0, -0.3, -0.5, -0.4), spread=0.02)
    clf = ThresholdClassifier(feature=0).fit(X, y)
    assert_allclose(clf.thresholds_, [-0.45, -0.35, -0.15], atol=1e-12)
    assert_array_equal(clf.predict([[-0.6], [-0.42], [-0.32], [0.1]]), [2, 3, 1, 0])


def test_nan_gets_highest_prior_class_and_prior_probabilities():
    X, y = _exact_median_data((0.0, -0.3, -0.5, -0.65))
    X = np.vstack([X, [[np.nan]] * 3])
    y = np.concatenate([y, [1, 1, 1]])  # wet is now the most frequent class (8 of 23 windows)
    for proba in ("soft", "hard"):
        clf = ThresholdClassifier(feature=0, proba=proba).fit(X, y)
        assert clf.nan_class_ == 1
        p = clf.predict_proba([[np.nan]])
        expected = clf.class_prior_ if proba == "soft" else np.eye(4)[1]
        assert_allclose(p[0], expected, atol=1e-12)
        assert clf.predict([[np.nan]])[0] == 1
    assert_allclose(clf.class_prior_, [5 / 23, 8 / 23, 5 / 23, 5 / 23], atol=1e-12)


def test_soft_and_hard_agree_on_predictions_and_soft_is_graded(rng):
    X, y = _exact_median_data((0.0, -0.3, -0.5, -0.65))
    soft = ThresholdClassifier(feature=0).fit(X, y)
    hard = ThresholdClassifier(feature=0, proba="hard").fit(X, y)
    x = rng.uniform(-1.0, 0.5, size=(500, 1))
    assert_array_equal(soft.predict(x), hard.predict(x))
    # hard is the threshold rule written another way: count thresholds below x
    by_count = soft.classes_[soft.order_[(x[:, :1] >= soft.thresholds_[None, :]).sum(axis=1)]]
    assert_array_equal(hard.predict(x), by_count)
    p = soft.predict_proba(x)
    assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    assert np.all((p > 0) & (p < 1))
    # P(dry) increases monotonically with the S&G magnitude
    order = np.argsort(x[:, 0])
    assert np.all(np.diff(p[order, 0]) >= -1e-12)


def test_dataframe_selects_the_named_column(feature_table):
    clf = ThresholdClassifier().fit(feature_table, feature_table["label"])
    assert list(clf.feature_names_in_) == [SG]
    # medians recovered within noise: 0.05 / sqrt(~36 windows) ~ 0.008
    assert_allclose(clf.medians_, SG_MEANS, atol=0.03)
    acc = np.mean(clf.predict(feature_table) == feature_table["label"].to_numpy())
    assert acc > 0.8
    with pytest.raises(ValueError, match=SG):
        clf.predict(feature_table.drop(columns=[SG]))


def test_bad_parameters_and_shapes_raise_clear_errors():
    X, y = _exact_median_data((0.0, -0.3))
    with pytest.raises(ValueError, match="proba"):
        ThresholdClassifier(feature=0, proba="fuzzy").fit(X, y)
    with pytest.raises(ValueError, match="one column"):
        ThresholdClassifier().fit(np.hstack([X, X]), y)
    with pytest.raises(ValueError, match="no finite value"):
        ThresholdClassifier(feature=0).fit(np.where(y[:, None] == 1, np.nan, X), y)
    df = pd.DataFrame({"other": X[:, 0]})
    with pytest.raises(ValueError, match="lacks column"):
        ThresholdClassifier().fit(df, y)
