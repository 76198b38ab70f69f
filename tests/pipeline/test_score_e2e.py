"""`adhesion score` end to end on the real stages: ingest, featurize, a saved model, the CLI.

Small synthetic simulator-format runs (30 s, 100 Hz) over two sections; section S09
has no dry reference. The model is a real gradient-boosting classifier saved with
``pipeline.model_io``; the featurizer is ``pipeline.feature_table.featurize_run``.
"""

import json

import numpy as np
import pandas as pd
import pytest

FS = 100.0
SPEED = 200 / 3.6
CHANNELS = ("bogie1_lateral_acc_m_s2", "bogie1_yaw_rate_rad_s", "ws1_yaw_rate_rad_s", "ws1_lateral_disp_m",
            "body_lateral_acc_m_s2")


def _write_run(path, run_id, section, scenario, level, pass_index, seed, duration_s=30.0):
    from pipeline.storage import write_parquet_atomic

    rng = np.random.default_rng(seed)
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    df = pd.DataFrame({"time_s": t, "distance_m": SPEED * t, "speed_m_s": SPEED})
    track = np.random.default_rng(int(section[1:])).standard_normal(n)  # same track per section
    for k, ch in enumerate(CHANNELS):
        df[ch] = (1.0 + 0.4 * level) * (track + 0.3 * rng.standard_normal(n)) * 10.0 ** -k
    df["adhesion_level"] = np.int8(level)
    meta = {"run_id": run_id, "source": "sim", "vehicle": "mk3", "section": section, "scenario": scenario,
            "pass_index": pass_index, "speed_m_s": SPEED, "speed_kmh": 200.0, "irregularity_scale": 1.0,
            "duration_s": duration_s, "sample_rate_Hz": FS, "track_seed": 1, "noise_seed": seed}
    write_parquet_atomic(df, path / f"{run_id}.parquet", metadata=meta)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    from pipeline import ingestion as ingest

    root = tmp_path_factory.mktemp("fleet")
    raw = root / "raw"
    raw.mkdir()
    runs = [("S01_ref", "S01", "constant_dry", 0, 0), ("S01_a", "S01", "constant_dry", 0, 1),
            ("S01_b", "S01", "constant_very_low", 3, 2), ("S09_a", "S09", "constant_very_low", 3, 1)]
    for i, (rid, sec, scen, lvl, pi) in enumerate(runs):
        _write_run(raw, rid, sec, scen, lvl, pi, seed=i)
    ingest.run(ingest.load_ingest_config(), [raw], root / "ds")
    return root


def _fit_model(fleet):
    from models.factory import make_model
    from pipeline import feature_config, feature_table, training
    from pipeline.config import load_vehicle
    from pipeline.model_io import save_model

    from pipeline.config import CONFIG_DIR

    fcfg = feature_config.with_noise_densities(feature_config.load_featurize_config(), CONFIG_DIR / "sensors.yaml")
    table = feature_table.featurize_dataset(fcfg, fleet / "ds", load_vehicle()).table
    cols = [c for c in training.feature_columns(table, training.TrainConfig()) if table[c].notna().all()]
    model = make_model("gradient_boosting", random_state=0, max_iter=20)
    model.fit(table[cols], table["label"].astype(int))
    save_model(model, fleet / "model")
    return cols


