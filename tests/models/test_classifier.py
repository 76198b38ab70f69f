"""Calibrated gradient boosting over a synthetic feature table (NaN in reference-dependent columns)."""

import numpy as np
import pytest
from models_synthetic import FEATURES, SG
from numpy.testing import assert_allclose

from models.classifier import GradientBoostingAdhesionClassifier
from models.labels import low_adhesion_score
from models.metrics import detection_at_far, macro_f1
from models.threshold import ThresholdClassifier

SMALL = dict(max_iter=40, max_leaf_nodes=8, n_threads=1, random_state=0)


def test_default_columns_are_the_contract_features(feature_table):
    clf = GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, feature_table["label"])
    # label, window_*, pass_index, speed and string columns are never features
    assert clf.feature_columns_ == FEATURES
    assert list(clf.feature_names_in_) == FEATURES


def test_beats_threshold_on_unseen_runs_with_nan(split_tables):
    train, test = split_tables
    assert train[SG].isna().mean() > 0.05  # NaN rows are really there
    gb = GradientBoostingAdhesionClassifier(**SMALL).fit(train, train["label"], groups=train["run_id"])
    th = ThresholdClassifier().fit(train, train["label"])
    y = test["label"].to_numpy()
    f1_gb, f1_th = macro_f1(y, gb.predict(test)), macro_f1(y, th.predict(test))
    # KBF moment RMS separates levels where the S&G column is NaN; the threshold must guess there
    assert f1_gb > 0.95
    assert f1_gb > f1_th + 0.03
    p = gb.predict_proba(test)
    assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    # detection of low + very low at <= 2 % false alarms, both models through the same metric
    det_gb = detection_at_far(y, low_adhesion_score(p, gb.classes_), 0.02)
    det_th = detection_at_far(y, low_adhesion_score(th.predict_proba(test), th.classes_), 0.02)
    assert det_gb.false_alarm_rate <= 0.02 and det_th.false_alarm_rate <= 0.02
    assert det_gb.detection_rate > 0.95
    assert det_gb.detection_rate > det_th.detection_rate  # NaN S&G rows cannot be detected by the baseline


def test_calibration_mean_probability_matches_frequency(split_tables):
    train, test = split_tables
    gb = GradientBoostingAdhesionClassifier(**SMALL).fit(train, train["label"], groups=train["run_id"])
    p = gb.predict_proba(test)
    freq = np.bincount(test["label"], minlength=4) / len(test)
    assert_allclose(p.mean(axis=0), freq, atol=0.03)


def test_explicit_columns_order_and_missing_column_error(feature_table):
    cols = ["kbf_M_rms__ws1_Nm", SG]
    clf = GradientBoostingAdhesionClassifier(feature_columns=cols, calibration="sigmoid", **SMALL)
    clf.fit(feature_table, feature_table["label"])
    assert list(clf.feature_names_in_) == cols
    # extra or reordered columns in the table are fine: selection is by name
    shuffled = feature_table[feature_table.columns[::-1]]
    assert_allclose(clf.predict_proba(shuffled), clf.predict_proba(feature_table), atol=0)
    with pytest.raises(ValueError, match="kbf_M_rms__ws1_Nm"):
        clf.predict(feature_table.drop(columns=["kbf_M_rms__ws1_Nm"]))


def test_seeded_fit_is_reproducible_and_calibration_choices(feature_table):
    y = feature_table["label"]
    a = GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, y).predict_proba(feature_table)
    b = GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, y).predict_proba(feature_table)
    assert_allclose(a, b, atol=0)
    raw = GradientBoostingAdhesionClassifier(calibration="none", **SMALL).fit(feature_table, y)
    assert raw.n_iter_ == 40
    with pytest.raises(ValueError, match="calibration"):
        GradientBoostingAdhesionClassifier(calibration="platt").fit(feature_table, y)


def test_grouped_calibration_folds_never_split_a_run(feature_table, monkeypatch):
    import models.classifier as mc

    seen = []
    real = mc.CalibratedClassifierCV

    def spy(estimator, method, cv):
        seen.extend(cv)
        return real(estimator, method=method, cv=cv)

    monkeypatch.setattr(mc, "CalibratedClassifierCV", spy)
    groups = feature_table["run_id"].to_numpy()
    GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, feature_table["label"], groups=groups)
    assert len(seen) == 3
    for train_idx, test_idx in seen:
        assert set(groups[train_idx]).isdisjoint(groups[test_idx])


