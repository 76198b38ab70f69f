"""The paper's threshold baseline: adhesion level from the S&G magnitude alone.

Ward et al. (RSSB T959, sec. IV-A, Fig. 7) compare 5 s windows of a bogie
lateral accelerometer with a dry "training" run by the Sprague & Geers
magnitude and set "simple thresholds ... around these levels".
:class:`ThresholdClassifier` fits those thresholds from labelled
constant-adhesion windows and follows the scikit-learn estimator contract.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from models._base import is_dataframe, select_columns

DEFAULT_FEATURE = "sg_magnitude__bogie1_lateral_acc_m_s2"


class ThresholdClassifier(ClassifierMixin, BaseEstimator):
    """Thresholds on one feature (by default the S&G magnitude of bogie 1 lateral acceleration).

    Parameters
    ----------
    feature : str or int, default "sg_magnitude__bogie1_lateral_acc_m_s2"
        Column used. A name selects that column from a DataFrame (other columns
        are ignored); an integer selects a column by position (any input). With
        a name and a NumPy array, the array must have exactly one column. [-]
    proba : {"soft", "hard"}, default "soft"
        ``"hard"``: one-hot probabilities of the thresholded class.
        ``"soft"``: softmax of minus the distance from the feature value to each
        class's interval, in units of ``softness * scale_`` (see Notes). [-]
    softness : float, default 1.0
        Multiplier of the learned within-class spread ``scale_`` in the soft
        probabilities. [-]
    random_state : None or int, default None
        Unused (the fit is deterministic); present so all models share the contract. [-]

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Class labels, sorted (for adhesion levels: 0 dry ... 3 very low).
    medians_ : ndarray of shape (n_classes,)
        Median feature value of each class in ``classes_`` order (NaN ignored). [feature unit]
    order_ : ndarray of shape (n_classes,)
        Indices into ``classes_`` sorted by ascending median.
    thresholds_ : ndarray of shape (n_classes - 1,)
        Midpoints between adjacent sorted medians, ascending. [feature unit]
    scale_ : float
        Mean over classes of the robust within-class spread (1.4826 MAD). [feature unit]
    class_prior_ : ndarray of shape (n_classes,)
        Fraction of training windows per class (all rows, NaN feature or not). [-]
    nan_class_ : label
        Class predicted for a NaN feature: the one with the highest prior.
    feature_index_ : int
        Column of the validated input that holds the feature.

    Notes
    -----
    Fit, for classes :math:`c` with medians :math:`m_c` sorted ascending as
    :math:`m_{(1)} \\le \\dots \\le m_{(K)}`:

    .. math:: t_j = (m_{(j)} + m_{(j+1)}) / 2, \\quad j = 1 \\dots K-1

    and a window with feature :math:`x` gets class :math:`(j)` for
    :math:`t_{j-1} \\le x < t_j` (with :math:`t_0 = -\\infty, t_K = +\\infty`).
    Sorting by median, not by level number, handles a non-monotonic ordering
    (our simulator's bogie acceleration does not order wet, low and very low:
    docs/design.md sec. 4 "What to expect"); a class whose median lies between two
    others simply owns the middle interval. The paper's Fig. 7 shows the
    almost-linear case, where this is its rule.

    Soft probabilities: with :math:`d_c(x)` the distance from :math:`x` to the
    interval of class :math:`c` (zero inside it) and :math:`s` = ``softness *
    scale_``, :math:`P(c \\mid x) \\propto \\exp(-d_c(x)/s)`. The class whose
    interval holds :math:`x` has the largest probability, so ``predict`` (the
    argmax) is the threshold rule in both modes, and P(low) + P(very low) is a
    graded score for detection at a fixed false-alarm rate.

    A NaN feature (no reference run: ``has_reference`` False in the feature
    table, which featurize records) gets the training priors as soft
    probabilities (one-hot of ``nan_class_`` in hard mode), hence ``nan_class_``.

    References
    ----------
    Ward, C. P., Goodall, R. M., Dixon, R. et al., "Adhesion estimation at the
    wheel-rail interface using advanced model-based filtering", RSSB project
    T959 (the seed paper), sec. IV-A and Fig. 7.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.array([[0.0], [0.1], [-0.3], [-0.35], [-0.6], [-0.5]])
    >>> clf = ThresholdClassifier(feature=0).fit(X, [0, 0, 1, 1, 2, 2])
    >>> clf.thresholds_.round(4).tolist()
    [-0.4375, -0.1375]
    >>> clf.predict([[0.05], [-0.7]]).tolist()
    [0, 2]
    """

    #: what the model consumes (pipeline.model_io builds it): feature-table columns (a DataFrame)
    input_kind = "features"

    def __init__(self, feature=DEFAULT_FEATURE, proba="soft", softness=1.0, random_state=None):
        self.feature = feature
        self.proba = proba
        self.softness = softness
        self.random_state = random_state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        # One feature cannot reach the 0.83 accuracy of the generic blob check.
        tags.classifier_tags.poor_score = True
        return tags

    # -- input ---------------------------------------------------------------
    def _validated(self, X, reset: bool, y=None):
        X_in = X
        if is_dataframe(X) and isinstance(self.feature, str):
            X_in = select_columns(X, [self.feature], type(self).__name__)
        kwargs = dict(ensure_all_finite="allow-nan", dtype=np.float64, reset=reset)
        if y is None:
            return validate_data(self, X_in, **kwargs), None
        return validate_data(self, X_in, y, **kwargs)

    def _feature_column(self, X: np.ndarray) -> np.ndarray:
        return X[:, self.feature_index_]

    def fit(self, X, y, groups=None):
        """Fit thresholds from labelled windows; ``groups`` is accepted for a uniform API and unused. Returns self."""
        if self.proba not in ("soft", "hard"):
            raise ValueError(f"ThresholdClassifier.proba must be 'soft' or 'hard', got {self.proba!r}")
        if not float(self.softness) > 0:
            raise ValueError(f"ThresholdClassifier.softness must be positive, got {self.softness!r}")
        X, y = self._validated(X, reset=True, y=y)
        check_classification_targets(y)
        if isinstance(self.feature, str):
            if X.shape[1] != 1:
                raise ValueError(
                    f"ThresholdClassifier: feature={self.feature!r} is a column name, so X must be a "
                    f"DataFrame with that column or an array with one column; got {X.shape[1]} columns")
            self.feature_index_ = 0
        else:
            index = int(self.feature)
            if not -X.shape[1] <= index < X.shape[1]:
                raise ValueError(f"ThresholdClassifier: feature index {index} out of range for "
                                 f"{X.shape[1]} column(s)")
            self.feature_index_ = index % X.shape[1]
        x = self._feature_column(X)
        self.classes_, y_index, counts = np.unique(y, return_inverse=True, return_counts=True)
        self.class_prior_ = counts / counts.sum()
        self.nan_class_ = self.classes_[int(np.argmax(self.class_prior_))]
        medians = np.empty(len(self.classes_))
        spreads = np.empty(len(self.classes_))
        for k, label in enumerate(self.classes_):
            values = x[(y_index == k) & np.isfinite(x)]
            if values.size == 0:
                raise ValueError(f"ThresholdClassifier: class {label!r} has no finite value of "
                                 f"feature {self.feature!r} to fit a threshold from")
            medians[k] = np.median(values)
            spreads[k] = 1.4826 * np.median(np.abs(values - medians[k]))
        self.medians_ = medians
        self.order_ = np.argsort(medians, kind="stable")
        sorted_medians = medians[self.order_]
        self.thresholds_ = 0.5 * (sorted_medians[:-1] + sorted_medians[1:])
        scale = float(np.mean(spreads))
        if not scale > 0:  # constant classes: fall back to the spacing of the medians
            gaps = np.diff(sorted_medians)
            scale = float(np.mean(gaps[gaps > 0])) if np.any(gaps > 0) else 1.0
        self.scale_ = scale
        return self

    # -- prediction ----------------------------------------------------------
    def predict_proba(self, X) -> np.ndarray:
        """Class probabilities, columns in ``classes_`` order; rows sum to 1 [-]."""
        check_is_fitted(self)
        X, _ = self._validated(X, reset=False)
        x = self._feature_column(X)
        n, n_classes = x.shape[0], len(self.classes_)
        proba = np.zeros((n, n_classes))
        finite = np.isfinite(x)
        xf = x[finite]
        if self.proba == "hard":
            position = np.searchsorted(self.thresholds_, xf, side="right")
            rows = np.flatnonzero(finite)
            proba[rows, self.order_[position]] = 1.0
            proba[~finite, int(np.argmax(self.class_prior_))] = 1.0
            return proba
        lower = np.concatenate([[-np.inf], self.thresholds_])
        upper = np.concatenate([self.thresholds_, [np.inf]])
        # distance to each sorted interval, shape (n_finite, n_classes)
        dist = np.maximum(np.maximum(lower[None, :] - xf[:, None], xf[:, None] - upper[None, :]), 0.0)
        logits = -dist / (float(self.softness) * self.scale_)
        logits -= logits.max(axis=1, keepdims=True)
        p_sorted = np.exp(logits)
        p_sorted /= p_sorted.sum(axis=1, keepdims=True)
        p = np.empty_like(p_sorted)
        p[:, self.order_] = p_sorted
        proba[finite] = p
        proba[~finite] = self.class_prior_
        return proba

    def predict(self, X) -> np.ndarray:
        """Class of each window: the argmax of :meth:`predict_proba` (the threshold rule)."""
        check_is_fitted(self)
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]