def test_cli_scores_dataset_and_flags_run_without_reference(fleet, capsys):
    from pipeline.cli import main

    cols = _fit_model(fleet)
    out = fleet / "out"
    rc = main(["score", "--dataset", str(fleet / "ds"), "--model", str(fleet / "model"), "--out", str(out),
               "--workers", "1"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    w = pd.read_parquet(out / "windows.parquet")
    assert sorted(w["run_id"].unique()) == ["S01_a", "S01_b", "S01_ref", "S09_a"]
    no_ref = w.groupby("run_id")["has_reference"].any()
    assert not no_ref["S09_a"] and no_ref["S01_b"]
    assert "FLAG: 1 run(s) scored without a dry reference" in captured.out and "S09_a" in captured.out
    np.testing.assert_allclose(w.filter(like="proba_").sum(axis=1), 1.0, rtol=0, atol=1e-9)
    s = pd.read_parquet(out / "sections.parquet")
    assert set(s["section"]) == {"S01", "S09"}
    assert json.loads((out / "summary.json").read_text())["runs"] == 4
    assert (out / "report.html").exists()
    assert cols  # the model was fitted on named feature columns


def test_cli_schema_mismatch_and_missing_dataset_are_one_line_errors(fleet, capsys, tmp_path):
    from pipeline.cli import main

    if not (fleet / "model").exists():
        _fit_model(fleet)
    manifest = json.loads((fleet / "model" / "manifest.json").read_text())
    bad = tmp_path / "bad_model"
    import shutil

    shutil.copytree(fleet / "model", bad)
    # the manifest records the columns once, at the top level; the input contract reads them from there
    manifest["feature_columns"] = manifest["feature_columns"] + ["sg_magnitude__not_a_channel"]
    (bad / "manifest.json").write_text(json.dumps(manifest))
    rc = main(["score", "--dataset", str(fleet / "ds"), "--model", str(bad), "--out", str(tmp_path / "o"),
               "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 1 and "sg_magnitude__not_a_channel" in err and len(err.strip().splitlines()) == 1
    rc = main(["score", "--dataset", str(tmp_path / "nope"), "--model", str(bad), "--out", str(tmp_path / "o2")])
    assert rc == 1 and "no catalogue.parquet" in capsys.readouterr().err


def test_cli_runs_too_short_for_one_window_end_with_a_clear_error(fleet, capsys, tmp_path):
    """Three 3 s runs and a 5 s window: not 'scored 3 runs, 0 windows' with exit 0."""
    from pipeline import ingestion as ingest
    from pipeline.cli import main

    if not (fleet / "model").exists():
        _fit_model(fleet)
    raw = tmp_path / "raw"
    raw.mkdir()
    for i, rid in enumerate(("short_a", "short_b", "short_c")):
        _write_run(raw, rid, "S01", "constant_dry", 0, i, seed=10 + i, duration_s=3.0)
    ingest.run(ingest.load_ingest_config(), [raw], tmp_path / "ds")
    rc = main(["score", "--dataset", str(tmp_path / "ds"), "--model", str(fleet / "model"), "--out",
               str(tmp_path / "o"), "--workers", "1"])
    captured = capsys.readouterr()
    assert rc == 1 and "scored 3 runs" not in captured.out
    assert "nothing scored: 3 run(s), 0 windows; every run is shorter than one 5 s feature window" in captured.err
    assert "longest: short_" in captured.err and "3.00 s" in captured.err


def test_one_worker_scores_on_one_native_thread(fleet, tmp_path, monkeypatch):
    # --workers 1 scores in this process; like each local worker it keeps BLAS to one thread (a second one only
    # spun: the same wall time at about twice the CPU-s), and the limit ends with the call
    from threadpoolctl import threadpool_info

    import pipeline.stages.score as stage
    from pipeline.cli import main

    if not (fleet / "model").exists():
        _fit_model(fleet)
    seen = []
    real_run = stage.run

    def spy(*a, **k):
        seen.append({i["internal_api"]: i["num_threads"] for i in threadpool_info()})
        return real_run(*a, **k)

    monkeypatch.setattr(stage, "run", spy)
    before = {i["internal_api"]: i["num_threads"] for i in threadpool_info()}
    rc = main(["score", "--dataset", str(fleet / "ds"), "--model", str(fleet / "model"), "--out", str(tmp_path / "o"),
               "--workers", "1", "--no-report"])
    assert rc == 0 and len(seen) == 1
    assert seen[0] and all(n == 1 for n in seen[0].values())
    assert {i["internal_api"]: i["num_threads"] for i in threadpool_info()} == before
