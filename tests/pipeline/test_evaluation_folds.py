"""Evaluation that a simulator artefact cannot pass (issue 10): the threshold fixed on validation,
the unseen_family fold refits, the worst-split champion, on a synthetic fleet table."""

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import yaml
from fleet_synthetic import FEATURE, fleet_splits, fleet_table

from models.labels import low_adhesion_score
from models.metrics import detection_at_threshold
from pipeline import training
from pipeline.cli import main
from pipeline.evaluation import (EvaluateConfig, ModelEvaluation, comparison_metrics, evaluate_model, summary_metrics,
                                 to_metrics_json)
from pipeline import folds as folds_module
from pipeline.folds import run_folds
from pipeline.model_io import model_input, save_model
from pipeline.report.evaluation_plots import markdown_table
from pipeline.splits import assign_splits, family_folds, split_views
from pipeline.stages.retrain import RetrainConfig, Steps

CFG = EvaluateConfig(fold_workers=1)
TRAIN = training.TrainConfig(feature_prefixes=["sg_magnitude__"], extra_features=[])


@pytest.fixture(scope="module")
def fleet():
    return fleet_table(np.random.default_rng(20261216), windows=3)


@pytest.fixture(scope="module")
def model(fleet):
    return training.run("threshold", TRAIN, fleet_splits(), fleet)


def _manifest(res):
    return {"family": "threshold", "feature_columns": list(res.input.feature_columns)}


def test_threshold_is_fixed_on_validation_and_applied_to_every_split(fleet, model):
    splits = fleet_splits()
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG)
    dec = ev.metrics["_all"]["decision_threshold"]
    names = assign_splits(fleet, splits).to_numpy()
    val = names == "validation"
    assert dec["chosen_on"] == "validation" and dec["n_windows"] == int(val.sum())
    assert dec["validation_false_alarm_rate"] <= 0.05
    # the test split's numbers are those of the validation threshold, computed here the direct way
    score = low_adhesion_score(ev.proba, ev.classes)
    test = names == "unseen_track"
    direct = detection_at_threshold(fleet["label"].to_numpy()[test], score[test], dec["threshold"])
    got = ev.metrics["unseen_track"]
    assert got["low_adhesion_detection"]["threshold"] == dec["threshold"]
    assert got["low_adhesion_detection_rate"] == direct.detection_rate
    assert got["low_adhesion_false_alarm_rate"] == direct.false_alarm_rate
    # the on-split number survives only as the labelled oracle, at its own 2 % bound
    assert got["low_adhesion_detection_oracle"]["max_false_alarm_rate"] == 0.02


def test_threshold_does_not_move_when_the_test_splits_change(fleet, model):
    splits = fleet_splits()
    names = assign_splits(fleet, splits).to_numpy()
    changed = fleet.copy()
    test = np.isin(names, ["unseen_track", "repeat_track", "unseen_vehicle"])
    changed.loc[test, FEATURE] = changed.loc[test, FEATURE] - 0.2  # every test window looks lower
    a = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG).metrics
    b = evaluate_model("threshold", model.model, _manifest(model), changed, None, splits, CFG).metrics
    assert a["_all"]["decision_threshold"] == b["_all"]["decision_threshold"]
    assert b["unseen_track"]["low_adhesion_false_alarm_rate"] > a["unseen_track"]["low_adhesion_false_alarm_rate"]


def test_vehicle_scope_keeps_the_bound_on_every_validation_vehicle_and_in_every_fold(fleet, model):
    splits = fleet_splits()
    cfg = replace(CFG, threshold_scope="vehicle")
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, cfg)
    dec = ev.metrics["_all"]["decision_threshold"]
    pooled = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG)
    assert dec["scope"] == "vehicle" and dec["threshold"] >= pooled.metrics["_all"]["decision_threshold"]["threshold"]
    val = (assign_splits(fleet, splits) == "validation").to_numpy()
    score = low_adhesion_score(ev.proba, ev.classes)
    y = fleet["label"].to_numpy()
    vehicles = fleet["vehicle_id"].to_numpy()
    for v in np.unique(vehicles[val]):
        rows = val & (vehicles == v)
        assert detection_at_threshold(y[rows], score[rows], dec["threshold"]).false_alarm_rate <= 0.05
    assert dec["deciding_group"] in set(vehicles[val]) and dec["n_groups"] == len(set(vehicles[val]))


