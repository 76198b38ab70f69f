"""Scoring's fast paths give the answers of the plain ones: batched predictions, column-projected reads,
per-process caches, warm workers (issue 14, throughput). Speed itself is measured in bench/score.py."""

import os
import pickle

import numpy as np
import pandas as pd
import pytest

import pipeline.scoring as scoring
from pipeline.config import CONFIG_DIR, load_vehicle
from pipeline.engines import make_engine
from pipeline.feature_config import load_featurize_config, with_noise_densities
from pipeline.feature_table import featurize_run
from pipeline.scoring import DatasetSource, featurize_one, featurizer_columns, score_partition, score_runs
from test_score_e2e import _write_run
from test_score_fakes import FakeModel, FakeSource, featurizer

CONFIGS = (CONFIG_DIR / "features.yaml", CONFIG_DIR / "vehicles" / "mk3.yaml", CONFIG_DIR / "sensors.yaml")


class CountingModel(FakeModel):
    calls = 0

    def predict_proba(self, X):
        self.calls += 1
        return super().predict_proba(X)


def test_one_model_call_for_several_runs_gives_the_rows_of_one_call_per_run():
    source, model = FakeSource(n_runs=6), CountingModel()
    items = []
    for rid in ("r000", "r001", "r002", "r003", "r004", "r005"):  # r002 and r005: section S03, no reference
        df, meta = source.read_run(rid)
        ref_id = source.reference_id(meta)
        items.append((df, meta, source.read_reference(ref_id) if ref_id else None))
    batched = score_runs([featurize_one(df, meta, ref, featurizer()) for df, meta, ref in items], model)
    assert model.calls == 1
    for (df, meta, ref), got in zip(items, batched):
        want = score_partition(df, meta, ref, FakeModel(), None, featurizer())
        pd.testing.assert_frame_equal(got, want, check_exact=True)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from pipeline import ingestion

    root = tmp_path_factory.mktemp("paths")
    (root / "raw").mkdir()
    for i, (rid, scen, lvl, pi) in enumerate([("S01_ref", "constant_dry", 0, 0), ("S01_b", "constant_very_low", 3, 2)]):
        _write_run(root / "raw", rid, "S01", scen, lvl, pi, seed=i)
    ingestion.run(ingestion.load_ingest_config(), [root / "raw"], root / "ds")
    return root / "ds"


def test_reading_only_the_featurizer_columns_gives_the_same_features(dataset):
    fcfg = with_noise_densities(load_featurize_config(CONFIGS[0]), CONFIGS[2])
    vehicle = load_vehicle(CONFIGS[1])
    full = DatasetSource(dataset)
    cols = featurizer_columns(*CONFIGS, tabular=True)
    part = DatasetSource(dataset, columns=cols, cache_key="test")
    df_full, meta_full = full.read_run("S01_b")
    df_part, meta_part = part.read_run("S01_b")
    assert set(df_part.columns) < set(df_full.columns) and set(df_part.columns) <= set(cols)
    pd.testing.assert_frame_equal(df_part, df_full[list(df_part.columns)], check_exact=True)
    assert meta_part == meta_full
    assert part.reference_id(meta_part) == full.reference_id(meta_full) == "S01_ref"
    feats = [featurize_run(df, meta, *src.read_reference("S01_ref"), fcfg, vehicle)
             for src, df, meta in ((full, df_full, meta_full), (part, df_part, meta_part))]
    pd.testing.assert_frame_equal(feats[0].table, feats[1].table, check_exact=True)
    np.testing.assert_array_equal(feats[0].raw, feats[1].raw)


def test_a_process_reads_a_reference_once_across_pickled_tasks(dataset, monkeypatch):
    reads = []
    real = scoring.read_run_row  # every run file a DatasetSource reads (its catalogue row looked up once)
    monkeypatch.setattr(scoring, "read_run_row", lambda ds, row, **kw: reads.append(row["run_id"]) or real(ds, row, **kw))
    source = DatasetSource(dataset, columns=featurizer_columns(*CONFIGS), cache_key="once")
    for _ in range(3):  # as three tasks: each gets its own unpickled copy of the source
        pickle.loads(pickle.dumps(source)).read_reference("S01_ref")
    assert reads == ["S01_ref"]
    no_key = DatasetSource(dataset)
    for _ in range(2):
        pickle.loads(pickle.dumps(no_key)).read_reference("S01_ref")
    assert reads == ["S01_ref"] * 3  # without a cache key, nothing is kept beyond the instance


