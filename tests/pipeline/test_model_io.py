"""pipeline.model_io: safe save/load round trips, the model-input contract, clear errors on schema or file problems."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from models.classifier import GradientBoostingAdhesionClassifier
from models.threshold import ThresholdClassifier
from models.torch_model import CNNClassifier
from pipeline.model_io import (SKOPS_TRUSTED_TYPES, LoadedModel, ModelInput, check_feature_schema, load_model,
                               model_input, read_manifest, save_model)

SG = "sg_magnitude__bogie1_lateral_acc_m_s2"
M = "kbf_M_rms__ws1_Nm"
REPO = Path(__file__).resolve().parents[2]
#: |numpy - torch| bound on a CNN's probabilities (tests/models/test_cnn_numpy.py: PROBA_ATOL)
PROBA_ATOL = 1e-5


def _table(rng, n=400):
    """Tiny feature table: S&G magnitude and KBF moment RMS falling with level, some S&G NaN."""
    y = rng.integers(0, 4, n)
    sg = np.array([0.0, -0.3, -0.5, -0.65])[y] + 0.05 * rng.standard_normal(n)
    sg[rng.random(n) < 0.1] = np.nan
    m = np.array([2900.0, 1500.0, 700.0, 310.0])[y] * np.exp(0.15 * rng.standard_normal(n))
    return pd.DataFrame({"run_id": "r0", SG: sg, M: m, "label": y}), y


@pytest.mark.parametrize("model", [
    ThresholdClassifier(),
    ThresholdClassifier(proba="hard"),
    GradientBoostingAdhesionClassifier(max_iter=15, n_threads=1, random_state=0),
    GradientBoostingAdhesionClassifier(max_iter=15, calibration="sigmoid", n_threads=1, random_state=0),
], ids=["threshold_soft", "threshold_hard", "gb_isotonic", "gb_sigmoid"])
def test_sklearn_round_trip_identical_proba(model, rng, tmp_path):
    df, y = _table(rng)
    model.fit(df, y)
    save_model(model, tmp_path / "m")
    manifest = read_manifest(tmp_path / "m")
    assert manifest["feature_columns"] == list(model.feature_names_in_)
    assert manifest["classes"] == [0, 1, 2, 3]
    again = load_model(tmp_path / "m")
    assert type(again) is type(model)
    assert_allclose(again.predict_proba(df), model.predict_proba(df), rtol=0, atol=0)


def test_cnn_round_trip_identical_proba(rng, tmp_path):
    X = rng.standard_normal((80, 2 * 16))
    y = (X[:, :16].std(axis=1) > 1.0).astype(int) + 2 * (X[:, 16:].mean(axis=1) > 0)
    model = CNNClassifier(n_channels=2, width=4, max_epochs=3, n_threads=1, random_state=0).fit(X, y)
    save_model(model, tmp_path / "cnn")
    assert sorted(p.name for p in (tmp_path / "cnn").iterdir()) == ["cnn.json", "manifest.json", "weights.npz",
                                                                    "weights.pt"]
    again = load_model(tmp_path / "cnn")
    assert not hasattr(again, "module_")  # a loaded CNN predicts in numpy (models.cnn_numpy)
    # torch's float32 forward against numpy's: the bound of tests/models/test_cnn_numpy.py
    assert_allclose(again.predict_proba(X), model.predict_proba(X), rtol=0, atol=PROBA_ATOL)
    assert again.get_params() == model.get_params()
    assert again.n_epochs_ == model.n_epochs_
    save_model(again, tmp_path / "again")  # a loaded CNN saves the same tensors
    for name in ("weights.npz", "cnn.json"):
        assert (tmp_path / "again" / name).read_bytes() == (tmp_path / "cnn" / name).read_bytes()


def test_cnn_folder_without_npz_still_loads(rng, tmp_path):
    """A folder written before weights.npz (weights.pt only) loads through torch and predicts the same."""
    X = rng.standard_normal((60, 2 * 16))
    y = rng.integers(0, 3, 60)
    save_model(CNNClassifier(n_channels=2, width=4, max_epochs=2, n_threads=1, random_state=0).fit(X, y),
               tmp_path / "cnn")
    new = load_model(tmp_path / "cnn").predict_proba(X)
    _drop_npz(tmp_path / "cnn")
    assert_allclose(load_model(tmp_path / "cnn").predict_proba(X), new, rtol=0, atol=0)


def test_loading_a_cnn_folder_does_not_import_torch(rng, tmp_path):
    X = rng.standard_normal((40, 8))
    model = CNNClassifier(max_epochs=1, n_threads=1, random_state=0).fit(X, rng.integers(0, 2, 40))
    save_model(model, tmp_path / "cnn")
    np.save(tmp_path / "X.npy", X)
    code = ("import sys, numpy as np; from pipeline.model_io import LoadedModel; "
            f"m = LoadedModel.load({str(tmp_path / 'cnn')!r}); p = m.predict_proba(np.load({str(tmp_path / 'X.npy')!r})); "
            "assert 'torch' not in sys.modules, 'torch imported'; np.save(sys.argv[1], p)")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.npy")], check=True, cwd=REPO,
                   env={**os.environ, "PYTHONPATH": str(REPO)})
    assert_allclose(np.load(tmp_path / "p.npy"), model.predict_proba(X), rtol=0, atol=PROBA_ATOL)


def test_scoring_imports_and_predict_only_load_stay_light(rng, tmp_path):
    """The score stage's imports and a predict-only CNN load (what scoring does) import neither scikit-learn,
    torch, numba, scipy.signal / scipy.stats / scipy.linalg nor the input readers (h5py, scipy.io: only
    ``--ingest`` needs them) (docs/scoring.md, start-up), and predict exactly what the estimator loaded from
    the folder does."""
    X = rng.standard_normal((40, 8))
    save_model(CNNClassifier(max_epochs=1, n_threads=1, random_state=0).fit(X, rng.integers(0, 2, 40)),
               tmp_path / "cnn")
    np.save(tmp_path / "X.npy", X)
    code = ("import sys, numpy as np; import pipeline.stages.score; from pipeline.scoring import load_model_cached; "
            f"m = load_model_cached({str(tmp_path / 'cnn')!r}); p = m.predict_proba(np.load({str(tmp_path / 'X.npy')!r})); "
            "heavy = [k for k in ('sklearn', 'torch', 'numba', 'scipy.signal', 'scipy.stats', 'scipy.linalg', "
            "'h5py', 'scipy.io') if k in sys.modules]; "
            "assert not heavy, f'imported {heavy}'; assert type(m.model).__name__ == 'CNNPredictor'; "
            "np.save(sys.argv[1], p)")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.npy")], check=True, cwd=REPO,
                   env={**os.environ, "PYTHONPATH": str(REPO)})
    assert_array_equal(np.load(tmp_path / "p.npy"), load_model(tmp_path / "cnn").predict_proba(X))
    again = LoadedModel.load(tmp_path / "cnn", predict_only=True)
    assert again.input == LoadedModel.load(tmp_path / "cnn").input
    assert_array_equal(again.predict_proba(X), load_model(tmp_path / "cnn").predict_proba(X))


def _drop_npz(folder):
    """Make ``folder`` look like one written before weights.npz."""
    (folder / "weights.npz").unlink()
    manifest = json.loads((folder / "manifest.json").read_text())
    del manifest["files"]["weights.npz"]
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_wrong_feature_schema_is_a_clear_error(rng, tmp_path):
    df, y = _table(rng)
    model = GradientBoostingAdhesionClassifier(max_iter=5, n_threads=1, random_state=0).fit(df, y)
    save_model(model, tmp_path / "m")
    spec = ModelInput.from_manifest(read_manifest(tmp_path / "m"))
    with pytest.raises(ValueError, match=f"feature schema mismatch.*{M}"):
        model_input(spec, df[["run_id", SG]], None)
    again = load_model(tmp_path / "m")
    with pytest.raises(ValueError, match=M):
        again.predict_proba(df.drop(columns=[M]))
    check_feature_schema(again, df.columns)  # no error with the full table


def _as_format_3(folder, model):
    """Rewrite a saved sklearn model folder as format 3 wrote it: model.skops in place of model.json/.npz."""
    import skops.io as sio

    from pipeline.storage import file_sha256

    for name in ("model.json", "model.npz"):
        (folder / name).unlink()
    sio.dump(model, folder / "model.skops")
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["format_version"] = 3
    manifest["files"] = {"model.skops": file_sha256(folder / "model.skops")}
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_tampered_file_is_refused(rng, tmp_path):
    df, y = _table(rng)
    save_model(ThresholdClassifier().fit(df, y), tmp_path / "m")
    for name in ("model.json", "model.npz"):
        path = tmp_path / "m" / name
        original = path.read_bytes()
        path.write_bytes(original + b"\0")
        with pytest.raises(ValueError, match=f"{name}: SHA-256"):
            load_model(tmp_path / "m")
        path.write_bytes(original)
    load_model(tmp_path / "m")


def test_format_3_folders_still_load_and_refuse_untrusted_types(rng, tmp_path):
    import skops.io as sio

    df, y = _table(rng)
    model = GradientBoostingAdhesionClassifier(max_iter=5, n_threads=1, random_state=0).fit(df, y)
    save_model(model, tmp_path / "m")
    _as_format_3(tmp_path / "m", model)
    assert_allclose(load_model(tmp_path / "m").predict_proba(df), model.predict_proba(df), rtol=0, atol=0)
    path = tmp_path / "m" / "model.skops"
    # a file holding a type outside the trusted list, with a manifest hash that matches
    sio.dump({"payload": np.float64(1.0), "func": np.sum}, path)
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    from pipeline.storage import file_sha256

    manifest["files"]["model.skops"] = file_sha256(path)
    (tmp_path / "m" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="untrusted"):
        load_model(tmp_path / "m")


def test_cnn_weights_must_be_tensors_only(rng, tmp_path):
    import torch

    X = rng.standard_normal((40, 8))
    y = rng.integers(0, 2, 40)
    save_model(CNNClassifier(max_epochs=1, n_threads=1, random_state=0).fit(X, y), tmp_path / "cnn")
    npz = tmp_path / "cnn" / "weights.npz"
    np.savez(npz, w=np.array([pd.Timestamp("2026-01-01")], dtype=object))  # an object array needs pickle
    _rehash(tmp_path / "cnn", "weights.npz")
    with pytest.raises(ValueError, match="weights.npz: refusing to load: not plain arrays"):
        load_model(tmp_path / "cnn")
    _drop_npz(tmp_path / "cnn")  # an older folder: weights.pt is read
    weights = tmp_path / "cnn" / "weights.pt"
    torch.save({"w": torch.zeros(1), "evil": pd.Timestamp("2026-01-01")}, weights)
    _rehash(tmp_path / "cnn", "weights.pt")
    with pytest.raises(ValueError, match="not tensors only"):
        load_model(tmp_path / "cnn")


def _rehash(folder, name):
    """The manifest hash of ``name`` set to the file's, as a forger would."""
    from pipeline.storage import file_sha256

    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"][name] = file_sha256(folder / name)
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_trusted_list_is_exactly_what_our_models_need(rng):
    import skops.io as sio

    df, y = _table(rng)
    needed = set()
    for model in (ThresholdClassifier(), GradientBoostingAdhesionClassifier(max_iter=3, n_threads=1),
                  GradientBoostingAdhesionClassifier(max_iter=3, calibration="sigmoid", n_threads=1),
                  GradientBoostingAdhesionClassifier(max_iter=3, calibration="none", n_threads=1)):
        needed |= set(sio.get_untrusted_types(data=sio.dumps(model.fit(df, y))))
    assert needed == set(SKOPS_TRUSTED_TYPES)


