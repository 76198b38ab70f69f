"""pipeline.estimator_state: our models round-trip bit for bit, only allow-listed classes load, and
save_model's reload check catches a folder that does not reproduce the fitted model."""

import json

import numpy as np
import pandas as pd
import pytest

from models.classifier import GradientBoostingAdhesionClassifier
from models.threshold import ThresholdClassifier
from pipeline import estimator_state
from pipeline.model_io import load_model, save_model

SG = "sg_magnitude__bogie1_lateral_acc_m_s2"
M = "kbf_M_rms__ws1_Nm"


def _table(rng, n=300, n_classes=4):
    y = rng.integers(0, n_classes, n)
    sg = np.array([0.0, -0.3, -0.5, -0.65])[y] + 0.05 * rng.standard_normal(n)
    sg[rng.random(n) < 0.1] = np.nan  # NaN inputs: the booster's missing-value branches must survive
    m = np.array([2900.0, 1500.0, 700.0, 310.0])[y] * np.exp(0.15 * rng.standard_normal(n))
    return pd.DataFrame({SG: sg, M: m}), y


MODELS = {
    "threshold": lambda: ThresholdClassifier(),
    "threshold_hard": lambda: ThresholdClassifier(proba="hard"),
    "gb_isotonic": lambda: GradientBoostingAdhesionClassifier(max_iter=20, n_threads=1, random_state=0),
    "gb_sigmoid": lambda: GradientBoostingAdhesionClassifier(max_iter=20, calibration="sigmoid", n_threads=1,
                                                             random_state=0),
    "gb_none": lambda: GradientBoostingAdhesionClassifier(max_iter=20, calibration="none", n_threads=1,
                                                          random_state=0),
    "gb_ordinal": lambda: GradientBoostingAdhesionClassifier(max_iter=20, ordinal=True, n_threads=1, random_state=0),
}


def _classes_in(node, out):
    if isinstance(node, dict):
        if "__object__" in node:
            out.add(node["__object__"])
        for v in node.values():
            _classes_in(v, out)
    elif isinstance(node, list):
        for v in node:
            _classes_in(v, out)
    return out


@pytest.mark.parametrize("n_classes", [2, 4])
@pytest.mark.parametrize("name", sorted(MODELS))
def test_round_trip_is_bit_identical(name, n_classes, rng, tmp_path):
    df, y = _table(rng, n_classes=n_classes)
    model = MODELS[name]().fit(df, y)
    files = estimator_state.dump(model, tmp_path)
    assert files == ["model.json", "model.npz"]
    again = estimator_state.load(tmp_path)
    assert type(again) is type(model)
    assert again.get_params() == model.get_params()
    # two routes to the same probabilities: the fitted model in memory and the one rebuilt from the files
    np.testing.assert_array_equal(again.predict_proba(df), model.predict_proba(df))
    np.testing.assert_array_equal(again.predict(df), model.predict(df))


def test_allowed_classes_are_exactly_what_our_models_hold(rng, tmp_path):
    used = set()
    for name, make in MODELS.items():
        for n_classes in (2, 4):
            df, y = _table(rng, n_classes=n_classes)
            estimator_state.dump(make().fit(df, y), tmp_path / f"{name}{n_classes}")
            _classes_in(json.loads((tmp_path / f"{name}{n_classes}" / "model.json").read_text()), used)
    assert used == estimator_state.ALLOWED_CLASSES | estimator_state.STATELESS_CLASSES


def test_an_unlisted_class_is_refused_on_dump_and_on_load(rng, tmp_path):
    with pytest.raises(TypeError, match="not in ALLOWED_CLASSES"):
        estimator_state.dump({"x": pd.Timestamp("2026-01-01")}, tmp_path)
    df, y = _table(rng)
    estimator_state.dump(ThresholdClassifier().fit(df, y), tmp_path)
    path = tmp_path / "model.json"
    tree = json.loads(path.read_text())
    tree["root"] = {"__object__": "subprocess.Popen", "state": {"args": "true"}}
    path.write_text(json.dumps(tree))
    with pytest.raises(ValueError, match="model.json: class subprocess.Popen is not in the allowed list; refusing"):
        estimator_state.load(tmp_path)
    tree["root"] = {"__reduce__": ["os.system", ["true"]]}
    path.write_text(json.dumps(tree))
    with pytest.raises(ValueError, match=r"unknown tag\(s\) __reduce__"):
        estimator_state.load(tmp_path)


def test_arrays_that_need_pickle_and_foreign_files_are_refused(rng, tmp_path):
    df, y = _table(rng)
    estimator_state.dump(ThresholdClassifier().fit(df, y), tmp_path)
    np.savez(tmp_path / "model.npz", b_lf8=np.array([{"x": 1}], dtype=object))
    with pytest.raises(ValueError, match="model.npz: .*refusing to load it"):
        estimator_state.load(tmp_path)
    (tmp_path / "model.json").write_text(json.dumps({"format": "something-else", "root": None}))
    with pytest.raises(ValueError, match="model.json: not an adhesion-estimator-state/1 file"):
        estimator_state.load(tmp_path)


def test_save_model_reload_check_refuses_a_folder_that_predicts_otherwise(rng, tmp_path, monkeypatch):
    df, y = _table(rng)
    model = GradientBoostingAdhesionClassifier(max_iter=10, n_threads=1, random_state=0).fit(df, y)
    save_model(model, tmp_path / "ok", check_X=df)  # passes: the files reproduce the model exactly
    np.testing.assert_array_equal(load_model(tmp_path / "ok").predict_proba(df), model.predict_proba(df))
    other = GradientBoostingAdhesionClassifier(max_iter=10, n_threads=1, random_state=1).fit(df, y)
    monkeypatch.setattr(estimator_state, "load", lambda directory: other)
    with pytest.raises(ValueError, match="does not reproduce the fitted model's predict_proba exactly"):
        save_model(model, tmp_path / "bad", check_X=df)