def test_no_validation_no_fixed_rates(fleet, model):
    splits = fleet_splits(validation={"fraction": 0.0})
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG)
    assert ev.metrics["_all"]["decision_threshold"]["threshold"] is None
    assert ev.metrics["unseen_track"]["low_adhesion_detection_rate"] is None
    assert ev.metrics["unseen_track"]["low_adhesion_detection_oracle"]["detection_rate"] is not None


def test_fold_models_are_the_train_fit_without_the_family(fleet):
    splits = fleet_splits()
    folds, _ = family_folds(fleet, splits)
    fold = next(f for f in folds if f.name == "unseen_family:damper_model=viscous")
    preds = run_folds(["threshold"], [fold], TRAIN, splits, fleet, None, None, n_workers=1)
    p = preds["threshold"][fold.name]
    # route 2: the train stage's own fit on the table without the family's rows
    direct = training.run("threshold", TRAIN, splits, fleet[fold.keep].reset_index(drop=True))
    names = assign_splits(fleet, splits)
    assert p.n_train == direct.n_train == int(((names == "train") & (fleet["damper_model"] != "viscous")).sum())
    rows = np.concatenate([fold.test, fold.validation])
    want = direct.model.predict_proba(model_input(direct.input, fleet.iloc[rows], None))
    np.testing.assert_allclose(p.proba, want, rtol=0, atol=1e-12)
    # the fold model's own OOD detector flags its test and validation rows, the run ids passed (models/ood.py)
    X = model_input(direct.input, fleet.iloc[rows].reset_index(drop=True), None)
    flags = direct.ood.flag(X.to_numpy(float), extra=fleet.iloc[rows].reset_index(drop=True),
                            runs=fleet["run_id"].astype(str).to_numpy()[rows])[1]
    np.testing.assert_array_equal(p.ood_flags, flags)


@pytest.mark.slow
def test_folds_on_two_workers_equal_serial_and_gradient_boosting_runs(fleet):
    splits = fleet_splits()
    folds, _ = family_folds(fleet, splits)
    cfg = replace(TRAIN, gradient_boosting=replace(TRAIN.gradient_boosting, max_iter=5, calibration="none"))
    serial = run_folds(["threshold", "gradient_boosting"], folds[:2], cfg, splits, fleet, None, None, n_workers=1)
    pooled = run_folds(["threshold", "gradient_boosting"], folds[:2], cfg, splits, fleet, None, None, n_workers=2)
    for m in serial:
        for f in serial[m]:
            np.testing.assert_allclose(serial[m][f].proba, pooled[m][f].proba, rtol=0, atol=1e-12)


def test_shared_table_folds_equal_a_full_training_run_on_the_fold_rows(fleet):
    """Two routes to a fold's probabilities: run_folds (table shared once per worker, no train accuracy or
    OOD detector) and the train stage's own training.run on the fold's rows, with every diagnostic."""
    splits = fleet_splits()
    folds, _ = family_folds(fleet, splits)
    cfg = replace(TRAIN, gradient_boosting=replace(TRAIN.gradient_boosting, max_iter=5))
    pooled = run_folds(["gradient_boosting", "threshold"], folds[:3], cfg, splits, fleet, None, None, n_workers=2)
    assert not folds_module._SHARED  # nothing left behind in this process
    for f in folds[:3]:
        for name in ("gradient_boosting", "threshold"):
            full = training.run(name, cfg, splits, fleet[f.keep].reset_index(drop=True))
            assert full.ood is not None and np.isfinite(full.train_accuracy)
            rows = fleet.iloc[np.concatenate([f.test, f.validation])].reset_index(drop=True)
            want = full.model.predict_proba(model_input(full.input, rows, None))
            np.testing.assert_array_equal(pooled[name][f.name].proba, want)
            assert pooled[name][f.name].n_train == full.n_train


def test_every_fold_is_scored_and_the_worst_reported(fleet, model):
    splits = fleet_splits()
    folds, _ = family_folds(fleet, splits)
    preds = run_folds(["threshold"], folds, TRAIN, splits, fleet, None, None, n_workers=1)
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG, folds=folds,
                        fold_predictions=preds["threshold"])
    f1 = {f.name: ev.metrics[f.name]["macro_f1"] for f in folds}
    worst = ev.metrics["_all"]["unseen_family_worst"]
    assert worst["value"] == min(f1.values()) and f1[worst["split"]] == worst["value"]
    assert worst["folds_scored"] == f"{len(folds)}/{len(folds)}"
    for f in folds:
        m = ev.metrics[f.name]
        assert m["n_windows"] == len(f.test) and m["decision_threshold"]["chosen_on"] == "validation"
        assert f"{f.name}@100kmh" in ev.metrics
    out = to_metrics_json([ev])
    assert summary_metrics(out)["threshold"]["macro_f1"]["unseen_family"] == pytest.approx(worst["value"])