def test_single_hold_out_calibration_is_the_first_grouped_fold(feature_table, monkeypatch):
    """cv=1 fits one booster and calibrates it on the first of the three grouped folds (the same split
    that cv=3 uses first); cv < 1 is refused."""
    import models.classifier as mc

    seen = {}
    real = mc.CalibratedClassifierCV

    def spy(estimator, method, cv):
        seen.setdefault("splits", []).append(list(cv))
        return real(estimator, method=method, cv=cv)

    monkeypatch.setattr(mc, "CalibratedClassifierCV", spy)
    groups = feature_table["run_id"].to_numpy()
    y = feature_table["label"]
    three = GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, y, groups=groups)
    one = GradientBoostingAdhesionClassifier(cv=1, **SMALL).fit(feature_table, y, groups=groups)
    (splits3, splits1) = seen["splits"]
    assert len(splits1) == 1
    assert_allclose(splits1[0][0], splits3[0][0], atol=0)
    assert_allclose(splits1[0][1], splits3[0][1], atol=0)
    assert len(one.estimator_.calibrated_classifiers_) == 1 and len(three.estimator_.calibrated_classifiers_) == 3
    with pytest.raises(ValueError, match="cv must be >= 1"):
        GradientBoostingAdhesionClassifier(cv=0, **SMALL).fit(feature_table, y, groups=groups)


ORDINAL = dict(SMALL, ordinal=True)


def test_ordinal_probabilities_are_differences_of_one_booster_per_threshold(split_tables):
    """Frank & Hall (2001): P(level > k) from one binary model per threshold; two routes to each of them."""
    train, test = split_tables
    groups = train["run_id"]
    ordinal = GradientBoostingAdhesionClassifier(**ORDINAL).fit(train, train["label"], groups=groups)
    above = ordinal.exceedance_proba(test)
    assert above.shape == (len(test), 3)
    assert np.all(np.diff(above, axis=1) <= 0)  # P(y > k + 1) <= P(y > k)
    # route 2: the same booster fitted alone on the binary question "level > k"
    alone = np.column_stack([
        GradientBoostingAdhesionClassifier(**SMALL).fit(train, (train["label"] > k).astype(int), groups=groups)
        .predict_proba(test)[:, 1] for k in range(3)])
    assert_allclose(above, np.minimum.accumulate(alone, axis=1), atol=0)
    p = ordinal.predict_proba(test)
    assert p.min() >= 0.0
    assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    assert_allclose(p[:, 0], 1.0 - above[:, 0], atol=1e-15)
    # the low-adhesion score is the "level > wet" booster itself
    assert_allclose(low_adhesion_score(p, ordinal.classes_), above[:, 1], atol=1e-12)
    y = test["label"].to_numpy()
    assert macro_f1(y, ordinal.predict(test)) > 0.95


def test_ordinal_non_increasing_fix_where_two_boosters_disagree():
    """Where a later threshold's booster says more than an earlier one, the earlier bounds it: no level
    gets a negative probability (the raw boosters can cross; here they must, by construction)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (400, 1))
    # levels 0 / 2 depend on x, level 1 is rare noise: the "> 0" and "> 1" boosters see nearly the same split
    y = np.where(x[:, 0] > 0, 2, 0)
    y[rng.random(400) < 0.05] = 1
    clf = GradientBoostingAdhesionClassifier(calibration="none", **ORDINAL).fit(x, y)
    raw = np.column_stack([m.predict_proba(x)[:, 1] for m in clf.estimator_])
    assert np.any(raw[:, 1] > raw[:, 0])  # the boosters do cross somewhere
    p = clf.predict_proba(x)
    assert p.min() >= 0.0 and np.allclose(p.sum(axis=1), 1.0)


def test_exceedance_needs_an_ordinal_model(feature_table):
    clf = GradientBoostingAdhesionClassifier(**SMALL).fit(feature_table, feature_table["label"])
    with pytest.raises(ValueError, match="ordinal=True"):
        clf.exceedance_proba(feature_table)
