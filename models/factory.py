"""Build a classifier from the family named in config (``threshold``, ``gradient_boosting``, ``cnn``).

The family is always named explicitly, never inferred from which keys exist.
"""

from __future__ import annotations

import importlib
from typing import Any

#: family name -> "module:ClassName" (imported on demand so torch loads only for "cnn")
FAMILIES: dict[str, str] = {
    "threshold": "models.threshold:ThresholdClassifier",
    "gradient_boosting": "models.classifier:GradientBoostingAdhesionClassifier",
    "cnn": "models.torch_model:CNNClassifier",
}


def model_class(name: str) -> type:
    """The estimator class of family ``name``; ValueError listing the families otherwise."""
    try:
        target = FAMILIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown model family {name!r}: expected one of {', '.join(FAMILIES)}") from None
    module_name, class_name = target.split(":")
    return getattr(importlib.import_module(module_name), class_name)


def family_of(model) -> str:
    """Family name of an estimator instance (inverse of :func:`model_class`)."""
    for name, target in FAMILIES.items():
        module_name, class_name = target.split(":")
        cls = type(model)
        if cls.__module__ == module_name and cls.__name__ == class_name:
            return name
    raise ValueError(f"{type(model).__name__} is not one of the model families {', '.join(FAMILIES)}")


def make_model(name: str, random_state: int | None = None, **params: Any):
    """Estimator of family ``name`` with ``random_state`` and hyper-parameters ``params``.

    Unknown parameter names raise ValueError naming them and the valid ones.

    Examples
    --------
    >>> make_model("threshold", random_state=0, proba="hard").get_params()["proba"]
    'hard'
    """
    cls = model_class(name)
    valid = set(cls().get_params())
    unknown = sorted(set(params) - valid)
    if unknown:
        raise ValueError(f"model {name!r}: unknown parameter(s) {', '.join(unknown)}; "
                         f"valid: {', '.join(sorted(valid - {'random_state'}))}")
    return cls(random_state=random_state, **params)