def test_a_cached_model_is_reloaded_when_its_folder_is_rewritten(tmp_path):
    from models.factory import make_model
    from pipeline.model_io import save_model

    X = pd.DataFrame({"sg_magnitude__bogie1_lateral_acc_m_s2": np.linspace(0.0, 1.0, 40)})
    y = np.repeat([0, 1, 2, 3], 10)
    save_model(make_model("gradient_boosting", random_state=0, max_iter=3).fit(X, y), tmp_path / "m")
    first = scoring.load_model_cached(str(tmp_path / "m"))
    assert scoring.load_model_cached(str(tmp_path / "m")) is first
    save_model(make_model("gradient_boosting", random_state=0, max_iter=5).fit(X, y), tmp_path / "m")
    second = scoring.load_model_cached(str(tmp_path / "m"))
    assert second is not first and second.model.max_iter == 5


_SETUP = []


def _remember(tag):
    _SETUP.append((tag, os.getpid()))


def _setup_seen(_):
    return os.getpid(), list(_SETUP)


@pytest.mark.parametrize("name, kwargs", [("local", {}), ("dask", {"processes": True})])
def test_setup_runs_once_in_every_worker_before_its_tasks(name, kwargs):
    with make_engine(name, n_workers=2, setup=_remember, setup_args=("warm",), **kwargs) as engine:
        seen = [r for _, r in engine.map_unordered(_setup_seen, list(range(6)))]
    for pid, setup in seen:
        assert pid != os.getpid()
        assert [tag for tag, p in setup if p == pid] == ["warm"]  # once in this worker, inherited runs aside


def test_a_run_aggregated_detector_flags_whole_runs_and_batching_does_not_mix_them():
    from models.ood import MahalanobisOOD, run_medians

    source = FakeSource(n_runs=6)
    items = []
    for rid in ("r000", "r001", "r002", "r003", "r004", "r005"):
        df, meta = source.read_run(rid)
        ref_id = source.reference_id(meta)
        items.append((df, meta, source.read_reference(ref_id) if ref_id else None))
    runs = [featurize_one(df, meta, ref, featurizer()) for df, meta, ref in items]
    X = np.concatenate([r.features[["rms__acc_m_s2"]].to_numpy(float) for r in runs])
    run_of = np.repeat(np.arange(len(runs)), [len(r.features) for r in runs])
    det = MahalanobisOOD.fit_cross(X, run_of, quantile=0.99, n_folds=3).with_aggregate("run")
    med = np.unique(run_medians(det.score(X), run_of))
    det.run_threshold = float(np.median(med))  # between the runs: some flagged, some not
    model = FakeModel()
    model.ood = det
    batched = score_runs(runs, model)
    flagged = [bool(t["ood"].iloc[0]) for t in batched]
    assert all(t["ood"].nunique() == 1 for t in batched) and 0 < sum(flagged) < len(runs)
    for (df, meta, ref), got in zip(items, batched):  # one run at a time: the same flags
        want = score_partition(df, meta, ref, model, None, featurizer())
        pd.testing.assert_frame_equal(got, want, check_exact=True)


def _fake_runs(metas=None):
    source = FakeSource(n_runs=6)
    runs = []
    for i, rid in enumerate(("r000", "r001", "r002", "r003", "r004", "r005")):  # r002, r005: no reference
        df, meta = source.read_run(rid)
        meta = {**meta, **((metas or {}).get(i, {}))}
        ref_id = source.reference_id(meta)
        runs.append(featurize_one(df, meta, source.read_reference(ref_id) if ref_id else None, featurizer()))
    return runs


