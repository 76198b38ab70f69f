"""Gradient boosting over the window feature table, with calibrated class probabilities.

Why this model: the features (S&G magnitude/phase per band, KBF force and
moment RMS, effective creep coefficients) are tens of heterogeneous numeric
columns, some NaN by design (no reference run: ``has_reference`` False).
scikit-learn's :class:`~sklearn.ensemble.HistGradientBoostingClassifier`
handles NaN natively (it learns which side of each split missing values go),
needs no scaling, and trains on 10^5 windows in seconds. Boosted trees are
over-confident, so it is wrapped in
:class:`~sklearn.calibration.CalibratedClassifierCV` (isotonic by default,
sigmoid or none selectable): the low-adhesion score P(low) + P(very low) is
thresholded at a 2 % false-alarm rate, which needs probabilities that mean
something. Pass ``groups`` (e.g. ``run_id``) to :meth:`fit` so calibration
folds never put windows of one run on both sides.

With ``ordinal=True`` the four levels are treated as ordered (dry > wet > low >
very low adhesion; Frank, E., Hall, M. (2001), A simple approach to ordinal
classification, ECML, LNCS 2167, pp. 145-156): one calibrated binary booster per
threshold estimates P(level > k), those are made non-increasing in k, and the level
probabilities are their differences. Each booster learns one direction, "less
adhesion than this", shared by all levels on its side, where the multi-class booster
learns each level against the others: on nested family folds of the training split
the ordinal model transferred better (docs/models.md "Ordinal gradient boosting").
P(low) + P(very low) is then one booster's output, P(level > wet).
"""

from __future__ import annotations

import contextlib

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.calibration import CalibratedClassifierCV
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.model_selection import GroupKFold, StratifiedKFold
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data
from threadpoolctl import threadpool_limits

from models._base import default_feature_columns, is_dataframe, select_columns


