"""Retrain against a real MLflow registry (SQLite in tmp): the champion alias moves only on promotion."""

import os

import numpy as np
import pandas as pd
import pytest

from pipeline.stages.retrain import EXIT_KEPT, EXIT_PROMOTED, RetrainConfig, RetrainPaths, run
from test_retrain import FakeSteps

CFG = RetrainConfig(metric="macro_f1", margin=0.02)


class RegistrySteps(FakeSteps):
    """Fake data stages, a real (tiny) model, real MLflow champion/publish/promote."""

    champion = FakeSteps.__bases__[0].champion
    publish = FakeSteps.__bases__[0].publish
    promote = FakeSteps.__bases__[0].promote

    def featurize(self, dataset, run_ids):
        rng = np.random.default_rng(len(self.runs))
        n = 40 * len(run_ids)
        y = np.arange(n) % 2
        table = pd.DataFrame({"run_id": np.repeat(run_ids, 40), "section": "S01",
                              "rms__bogie1_lateral_acc_m_s2": y + 0.1 * rng.standard_normal(n),
                              "window_start_s": 0.0, "window_end_s": 5.0, "window_start_m": 0.0,
                              "window_end_m": 100.0, "label": y.astype(float), "label_fraction": 1.0})
        return table, None

    def train(self, table, raw, out_dir):
        from models.factory import make_model
        from pipeline.model_io import save_model

        model = make_model("gradient_boosting", random_state=0, max_iter=5)
        model.fit(table[["rms__bogie1_lateral_acc_m_s2"]], table["label"].astype(int))
        save_model(model, out_dir)
        return out_dir

    def evaluate(self, model_dir, table, raw):
        score = self.champion_score if "champion" in str(model_dir) else self.challenger_score
        return {"macro_f1": score, "accuracy": score, "n_windows": len(table)}


@pytest.fixture
def registry(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.setenv("ADHESION_PROJECT_ROOT", str(tmp_path))
    from pipeline import tracking

    tracking.ensure_experiment(artifact_location=(tmp_path / "mlruns").as_uri())
    return tracking


@pytest.mark.slow
def test_alias_moves_on_promotion_only_and_both_metric_sets_are_logged(tmp_path, registry):
    from mlflow import MlflowClient

    drop = tmp_path / "drop"
    drop.mkdir()
    paths = RetrainPaths(drop=drop, dataset=tmp_path / "ds", features=tmp_path / "f.parquet", raw=None,
                         work=tmp_path / "work")
    steps = RegistrySteps(CFG, challenger_score=0.80)
    steps.champion_score = 0.0  # unused until a champion exists (champion() asks the registry)
    (drop / "r001.parquet").write_bytes(b"a")
    out = run(CFG, paths, steps)
    assert out.exit_code == EXIT_PROMOTED, out.message
    assert str(registry.champion_version()) == "1"

    # Champion evaluates at 0.90, challenger at 0.85: 0.05 worse than a 0.02 margin -> kept.
    steps.champion_score, steps.challenger_score = 0.90, 0.85
    (drop / "r002.parquet").write_bytes(b"b")
    out = run(CFG, paths, steps)
    assert out.exit_code == EXIT_KEPT, out.message
    assert str(registry.champion_version()) == "1"  # alias did not move
    client = MlflowClient()
    assert client.get_model_version(registry.REGISTERED_MODEL, "2") is not None  # challenger registered
    runs = client.search_runs([client.get_experiment_by_name(registry.EXPERIMENT).experiment_id],
                              order_by=["attributes.start_time DESC"])
    last = runs[0]
    assert last.data.tags["decision"] == "keep"
    assert last.data.metrics["challenger.macro_f1"] == pytest.approx(0.85)
    assert last.data.metrics["champion.macro_f1"] == pytest.approx(0.90)
    assert last.data.tags["champion_version"] == "1"
    assert os.path.exists(paths.work / "champion-v1")