def test_breakdowns_of_fewer_runs_than_breakdown_min_runs_are_not_scored(fleet, model):
    base = fleet_splits()
    folds, _ = family_folds(fleet, base)
    preds = run_folds(["threshold"], folds, TRAIN, base, fleet, None, None, n_workers=1)
    # each fold breakdown's runs, counted here by its own route: nearest 50 km/h, nearest 0.25 of scale
    counts = {}
    for f in folds:
        rows = fleet.iloc[f.test]
        for v, g in rows.groupby((rows["speed_m_s"] * 3.6 / 50).round() * 50):
            counts[f"{f.name}@{int(v)}kmh"] = g["run_id"].nunique()
        for v, g in rows.groupby((rows["irregularity_scale"] * 4).round() / 4):
            counts[f"{f.name}@scale{v:g}"] = g["run_id"].nunique()
    sizes = sorted(set(counts.values()))
    cut = sizes[len(sizes) // 2]
    kw = dict(folds=folds, fold_predictions=preds["threshold"])
    a = evaluate_model("threshold", model.model, _manifest(model), fleet, None, base, CFG, **kw).metrics
    b = evaluate_model("threshold", model.model, _manifest(model), fleet, None,
                       fleet_splits(breakdown_min_runs=cut), CFG, **kw).metrics
    assert set(counts) <= set(a)
    kept = {k for k in counts if k in b}
    assert kept == {k for k, n in counts.items() if n >= cut} and 0 < len(kept) < len(counts)
    assert all(len(set(fleet.iloc[ix]["run_id"])) >= cut for k, ix in
               split_views(fleet, fleet_splits(breakdown_min_runs=cut)).items() if "@" in k)
    for name in set(b) - {"_all"}:  # what stays is scored as before, folds and splits whole included
        assert b[name]["macro_f1"] == a[name]["macro_f1"], name
    assert {f.name for f in folds} <= set(b)


def _ev(name, splits: dict[str, float]):
    return ModelEvaluation(name=name, metrics={k: {"macro_f1": v, "accuracy": v} for k, v in splits.items()},
                           delays=pd.DataFrame(), proba=np.zeros((0, 4)), classes=np.arange(4))


def test_champion_is_the_best_worst_split_and_incomplete_models_rank_last():
    evals = [_ev("cnn", {"repeat_track": 0.99, "unseen_track": 0.97}),  # no fold trainings: looks best
             _ev("gradient_boosting", {"repeat_track": 0.93, "unseen_family:damper_model=viscous": 0.6}),
             _ev("threshold", {"repeat_track": 0.4, "unseen_family:damper_model=viscous": 0.38})]
    out = to_metrics_json(evals)
    rank = {m: out[m]["selection"]["rank"] for m in out}
    assert rank == {"gradient_boosting": 1, "threshold": 2, "cnn": 3}
    assert out["cnn"]["selection"]["complete"] is False and out["gradient_boosting"]["selection"]["value"] == 0.6
    # without folds anywhere, the worst split alone decides
    plain = to_metrics_json([_ev("a", {"repeat_track": 0.9, "unseen_track": 0.5}), _ev("b", {"repeat_track": 0.7})])
    assert plain["b"]["selection"]["rank"] == 1


def test_retrain_compares_on_the_worst_split():
    m = {"repeat_track": {"macro_f1": 0.95, "n_windows": 10}, "unseen_track@100kmh": {"macro_f1": 0.7, "n_windows": 4},
         "decision_threshold": {"threshold": 0.4}, "step_detection_delay_s": 2.0}
    c = comparison_metrics(m, "macro_f1_worst", "repeat_track")
    assert c["macro_f1_worst"] == 0.7 and c["worst_split"] == "unseen_track@100kmh" and c["n_windows"] == 4
    assert comparison_metrics(m, "macro_f1", "repeat_track")["macro_f1"] == 0.95
    with pytest.raises(ValueError, match="benchmark split 'unseen_track'"):
        comparison_metrics(m, "macro_f1", "unseen_track")


def test_markdown_table_has_the_baseline_first_and_every_split(fleet, model):
    splits = fleet_splits()
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, splits, CFG)
    other = _ev("gradient_boosting", {"repeat_track": 0.9})
    text = markdown_table(to_metrics_json([other, ev]))
    lines = text.splitlines()
    assert lines[2].startswith("| threshold (baseline) |")
    for split in ("repeat_track", "unseen_track", "unseen_vehicle", "interpolated_conditions", "unseen_track@100kmh"):
        assert any(line.startswith(f"| {split} |") for line in lines), split
    assert not any(line.split(" |")[0].endswith(("@scale0.5", "@scale1")) for line in lines)  # JSON only


