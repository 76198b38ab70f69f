"""Stage ``promote``: the explicit step that moves the registry's ``champion`` alias.

``adhesion promote --model-dir artifacts/models/gradient_boosting`` promotes the
registry version recorded in that folder's ``mlflow.json``; ``--version N``
promotes a version directly. Training never moves the alias by itself; the
guarded automatic path is ``adhesion retrain``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline import tracking


def run(version: str, name: str = tracking.REGISTERED_MODEL) -> str | None:
    """Point ``champion`` at ``version``; returns the version it pointed at before (or None)."""
    mlflow = tracking.mlflow_module()
    client = mlflow.MlflowClient()
    try:
        client.get_model_version(name, str(version))
    except mlflow.exceptions.MlflowException:
        raise ValueError(f"registered model {name!r} has no version {version} in {tracking.tracking_uri()}") from None
    previous = tracking.champion_version(name)
    tracking.set_champion(version, name)
    return previous


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--version", help="registry version to promote")
    g.add_argument("--model-dir", type=Path, help="a trained model folder (its mlflow.json names the version)")
    p.add_argument("--name", default=None,
                   help=f"registered model (default: the one --model-dir's mlflow.json names, else "
                        f"{tracking.REGISTERED_MODEL}; a sensor set's model is {tracking.REGISTERED_MODEL}-<set>)")


def run_cli(args: argparse.Namespace) -> int:
    version, name = args.version, args.name
    if args.model_dir is not None:
        info_path = args.model_dir / "mlflow.json"
        try:
            info = json.loads(info_path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"{info_path}: not found; train the model with MLflow logging first") from None
        version = info.get("registry_version")
        if not version:
            raise ValueError(f"{info_path}: no registry_version (was it trained with register: false?)")
        name = name or info.get("registered_model")  # one registered model per sensor set
    name = name or tracking.REGISTERED_MODEL
    previous = run(str(version), name)
    print(f"{name}@{tracking.CHAMPION_ALIAS}: version {previous or '(none)'} -> {version}")
    return 0
