"""Safe persistence of trained classifiers: a folder with a JSON manifest, never a pickle.

Layout of a model folder::

    DIR/manifest.json   family, class, feature columns, classes, params, file hashes
    DIR/model.skops     threshold / gradient_boosting: skops, loaded with an explicit trusted-types list
    DIR/weights.pt      cnn: tensors only (torch.save of a dict of tensors; torch.load(weights_only=True))
    DIR/cnn.json        cnn: hyper-parameters and learned non-tensor attributes

Loading never unpickles arbitrary objects: skops refuses any type outside
:data:`SKOPS_TRUSTED_TYPES` (and its own default safe set), and torch's
``weights_only=True`` loader admits tensors and plain containers only. Every
file's SHA-256 is in the manifest and checked on load.
"""

from __future__ import annotations

import json
import pickle
import zipfile  # only for its UnpicklingError: nothing here unpickles
from pathlib import Path
from typing import Sequence

import numpy as np

from pipeline.storage import atomic_path, code_version, file_sha256, write_json_atomic

FORMAT_VERSION = 1
MANIFEST = "manifest.json"

#: types beyond skops' default safe set that our sklearn-based models contain (checked in tests)
SKOPS_TRUSTED_TYPES: tuple[str, ...] = (
    "models.threshold.ThresholdClassifier",
    "models.classifier.GradientBoostingAdhesionClassifier",
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
)

_CNN_ARRAYS = ("classes_", "channel_mean_", "channel_std_")
_CNN_SCALARS = ("n_features_in_", "window_len_", "n_epochs_", "best_epoch_")


def feature_columns_of(model) -> list[str] | None:
    """Feature column names the model was fitted on (None when fitted on an unnamed array)."""
    names = getattr(model, "feature_names_in_", None)
    return None if names is None else [str(n) for n in names]


def save_model(model, directory: str | Path) -> Path:
    """Write a fitted model of a known family to ``directory`` (created); returns the manifest path."""
    from models.factory import family_of

    family = family_of(model)
    if not hasattr(model, "classes_"):
        raise ValueError(f"save_model: the {family} model is not fitted")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if family == "cnn":
        files = _save_cnn(model, directory)
    else:
        import skops.io as sio

        with atomic_path(directory / "model.skops") as tmp:
            sio.dump(model, tmp)
        files = ["model.skops"]
    manifest = {
        "format_version": FORMAT_VERSION,
        "family": family,
        "class": f"{type(model).__module__}.{type(model).__name__}",
        "feature_columns": feature_columns_of(model),
        "n_features_in": int(model.n_features_in_),
        "classes": [_plain(c) for c in model.classes_],
        "params": {k: _plain(v) for k, v in model.get_params().items()},
        "files": {name: file_sha256(directory / name) for name in files},
        "code_version": code_version(),
    }
    return write_json_atomic(manifest, directory / MANIFEST)


def read_manifest(directory: str | Path) -> dict:
    """The manifest of a model folder; ValueError naming the file when missing or malformed."""
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no model manifest (not a model folder written by save_model)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    for key in ("format_version", "family", "feature_columns", "classes", "files"):
        if key not in manifest:
            raise ValueError(f"{path}: manifest lacks key {key!r}")
    if manifest["format_version"] != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {manifest['format_version']!r}, this code reads {FORMAT_VERSION}")
    _check_manifest_files(path, manifest)
    return manifest


#: files each family's loader reads; the manifest must hash every one of them
FAMILY_FILES = {"threshold": ("model.skops",), "gradient_boosting": ("model.skops",), "cnn": ("weights.pt", "cnn.json")}


def _check_manifest_files(path: Path, manifest: dict) -> None:
    """The manifest's ``files`` must be plain names inside the folder, with hashes, covering what loading reads."""
    files = manifest["files"]
    if not isinstance(files, dict) or not files:
        raise ValueError(f"{path}: manifest 'files' is empty: nothing would be hash-checked")
    for name, digest in files.items():
        p = Path(name)
        if p.is_absolute() or len(p.parts) != 1 or p.name in ("", ".", ".."):
            raise ValueError(f"{path}: manifest lists {name!r}, which is not a file inside the model folder")
        if not (isinstance(digest, str) and len(digest) == 64):
            raise ValueError(f"{path}: manifest hash of {name!r} is not a SHA-256 hex digest")
    unchecked = [f for f in FAMILY_FILES.get(manifest["family"], ()) if f not in files]
    if unchecked:
        raise ValueError(f"{path}: manifest does not hash {', '.join(unchecked)}, which loading reads")


