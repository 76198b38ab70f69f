"""Fixtures of tests/models: synthetic feature tables (see models_synthetic.py)."""

import numpy as np
import pytest
from models_synthetic import make_feature_table


@pytest.fixture
def feature_table(rng):
    return make_feature_table(rng)


@pytest.fixture
def split_tables():
    """(train, test) tables from independent generators: windows of different runs."""
    return (make_feature_table(np.random.default_rng(1)), make_feature_table(np.random.default_rng(2)))
