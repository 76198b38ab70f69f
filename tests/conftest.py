"""Shared test set-up: offline MLflow/DVC, seeded generators, shared fixtures."""

import os

# Must be set before mlflow is first imported (mlflow reads it at import time).
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")

import numpy as np
import pytest


@pytest.fixture
def rng():
    """A seeded generator: every random test is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def vehicle():
    from pipeline.config import load_vehicle

    return load_vehicle()


@pytest.fixture(scope="session")
def levels():
    from pipeline.config import load_adhesion_levels

    return load_adhesion_levels()