def test_missing_manifest_and_unfitted_model(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest"):
        load_model(tmp_path)
    with pytest.raises(ValueError, match="not fitted"):
        save_model(ThresholdClassifier(), tmp_path / "x")


FEATURES_CONFIG = {"window_s": 5.0, "step_s": 0.5, "sample_rate_Hz": 100.0, "kbf_sensor_set": "full",
                   "kbf_estimator": "smoother", "raw_channels": ["bogie1_lateral_acc_m_s2"], "raw_decimate": 2}


def test_manifest_records_the_input_contract_and_score_refuses_other_features(rng, tmp_path):
    df, y = _table(rng)
    model = GradientBoostingAdhesionClassifier(max_iter=5, n_threads=1, random_state=0).fit(df[[SG, M]], y)
    spec = ModelInput.for_family("gradient_boosting", [SG, M], FEATURES_CONFIG)
    save_model(model, tmp_path / "m", input_spec=spec)
    rec = read_manifest(tmp_path / "m")["input"]
    assert rec == {"kind": "features", "n_inputs": None, "window_s": 5.0, "step_s": 0.5, "sample_rate_Hz": 100.0,
                   "raw_channels": None, "raw_decimate": None, "sensor_set": "full", "kbf_estimator": "smoother",
                   "sensor_set_name": None, "channels": None}  # format 3: the sensor set, not given here
    assert read_manifest(tmp_path / "m")["feature_columns"] == [SG, M]  # recorded once, at the top level
    loaded = LoadedModel.load(tmp_path / "m")
    assert loaded.input == spec
    loaded.check_features(FEATURES_CONFIG)  # the same features: no error
    other = {**FEATURES_CONFIG, "window_s": 4.0, "kbf_sensor_set": "reduced", "kbf_estimator": "filter"}
    with pytest.raises(ValueError, match=r"window_s: model 5, features 4; sensor_set: model full, features reduced; "
                                         r"kbf_estimator: model smoother, features filter"):
        loaded.check_features(other, source="configs/features.yaml")
    # raw-channel settings do not concern a feature-table model
    loaded.check_features({**FEATURES_CONFIG, "raw_decimate": 5})


def test_raw_model_contract_checks_window_length(rng, tmp_path):
    X = rng.standard_normal((40, 2 * 125)).astype(np.float32)
    y = rng.integers(0, 2, 40)
    model = CNNClassifier(n_channels=2, max_epochs=1, n_threads=1, random_state=0).fit(X, y)
    spec = ModelInput.for_family("cnn", feature_config=FEATURES_CONFIG, n_inputs=X.shape[1])
    assert spec.kind == "raw" and spec.raw_channels == ("bogie1_lateral_acc_m_s2",) and spec.raw_decimate == 2
    save_model(model, tmp_path / "cnn", input_spec=spec)
    loaded = LoadedModel.load(tmp_path / "cnn")
    with pytest.raises(ValueError, match="raw_decimate: model 2, features 4"):
        loaded.check_features({**FEATURES_CONFIG, "raw_decimate": 4})
    table = pd.DataFrame({"run_id": ["r"] * 40})
    assert model_input(loaded.input, table, X.reshape(40, 2, 125)).shape == (40, 250)
    with pytest.raises(ValueError, match="expects 250 raw inputs per window"):
        model_input(loaded.input, table, X[:, :200].reshape(40, 2, 100))
    with pytest.raises(ValueError, match="raw windows but none"):
        model_input(loaded.input, table, None)


def test_version_1_manifest_still_loads_with_a_derived_contract(rng, tmp_path):
    df, y = _table(rng)
    save_model(ThresholdClassifier().fit(df[[SG]], y), tmp_path / "m")
    path = tmp_path / "m" / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["input"]
    manifest["format_version"] = 1
    path.write_text(json.dumps(manifest))
    loaded = LoadedModel.load(tmp_path / "m")
    assert loaded.input == ModelInput(kind="features", feature_columns=(SG,))
    loaded.check_features({**FEATURES_CONFIG, "window_s": 3.0})  # nothing recorded, nothing to refuse
def _rewrite_manifest(folder, **changes):
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest.update(changes)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return manifest


@pytest.mark.parametrize("files, message", [
    ({}, "'files' is empty"),  # used to turn hash checking off silently
    ({"../outside.bin": "0" * 64}, "not a file inside the model folder"),
    ({"/etc/hostname": "0" * 64}, "not a file inside the model folder"),
    ({"sub/model.skops": "0" * 64}, "not a file inside the model folder"),
    ({"model.skops": "abc"}, "not a SHA-256 hex digest"),
    ({"notes.txt": "0" * 64}, "does not hash model.json, model.npz"),
    ({"model.json": "0" * 64}, "does not hash model.npz"),
])
def test_manifest_files_must_be_inside_the_folder_and_cover_the_model(rng, tmp_path, files, message):
    df, y = _table(rng)
    save_model(ThresholdClassifier().fit(df, y), tmp_path / "m")
    (tmp_path / "m" / "notes.txt").write_text("x")
    _rewrite_manifest(tmp_path / "m", files=files)
    with pytest.raises(ValueError, match=message):
        load_model(tmp_path / "m")


def test_a_pickle_in_place_of_model_skops_is_a_one_line_refusal(rng, tmp_path):
    import pickle

    from pipeline.storage import file_sha256

    df, y = _table(rng)
    model = ThresholdClassifier().fit(df, y)
    save_model(model, tmp_path / "m")
    _as_format_3(tmp_path / "m", model)
    path = tmp_path / "m" / "model.skops"
    path.write_bytes(pickle.dumps({"not": "skops"}))
    _rewrite_manifest(tmp_path / "m", files={"model.skops": file_sha256(path)})
    with pytest.raises(ValueError, match=r"not a skops file \(a pickle\?\); refusing") as err:
        load_model(tmp_path / "m")
    assert "\n" not in str(err.value)
