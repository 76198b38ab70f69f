"""scikit-learn's own estimator checks on all three model families (small CNN settings)."""

import pytest
from threadpoolctl import threadpool_limits
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from models.classifier import GradientBoostingAdhesionClassifier
from models.threshold import ThresholdClassifier
from models.torch_model import CNNClassifier

ESTIMATORS = [
    ThresholdClassifier(feature=0, random_state=0),
    ThresholdClassifier(feature=0, proba="hard", random_state=0),
    GradientBoostingAdhesionClassifier(max_iter=5, max_leaf_nodes=7, cv=2, random_state=0),
    CNNClassifier(n_channels=1, width=4, kernel_size=3, max_epochs=10, batch_size=32, lr=0.05,
                  validation_fraction=0.0, n_threads=1, random_state=0),
]


@parametrize_with_checks(ESTIMATORS)
def test_sklearn_contract(estimator, check):
    # one OpenMP thread: the checks fit hundreds of tiny models, where thread start-up dominates
    with threadpool_limits(1):
        check(estimator)


@pytest.mark.parametrize("estimator", ESTIMATORS, ids=lambda e: type(e).__name__)
def test_clone_keeps_params(estimator):
    copy = clone(estimator)
    assert copy.get_params() == estimator.get_params()
    assert copy is not estimator