def load_model(directory: str | Path, feature_columns: Sequence[str] | None = None):
    """Load a model folder written by :func:`save_model`.

    ``feature_columns``, when given, are the columns the caller will predict
    on (e.g. the feature table's); a model needing a column they lack raises
    ValueError naming the columns. Hash mismatches and untrusted types raise too.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    for name, digest in manifest["files"].items():
        path = directory / name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: listed in {directory / MANIFEST} but missing")
        if file_sha256(path) != digest:
            raise ValueError(f"{path}: SHA-256 differs from the manifest (file changed after saving)")
    family = manifest["family"]
    if family == "cnn":
        model = _load_cnn(directory)
    elif family in ("threshold", "gradient_boosting"):
        model = _load_skops(directory / "model.skops")
    else:
        raise ValueError(f"{directory / MANIFEST}: unknown model family {family!r}")
    from models.factory import family_of

    if family_of(model) != family:
        raise ValueError(f"{directory}: manifest says {family!r} but the file holds {type(model).__name__}")
    if feature_columns is not None:
        check_feature_schema(manifest, feature_columns, source=str(directory))
    return model


def check_feature_schema(manifest_or_model, columns: Sequence[str], source: str = "model") -> None:
    """Raise ValueError naming missing feature columns (the model's columns must all be in ``columns``)."""
    if isinstance(manifest_or_model, dict):
        needed = manifest_or_model.get("feature_columns")
    else:
        needed = feature_columns_of(manifest_or_model)
    if needed is None:
        return
    have = set(map(str, columns))
    missing = [c for c in needed if c not in have]
    if missing:
        shown = ", ".join(missing[:8]) + (f" (+{len(missing) - 8} more)" if len(missing) > 8 else "")
        raise ValueError(f"{source}: feature schema mismatch: the model needs column(s) {shown} "
                         f"that the feature table lacks ({len(needed)} needed, {len(missing)} missing)")


def _load_skops(path: Path):
    import skops.io as sio

    try:
        untrusted = sorted(set(sio.get_untrusted_types(file=path)) - set(SKOPS_TRUSTED_TYPES))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:  # a skops file is a zip archive
        raise ValueError(f"{path}: not a skops file (a pickle?); refusing to load it ({type(exc).__name__})") from None
    if untrusted:
        raise ValueError(f"{path}: refusing to load untrusted type(s) {', '.join(untrusted)}")
    return sio.load(path, trusted=list(SKOPS_TRUSTED_TYPES))


def _save_cnn(model, directory: Path) -> list[str]:
    import torch

    tensors = {k: v.detach().cpu().clone() for k, v in model.module_.state_dict().items()}
    with atomic_path(directory / "weights.pt") as tmp:
        torch.save(tensors, tmp)
    meta = {
        "params": {k: _plain(v) for k, v in model.get_params().items()},
        "arrays": {k: np.asarray(getattr(model, k)).tolist() for k in _CNN_ARRAYS},
        "classes_dtype": str(np.asarray(model.classes_).dtype),
        "scalars": {k: int(getattr(model, k)) for k in _CNN_SCALARS},
        "feature_names_in": feature_columns_of(model),
        "history": model.history_,
    }
    write_json_atomic(meta, directory / "cnn.json")
    return ["weights.pt", "cnn.json"]


def _load_cnn(directory: Path):
    import torch

    from models.torch_model import CNNClassifier

    meta = json.loads((directory / "cnn.json").read_text())
    params = meta["params"]
    unknown = sorted(set(params) - set(CNNClassifier().get_params()))
    if unknown:
        raise ValueError(f"{directory / 'cnn.json'}: unknown CNN parameter(s) {', '.join(unknown)}")
    model = CNNClassifier(**params)
    model.classes_ = np.asarray(meta["arrays"]["classes_"], dtype=meta["classes_dtype"])
    model.channel_mean_ = np.asarray(meta["arrays"]["channel_mean_"], dtype=float)
    model.channel_std_ = np.asarray(meta["arrays"]["channel_std_"], dtype=float)
    for k, v in meta["scalars"].items():
        setattr(model, k, int(v))
    if meta["feature_names_in"] is not None:
        model.feature_names_in_ = np.asarray(meta["feature_names_in"], dtype=object)
    model.history_ = meta["history"]
    try:
        weights = torch.load(directory / "weights.pt", weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as exc:
        raise ValueError(f"{directory / 'weights.pt'}: refusing to load: not tensors only ({exc})") from None
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise ValueError(f"{directory / 'weights.pt'}: expected a dict of tensors")
    model.module_ = model._restore_module(weights)
    return model


def _plain(value):
    """JSON-ready Python value (numpy scalars to Python, tuples to lists)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
