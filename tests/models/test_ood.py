"""The OOD detector (models/ood.py): Mahalanobis distance with Ledoit-Wolf shrinkage, threshold from validation."""

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.distance import mahalanobis

from models.ood import MahalanobisOOD, raw_summary


def _gaussian(rng, n, p=6):
    A = rng.standard_normal((p, p))
    return rng.standard_normal((n, p)) @ A.T + np.arange(p)  # correlated, offset, signed columns


def test_threshold_is_the_chi_quantile_and_in_distribution_rate_is_one_percent():
    p = 6
    # one correlated, offset distribution, well conditioned: Ledoit-Wolf's shrinkage lifts the smallest
    # eigenvalues, which lowers distances along them (cond(A) ~ 100 gave a threshold 4 % low)
    A = np.eye(p) + 0.3 * np.random.default_rng(1).standard_normal((p, p))
    rng = np.random.default_rng(0)
    X_fit, X_val, X_new = (rng.standard_normal((20000, p)) @ A.T - 100.0 - np.arange(p) for _ in range(3))
    det = MahalanobisOOD.fit(X_fit, X_val, quantile=0.99)
    assert not det.log_mask.any()  # negative columns stay linear: the distance is the plain Gaussian one
    # for Gaussian data d^2 ~ chi^2(p): the 99th percentile of d is sqrt(chi2.ppf(0.99, p)) = 4.10 for p = 6
    assert det.threshold == pytest.approx(np.sqrt(stats.chi2.ppf(0.99, p)), rel=0.03)
    assert 0.005 < det.flag(X_new)[1].mean() < 0.015
    # far out along any direction is flagged
    assert det.flag(X_new + 10 * A[:, 0])[1].mean() > 0.99


def test_distance_equals_scipy_mahalanobis_in_the_standardized_space():
    rng = np.random.default_rng(2)
    X = _gaussian(rng, 500) - 100.0  # negative: no column is log-transformed
    det = MahalanobisOOD.fit(X[:400], X[400:])
    z = (X[400:] - det.mean) / det.scale  # no column is positive everywhere: no log transform
    assert not det.log_mask.any()
    d = [mahalanobis(zi, np.zeros(len(zi)), det.precision) for zi in z]
    np.testing.assert_allclose(det.score(X[400:]), d, rtol=1e-10)


def test_log_columns_nan_and_round_trip():
    rng = np.random.default_rng(3)
    X = np.exp(rng.standard_normal((300, 3)))  # positive: log-transformed
    det = MahalanobisOOD.fit(X[:200], X[200:])
    assert det.log_mask.all()
    x = X[200:201].copy()
    at_mean = x.copy()
    at_mean[0, 1] = np.exp(det.mean[1])
    x[0, 1] = np.nan  # a missing input sits at the training mean
    assert det.score(x)[0] == pytest.approx(det.score(at_mean)[0], rel=1e-12)
    low = np.array([[1.0, 0.0, 1.0]])  # a value <= 0 in a log column counts as half the smallest training value
    assert det.score(low)[0] == pytest.approx(det.score(np.array([[1.0, X[:200, 1].min() / 2, 1.0]]))[0])
    back = MahalanobisOOD.from_arrays(det.to_arrays())
    np.testing.assert_array_equal(back.score(X), det.score(X))
    assert back.threshold == det.threshold and back.quantile == 0.99


def test_raw_summary_mode():
    rng = np.random.default_rng(4)
    raw = rng.standard_normal((200, 2, 50))
    s = raw_summary(raw)
    assert s.shape == (200, 4)
    np.testing.assert_allclose(s[:, 0], np.log10(np.sqrt((raw[:, 0] ** 2).mean(axis=1)) + 1e-9))
    np.testing.assert_array_equal(raw_summary(raw.reshape(200, -1), 2), s)
    det = MahalanobisOOD.fit(raw[:150].reshape(150, -1), raw[150:].reshape(50, -1), n_raw_channels=2)
    assert det.flag(3.0 * raw.reshape(200, -1))[1].mean() > 0.9  # three times the gain: out of distribution
