"""make_model: the family is named, never inferred; unknown names and parameters are rejected."""

import pytest

from models.factory import make_model
from models.classifier import GradientBoostingAdhesionClassifier
from models.factory import FAMILIES, family_of  # not `from models import`: see test_package_init
from models.threshold import ThresholdClassifier
from models.torch_model import CNNClassifier


@pytest.mark.parametrize("name, cls", [("threshold", ThresholdClassifier),
                                       ("gradient_boosting", GradientBoostingAdhesionClassifier),
                                       ("cnn", CNNClassifier)])
def test_make_model_builds_each_family(name, cls):
    model = make_model(name, random_state=7)
    assert type(model) is cls
    assert model.random_state == 7
    assert family_of(model) == name


def test_params_pass_through_and_unknown_rejected():
    assert make_model("cnn", random_state=0, n_channels=6, max_epochs=3).get_params()["n_channels"] == 6
    with pytest.raises(ValueError, match="unknown parameter.*n_chanels"):
        make_model("cnn", random_state=0, n_chanels=6)
    with pytest.raises(ValueError, match="unknown model family 'xgboost'"):
        make_model("xgboost")
    assert set(FAMILIES) == {"threshold", "gradient_boosting", "cnn"}


def test_package_init_reexports():
    # Under pytest, tests/ is on sys.path, so `import models` can resolve to a namespace package
    # mixing tests/models and models/ (never running models/__init__.py); load the real file.
    import importlib.util
    from pathlib import Path

    init = Path(__file__).resolve().parents[2] / "models" / "__init__.py"
    spec = importlib.util.spec_from_file_location("models_init_check", init)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.make_model is make_model
    assert module.LEVEL_NAMES == ("dry", "wet", "low", "very_low")
