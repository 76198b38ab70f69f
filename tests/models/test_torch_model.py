"""CNNClassifier on windows of two raw channels: class set by the current/reference amplitude ratio."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from models.torch_model import CNNClassifier

RATIOS = (1.0, 0.7, 0.5, 0.35)  # current / reference amplitude per level (made up, monotone)
SMALL = dict(n_channels=2, width=8, kernel_size=5, max_epochs=25, batch_size=32, lr=5e-3, n_threads=1)


def _windows(rng, n, length=64):
    """Channel-major rows [reference(0..L-1), current(0..L-1)]; current = ratio * reference + noise."""
    y = rng.integers(0, 4, n)
    t = np.arange(length) / 100.0
    freq = rng.uniform(1.0, 4.0, (n, 1))
    ref = np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi, (n, 1))) * rng.uniform(0.5, 2.0, (n, 1))
    cur = np.asarray(RATIOS)[y, None] * ref + 0.03 * rng.standard_normal((n, length))
    return np.hstack([ref, cur]), y


def test_learns_ratio_task_on_held_out_windows():
    rng = np.random.default_rng(5)
    X, y = _windows(rng, 600)
    Xt, yt = _windows(rng, 300)
    clf = CNNClassifier(random_state=0, **SMALL).fit(X, y)
    assert clf.window_len_ == 64
    assert np.mean(clf.predict(Xt) == yt) > 0.85
    p = clf.predict_proba(Xt)
    assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)


def test_seeded_training_is_bitwise_reproducible():
    rng = np.random.default_rng(6)
    X, y = _windows(rng, 200, length=32)
    kw = dict(SMALL, max_epochs=4)
    a = CNNClassifier(random_state=3, **kw).fit(X, y).predict_proba(X)
    b = CNNClassifier(random_state=3, **kw).fit(X, y).predict_proba(X)
    c = CNNClassifier(random_state=4, **kw).fit(X, y).predict_proba(X)
    assert_allclose(a, b, rtol=0, atol=0)
    assert not np.allclose(a, c)


def test_early_stopping_keeps_best_epoch_and_restores_torch_settings():
    import torch

    rng = np.random.default_rng(7)
    X, y = _windows(rng, 200, length=32)
    y_noise = rng.integers(0, 4, 200)  # unlearnable labels: validation loss stops improving
    threads, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    clf = CNNClassifier(random_state=0, **dict(SMALL, max_epochs=200, patience=3, lr=1e-2)).fit(X, y_noise)
    assert clf.n_epochs_ < 200
    assert clf.n_epochs_ == clf.best_epoch_ + 3
    val = [h["val_loss"] for h in clf.history_]
    assert len(val) == clf.n_epochs_
    assert_allclose(min(val), val[clf.best_epoch_ - 1], atol=0)
    assert (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()) == (threads, det)


def test_channel_standardisation_and_bad_shape():
    rng = np.random.default_rng(8)
    X, y = _windows(rng, 50, length=16)
    X[:, 16:] *= 1000.0  # second channel in other units
    clf = CNNClassifier(random_state=0, **dict(SMALL, max_epochs=1)).fit(X, y)
    X3 = X.reshape(50, 2, 16)
    assert_allclose(clf.channel_mean_, X3.mean(axis=(0, 2)), rtol=1e-12)
    assert_allclose(clf.channel_std_, X3.std(axis=(0, 2)), rtol=1e-12)
    with pytest.raises(ValueError, match="n_channels=3"):
        CNNClassifier(n_channels=3).fit(X, y)


def test_pickle_round_trip_keeps_predictions():
    import pickle

    rng = np.random.default_rng(9)
    X, y = _windows(rng, 60, length=16)
    clf = CNNClassifier(random_state=0, **dict(SMALL, max_epochs=2)).fit(X, y)
    again = pickle.loads(pickle.dumps(clf))
    assert_allclose(again.predict_proba(X), clf.predict_proba(X), rtol=0, atol=0)


def test_nan_samples_become_channel_mean():
    rng = np.random.default_rng(10)
    X, y = _windows(rng, 60, length=16)
    X[:10, :16] = np.nan  # no reference for ten windows
    clf = CNNClassifier(random_state=0, **dict(SMALL, max_epochs=2)).fit(X, y)
    assert_allclose(clf.channel_mean_[0], np.nanmean(X[:, :16]), rtol=1e-12)
    assert_allclose(clf.channel_std_[0], np.nanstd(X[:, :16]), rtol=1e-12)
    filled = X.copy()
    filled[:10, :16] = clf.channel_mean_[0]
    assert_allclose(clf.predict_proba(X), clf.predict_proba(filled), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="infinity"):
        clf.predict(np.where(np.isnan(X), np.inf, X))


def test_grouped_validation_split_holds_whole_groups():
    rng = np.random.default_rng(11)
    _, y = _windows(rng, 120, length=8)
    groups = np.repeat(np.arange(12), 10)  # twelve "runs" of ten windows
    clf = CNNClassifier(validation_fraction=0.25)
    train_idx, val_idx = clf._split(y, seed=0, groups=groups)
    assert set(groups[train_idx]).isdisjoint(groups[val_idx])
    assert len(train_idx) + len(val_idx) == 120 and len(val_idx) == 30