class GradientBoostingAdhesionClassifier(ClassifierMixin, BaseEstimator):
    """Calibrated histogram gradient boosting over feature-table columns.

    Parameters
    ----------
    feature_columns : sequence of str or None, default None
        Columns to use from a DataFrame, in this order. None: the contract's
        feature columns (``sg_*``, ``kbf_*``, ``creep_coeff_eff__*``, ``rms__*``,
        ``band_power__*``), or, in a frame without any of those, every numeric
        column except bookkeeping ones (``label``, ``window_*``, ...). NumPy
        input is used as is. [-]
    learning_rate, max_iter, max_leaf_nodes, min_samples_leaf, l2_regularization, max_features
        Passed to :class:`~sklearn.ensemble.HistGradientBoostingClassifier`. [-]
    calibration : {"isotonic", "sigmoid", "none"}, default "isotonic"
        Probability calibration of :class:`~sklearn.calibration.CalibratedClassifierCV`;
        "none" fits the booster alone. [-]
    cv : int, default 3
        Calibration folds (stratified, or grouped when ``groups`` is given): ``cv``
        boosters, each fitted on the other folds and calibrated on its own, averaged.
        1: a single hold-out split, the first fold of the split that 3 uses (one
        booster fitted on about two thirds of the data, calibrated on the remaining
        third; half and half where only two groups or too few samples of a class
        allow two folds), at a third of the boosting cost of 3. [-]
    ordinal : bool, default False
        Frank and Hall's ordinal decomposition over the sorted labels (above): one
        calibrated binary booster per threshold between consecutive classes. [-]
    n_threads : int or None, default None
        OpenMP threads of the booster during fit/predict (None: all cores). Set 1
        when several processes share a small machine: OpenMP spin-waiting on
        contended cores can be ten times slower than one thread. [-]
    random_state : None or int, default None
        Seed of the booster and of the fold shuffling. [-]

    Attributes
    ----------
    classes_ : ndarray
        Sorted class labels.
    estimator_ : CalibratedClassifierCV or HistGradientBoostingClassifier, or a list of them
        The fitted model; with ``ordinal`` one binary model per threshold, the k-th
        predicting P(label > classes_[k]).
    n_iter_ : int
        Boosting iterations (the largest over calibration folds).
    feature_columns_ : list of str or None
        Columns selected from a DataFrame at fit (None for array input).
    n_features_in_, feature_names_in_
        As in scikit-learn (the selected columns).
    """

    #: what the model consumes (pipeline.model_io builds it): feature-table columns (a DataFrame)
    input_kind = "features"

    def __init__(self, feature_columns=None, learning_rate=0.1, max_iter=200, max_leaf_nodes=31,
                 min_samples_leaf=20, l2_regularization=0.0, max_features=1.0, calibration="isotonic", cv=3,
                 ordinal=False, n_threads=None, random_state=None):
        self.feature_columns = feature_columns
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.max_leaf_nodes = max_leaf_nodes
        self.min_samples_leaf = min_samples_leaf
        self.l2_regularization = l2_regularization
        self.max_features = max_features
        self.calibration = calibration
        self.cv = cv
        self.ordinal = ordinal
        self.n_threads = n_threads
        self.random_state = random_state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        return tags

    def _select(self, X, fitting: bool):
        if not is_dataframe(X):
            if fitting:
                self.feature_columns_ = None
            return X
        if fitting:
            if self.feature_columns is not None:
                columns = list(self.feature_columns)
            else:
                columns = default_feature_columns(X.columns, X.dtypes)
            if not columns:
                raise ValueError("GradientBoostingAdhesionClassifier: no numeric feature columns in the table")
            self.feature_columns_ = columns
        if self.feature_columns_ is None:
            return X  # fitted on an array: validate_data reports the mismatch
        return select_columns(X, self.feature_columns_, type(self).__name__)

    def _booster(self) -> HistGradientBoostingClassifier:
        return HistGradientBoostingClassifier(
            learning_rate=self.learning_rate, max_iter=self.max_iter, max_leaf_nodes=self.max_leaf_nodes,
            min_samples_leaf=self.min_samples_leaf, l2_regularization=self.l2_regularization,
            max_features=self.max_features, early_stopping=False, random_state=self.random_state)

    def fit(self, X, y, groups=None):
        """Fit booster and calibration; ``groups`` (n_samples,) keeps each group in one fold. Returns self."""
        if self.calibration not in ("isotonic", "sigmoid", "none"):
            raise ValueError("GradientBoostingAdhesionClassifier.calibration must be 'isotonic', 'sigmoid' "
                             f"or 'none', got {self.calibration!r}")
        X = self._select(X, fitting=True)
        X, y = validate_data(self, X, y, ensure_all_finite="allow-nan", dtype=np.float64, reset=True)
        with self._threads():
            return self._fit(X, y, groups)

    def _threads(self):
        if self.n_threads is None:
            return contextlib.nullcontext()
        return threadpool_limits(int(self.n_threads), user_api="openmp")

    def _fit(self, X, y, groups):
        check_classification_targets(y)
        self.classes_ = np.unique(y)
        if len(self.classes_) < 2:
            raise ValueError("GradientBoostingAdhesionClassifier needs at least 2 classes in y, got 1 class "
                             f"({self.classes_[0]!r})")
        if self.ordinal:  # one binary model per threshold: P(y > classes_[k])
            fits = [self._fit_one(X, (y > c).astype(np.int64), groups) for c in self.classes_[:-1]]
            self.estimator_ = [model for model, _ in fits]
            self.n_iter_ = max(n for _, n in fits)
        else:
            self.estimator_, self.n_iter_ = self._fit_one(X, y, groups)
        return self

    def _fit_one(self, X, y, groups):
        """The booster, calibrated as configured, on ``y``; and its boosting iterations (largest over folds)."""
        counts = np.unique(y, return_counts=True)[1]
        if self.calibration == "none":
            model = self._booster().fit(X, y)
            n_iter = int(model.n_iter_)
        else:
            n_splits = int(self.cv)
            if n_splits < 1:
                raise ValueError(f"GradientBoostingAdhesionClassifier.cv must be >= 1, got {self.cv!r}")
            hold_out = n_splits == 1  # one split: the first fold of three is the calibration set
            if hold_out:
                n_splits = 3
            if groups is not None:  # grouped folds need at least two groups
                groups = np.asarray(groups)
                if groups.shape[0] != X.shape[0]:
                    raise ValueError(f"groups has {groups.shape[0]} entries for {X.shape[0]} rows")
                n_splits = min(n_splits, len(np.unique(groups)))
            if groups is not None and n_splits >= 2:
                splits = list(GroupKFold(n_splits=n_splits).split(X, y, groups))
            else:  # no groups, or a single group: stratified folds over windows
                n_splits = max(2, min(n_splits, int(counts.min())))
                splits = list(StratifiedKFold(n_splits=n_splits, shuffle=True,
                                              random_state=self.random_state).split(X, y))
            if hold_out:
                splits = splits[:1]
            model = CalibratedClassifierCV(self._booster(), method=self.calibration, cv=splits)
            model.fit(X, y)
            n_iter = max(int(c.estimator.n_iter_) for c in model.calibrated_classifiers_)
        return model, n_iter

    def _validated(self, X) -> np.ndarray:
        """``X`` checked against the fitted model: its columns selected, as a float array (NaN allowed)."""
        check_is_fitted(self)
        return validate_data(self, self._select(X, fitting=False), ensure_all_finite="allow-nan", dtype=np.float64,
                             reset=False)

    def predict_proba(self, X) -> np.ndarray:
        """Calibrated class probabilities, columns in ``classes_`` order [-]."""
        X = self._validated(X)
        if self.ordinal:
            return self._ordinal_proba(X)
        proba = np.zeros((X.shape[0], len(self.classes_)))
        with self._threads():
            inner = self.estimator_.predict_proba(X)
        columns = np.searchsorted(self.classes_, self.estimator_.classes_)
        proba[:, columns] = inner
        total = proba.sum(axis=1, keepdims=True)
        return proba / np.where(total > 0, total, 1.0)

    def exceedance_proba(self, X) -> np.ndarray:
        """Ordinal models: P(label > classes_[k]) for k = 0 .. n_classes - 2, non-increasing in k [-]."""
        check_is_fitted(self)
        if not self.ordinal:
            raise ValueError("exceedance_proba needs a model fitted with ordinal=True")
        return self._exceedance(self._validated(X))

    def _exceedance(self, X) -> np.ndarray:
        with self._threads():
            above = np.column_stack([m.predict_proba(X)[:, list(m.classes_).index(1)] for m in self.estimator_])
        # each threshold's booster is fitted alone: where a later one says more than an earlier one, take the
        # earlier (P(y > k + 1) <= P(y > k) always), so that no level gets a negative probability
        return np.minimum.accumulate(above, axis=1)

    def _ordinal_proba(self, X) -> np.ndarray:
        above = self._exceedance(X)
        ones = np.ones((above.shape[0], 1))
        return np.hstack([ones, above]) - np.hstack([above, np.zeros_like(ones)])

    def predict(self, X) -> np.ndarray:
        """Most probable class of each window."""
        check_is_fitted(self)
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]