@pytest.mark.parametrize("case", ["dated", "undated_and_dated", "seconds_and_microseconds", "map_matched", "empty_run"])
def test_one_table_per_partition_is_the_concatenation_of_the_tables_per_run(case):
    """score_table (what a partition writes) against pd.concat of score_runs' tables: values and dtypes
    (run_time's unit: a run without a time is NaT in ns, pandas' concat takes the finest unit)."""
    metas = {"dated": {},
             "undated_and_dated": {1: {"start_time_utc": None}, 4: {"start_time_utc": None}},
             "seconds_and_microseconds": {0: {"start_time_utc": pd.Timestamp("2026-11-02T06:00:00").as_unit("s")},
                                          3: {"start_time_utc": "2026-11-03T06:00:00.250Z"}},
             "map_matched": {}, "empty_run": {}}[case]
    runs = _fake_runs(metas)
    if case == "map_matched":  # a section per window, some blank (the run's own section then)
        runs[1].window_section = np.array(["S07", ""] * (len(runs[1].features) // 2), dtype=object)
    if case == "empty_run":
        runs[2].features = runs[2].features.iloc[:0]
    reports_a, reports_b = [{} for _ in runs], [{} for _ in runs]
    got = scoring.score_table(runs, FakeModel(), reports=reports_a)
    want = pd.concat(score_runs(runs, FakeModel(), reports=reports_b), ignore_index=True)
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert reports_a == reports_b
    assert list(got.columns) == scoring.WINDOW_COLUMNS and len(got) == sum(len(r.features) for r in runs)
    if case == "undated_and_dated":
        assert got["run_time"].isna().sum() == len(runs[1].features) + len(runs[4].features)
    assert scoring.score_table([], FakeModel()).columns.tolist() == scoring.WINDOW_COLUMNS


def test_a_reference_used_again_gives_the_features_of_a_fresh_copy(dataset):
    """featurize_run keeps a reference's bias-removed frame for the next run against the same frame:
    the features are those against a fresh copy of the reference (no kept state)."""
    from pipeline import feature_table

    fcfg = with_noise_densities(load_featurize_config(CONFIGS[0]), CONFIGS[2])
    vehicle = load_vehicle(CONFIGS[1])
    source = DatasetSource(dataset)
    ref_df, ref_meta = source.read_reference("S01_ref")
    run_df, run_meta = source.read_run("S01_b")
    first = featurize_run(run_df, run_meta, ref_df, ref_meta, fcfg, vehicle)
    assert any(df is ref_df for df, _, _ in feature_table._UNBIASED_REFERENCES)
    again = featurize_run(run_df, run_meta, ref_df, ref_meta, fcfg, vehicle)  # the kept frame
    fresh = featurize_run(run_df, run_meta, ref_df.copy(), dict(ref_meta), fcfg, vehicle)
    for got in (first, again):
        pd.testing.assert_frame_equal(got.table, fresh.table, check_exact=True)
        np.testing.assert_array_equal(got.raw, fresh.raw)
    assert len(feature_table._UNBIASED_REFERENCES) <= feature_table.REFERENCES_KEPT


def test_a_detector_without_table_columns_flags_the_same_without_the_table():
    """score_table passes the detector no window table when no table holds its consistency columns
    (a raw-window featurizer): the flags it gives with the table."""
    from models.ood import MahalanobisOOD
    from pipeline.window_scores import _ood_extra

    rng = np.random.default_rng(3)
    X, C = rng.standard_normal((200, 3)), rng.standard_normal((200, 2))
    det = MahalanobisOOD.fit(X[:150], X[150:], 0.9)
    det.extra, det.extra_columns = MahalanobisOOD.fit(C[:150], C[150:], 0.9), ("kbf_a", "kbf_b")
    without = [pd.DataFrame({"window_start_s": np.arange(100.0)}), pd.DataFrame({"window_start_s": np.arange(100.0)})]
    assert _ood_extra(det, without) is None
    np.testing.assert_array_equal(det.flag(X, extra=pd.concat(without, ignore_index=True))[1], det.flag(X)[1])
    with_cols = [pd.DataFrame({"kbf_a": C[:100, 0], "kbf_b": C[:100, 1]}),
                 pd.DataFrame({"kbf_a": C[100:, 0], "kbf_b": C[100:, 1]})]
    table = _ood_extra(det, with_cols)
    np.testing.assert_array_equal(table.to_numpy(), C)
    assert not np.array_equal(det.flag(X, extra=table)[1], det.flag(X)[1])  # the consistency part flags more