@pytest.mark.parametrize("scope, flag", [(None, False), ("vehicle", False), (None, True)])
def test_evaluate_stage_writes_folds_summary_and_table(tmp_path, fleet, model, scope, flag):
    fleet.to_parquet(tmp_path / "features.parquet")
    save_model(model.model, tmp_path / "models" / "threshold", input_spec=model.input)
    (tmp_path / "train.yaml").write_text(yaml.safe_dump({"feature_prefixes": ["sg_magnitude__"],
                                                         "extra_features": []}))
    # flag: the config names a recipe that does not exist and --train-config the real one (the fold refits
    # read it, so the call fails unless the flag wins)
    (tmp_path / "evaluate.yaml").write_text(yaml.safe_dump({
        "models": ["threshold"], "fold_workers": 1,
        "train_config": str(tmp_path / ("missing.yaml" if flag else "train.yaml"))}))
    splits = {"train_sections": ["S01", "S02"], "unseen_sections": ["S04"],
              "validation": {"fraction": 0.2}, "unseen_vehicle": {"vehicles": ["mk3-007"]},
              "interpolated_conditions": {"speed_bands_kmh": [[130, 180]], "scale_bands": [[0.6, 0.9]]},
              "unseen_family": {"axes": ["damper_model", "creep_model", "track_spectrum"]}}
    (tmp_path / "splits.yaml").write_text(yaml.safe_dump(splits))
    assert main(["evaluate", "--features", str(tmp_path / "features.parquet"), "--models", str(tmp_path / "models"),
                 "--metrics", str(tmp_path / "evaluate.json"), "--summary", str(tmp_path / "summary"),
                 "--plots", str(tmp_path / "plots"), "--table", str(tmp_path / "evaluate.md"),
                 "--config", str(tmp_path / "evaluate.yaml"), "--splits", str(tmp_path / "splits.yaml"),
                 "--no-mlflow", *(["--threshold-scope", scope] if scope else []),
                 *(["--train-config", str(tmp_path / "train.yaml")] if flag else [])]) == 0
    detail = json.loads((tmp_path / "evaluate.json").read_text())["threshold"]
    folds = [v for k, v in detail.items() if k.startswith("unseen_family:") and "@" not in k]
    assert {d["decision_threshold"]["scope"] for d in [detail, *folds]} == {scope or "pooled"}
    assert sum(k.startswith("unseen_family:") and "@" not in k for k in detail) == 10
    summary = json.loads((tmp_path / "summary" / "threshold.json").read_text())
    assert summary["rank"] == 1 and summary["threshold"] == detail["decision_threshold"]["threshold"]
    assert "| threshold (baseline) |" in (tmp_path / "evaluate.md").read_text()


def test_retrain_steps_compare_on_the_summary_worst_split(tmp_path, fleet, model):
    save_model(model.model, tmp_path / "m", input_spec=model.input)
    splits = {"train_sections": ["S01", "S02"], "unseen_sections": ["S04"], "validation": {"fraction": 0.2},
              "unseen_vehicle": {"vehicles": ["mk3-007"]}, "unseen_family": {"axes": []},
              "interpolated_conditions": {"speed_bands_kmh": [[130, 180]], "scale_bands": [[0.6, 0.9]]}}
    (tmp_path / "splits.yaml").write_text(yaml.safe_dump(splits))
    (tmp_path / "evaluate.yaml").write_text(yaml.safe_dump({"models": ["threshold"]}))
    cfg = RetrainConfig(model="threshold", splits_config=str(tmp_path / "splits.yaml"),
                        evaluate_config=str(tmp_path / "evaluate.yaml"))
    assert cfg.metric == "macro_f1_worst"  # the default comparison
    got = Steps(cfg).evaluate(tmp_path / "m", fleet, None)
    # route 2: the evaluate stage's summary of the same model on the same table
    ev = evaluate_model("threshold", model.model, _manifest(model), fleet, None, fleet_splits(**splits), CFG)
    short = summary_metrics(to_metrics_json([ev]))["threshold"]
    assert got["macro_f1_worst"] == pytest.approx(short["macro_f1_worst"], abs=1e-6)
    assert got["worst_split"] == short["worst_split"]
    assert "interpolated_conditions" in ev.metrics
