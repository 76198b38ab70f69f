"""Scoring: the pure per-run core, section aggregation, outputs and resumability (fake stages)."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.sections import PROBA_COLUMNS, SectionAccumulator, aggregate_sections
from pipeline.partitions import plan_partitions
from pipeline.scoring import WINDOW_COLUMNS, ScoreConfig, load_score_config, score_partition
from test_score_fakes import FakeModel, FakeSource, featurizer, score_fake

CFG = ScoreConfig(bin_length_m=400.0, runs_per_partition=2)


def _score_one(run_id, model=None, source=None):
    source = source or FakeSource()
    df, meta = source.read_run(run_id)
    ref_id = source.reference_id(meta)
    ref = source.read_reference(ref_id) if ref_id else None
    return score_partition(df, meta, ref, model or FakeModel(), CFG, featurizer())


def test_score_partition_columns_probabilities_and_accuracy():
    w = _score_one("r000")
    assert list(w.columns) == WINDOW_COLUMNS
    assert len(w) == 8  # 40 s / 5 s windows (FakeSource duration)
    p = w[PROBA_COLUMNS].to_numpy()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(w["predicted_level"].to_numpy(), p.argmax(axis=1))
    np.testing.assert_allclose(w["confidence"], p.max(axis=1), rtol=0, atol=0)
    assert w["has_reference"].all() and (w["reference_run_id"] == "ref-S01").all()
    # The fake model separates the levels of the fake data (RMS 1 + 0.5 level, 500 samples per window):
    # at least 7 of 8 windows right (a window straddling the patch edge may go either way).
    assert (w["predicted_level"].to_numpy() == w["label"].to_numpy()).sum() >= 7
    assert set(w["label"]) == {0, 1}  # r000: pass 0 over S01 -> patch level 1


def test_run_without_reference_is_scored_and_flagged():
    w = _score_one("r002")  # section S03 has no dry reference
    assert len(w) == 8
    assert not w["has_reference"].any()
    assert (w["reference_run_id"] == "").all()
    assert np.isfinite(w[PROBA_COLUMNS].to_numpy()).all()


def test_model_feature_schema_mismatch_is_a_clear_error():
    model = FakeModel(feature_columns=("sg_magnitude__bogie1_lateral_acc_m_s2",))
    with pytest.raises(ValueError, match=r"schema mismatch.*sg_magnitude__bogie1_lateral_acc_m_s2"):
        _score_one("r000", model=model)


def test_missing_channel_is_a_clear_error():
    source = FakeSource()
    df, meta = source.read_run("r001")
    with pytest.raises(ValueError, match=r"run r001: missing channel acc_m_s2"):
        score_partition(df.drop(columns="acc_m_s2"), meta, None, FakeModel(), CFG, featurizer())


def test_model_class_outside_levels_rejected():
    model = FakeModel()
    model.classes_ = np.array([0, 1, 2, 7])
    with pytest.raises(ValueError, match="class 7"):
        _score_one("r000", model=model)


def _hand_windows():
    # Two runs over section A, one over B; 100 m windows; bin length 200 m.
    rows = [
        # run, section, start_m, level probabilities (dry, wet, low, very_low), has_ref, time
        ("a1", "A", 0.0, (0.9, 0.1, 0.0, 0.0), True, "2026-11-01"),
        ("a1", "A", 100.0, (0.2, 0.8, 0.0, 0.0), True, "2026-11-01"),
        ("a2", "A", 0.0, (0.7, 0.3, 0.0, 0.0), False, "2026-11-03"),
        ("a2", "A", 200.0, (0.1, 0.0, 0.0, 0.9), False, "2026-11-03"),
        ("b1", "B", 50.0, (0.0, 0.0, 0.6, 0.4), True, None),
    ]
    p = np.array([r[3] for r in rows])
    df = pd.DataFrame({
        "run_id": [r[0] for r in rows], "section": [r[1] for r in rows],
        "window_start_m": [r[2] for r in rows], "window_end_m": [r[2] + 100.0 for r in rows],
        "predicted_level": p.argmax(axis=1).astype("int8"), "has_reference": [r[4] for r in rows],
        "run_time": pd.to_datetime([r[5] for r in rows]),
    })
    for j, c in enumerate(PROBA_COLUMNS):
        df[c] = p[:, j]
    return df


def test_sections_hand_computed():
    s = aggregate_sections(_hand_windows(), 200.0).set_index(["section", "bin_index"])
    a0 = s.loc[("A", 0)]  # centres 50, 150 (a1) and 50 (a2)
    # mean probabilities by hand: dry (0.9 + 0.2 + 0.7)/3 = 0.6, wet (0.1 + 0.8 + 0.3)/3 = 0.4
    assert a0["most_likely_label"] == "dry"
    assert a0["confidence"] == pytest.approx(0.6, abs=1e-12)
    assert a0["worst_label"] == "wet"          # a1's second window
    assert a0["passes"] == 2 and a0["n_windows"] == 3
    assert a0["reference_free_fraction"] == pytest.approx(1 / 3, abs=1e-12)
    assert a0["last_seen_run_id"] == "a2" and a0["last_seen"] == pd.Timestamp("2026-11-03")
    a1 = s.loc[("A", 1)]  # centre 250: a2 only
    assert a1["worst_label"] == "very_low" and a1["passes"] == 1 and a1["confidence"] == pytest.approx(0.9)
    b0 = s.loc[("B", 0)]
    assert b0["most_likely_label"] == "low" and b0["worst_label"] == "low"
    assert pd.isna(b0["last_seen"]) and b0["last_seen_run_id"] == "b1"
    assert s.loc[("A", 1), "bin_start_m"] == 200.0 and s.loc[("A", 1), "bin_end_m"] == 400.0


def test_sections_tie_goes_to_the_worse_level():
    w = _hand_windows().iloc[[0]].copy()
    w[PROBA_COLUMNS] = [[0.5, 0.0, 0.0, 0.5]]
    s = aggregate_sections(w, 200.0)
    assert s["most_likely_label"].iloc[0] == "very_low" and s["confidence"].iloc[0] == 0.5


def test_sections_incremental_equals_one_shot():
    # Two routes: all windows at once against run-by-run partials reduced at the end.
    source = FakeSource(n_runs=6)
    windows = pd.concat([_score_one(f"r{i:03d}", source=source) for i in range(6)], ignore_index=True)
    one = aggregate_sections(windows, 400.0)
    acc = SectionAccumulator(400.0)
    for _, g in windows.groupby("run_id", sort=False):
        acc.add(g)
    inc = acc.result()
    pd.testing.assert_frame_equal(one, inc, check_exact=False, rtol=1e-12, atol=1e-12)
    assert one["passes"].max() == 2  # 6 runs over 3 sections


def test_plan_partitions_sorted_by_section():
    parts = plan_partitions(FakeSource(n_runs=7).catalogue(), 3)
    flat = [r for p in parts for r in p]
    assert flat == ["r000", "r003", "r006", "r001", "r004", "r002", "r005"]
    assert [len(p) for p in parts] == [3, 3, 1]


def test_run_outputs_summary_and_resume_in_process(tmp_path):
    res = score_fake(tmp_path / "a", "serial", n_runs=6)
    s = res.summary
    assert s["runs"] == 6 and s["windows"] == 48 and s["partitions"] == 6
    # track length: 6 runs x (40 s - 0.01 s) x 200/3.6 m/s
    assert s["track_km"] == pytest.approx(6 * 39.99 * 200 / 3.6 / 1000, rel=1e-12)
    assert s["runs_without_reference"] == ["r002", "r005"]
    w = pd.read_parquet(res.windows_path)
    assert list(w.columns) == WINDOW_COLUMNS and len(w) == 48
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["windows"] == 48
    # Remove two finished partitions and the final outputs: a rerun redoes only those.
    for i in (1, 4):
        (tmp_path / "a" / "work" / f"part-{i:05d}.parquet").unlink()
    (tmp_path / "a" / "windows.parquet").unlink()
    res2 = score_fake(tmp_path / "a", "serial", n_runs=6, report=False)
    assert res2.summary["partitions_resumed"] == 4
    pd.testing.assert_frame_equal(pd.read_parquet(res2.windows_path), w)
    # A different fleet in the same work folder is refused, unless --restart.
    with pytest.raises(ValueError, match="different scoring run"):
        score_fake(tmp_path / "a", "serial", n_runs=5, report=False)
    assert score_fake(tmp_path / "a", "serial", n_runs=5, restart=True, report=False).summary["runs"] == 5


def test_score_config_file_loads_and_rejects_unknown_keys(tmp_path):
    cfg = load_score_config()
    assert cfg.engine in ("local", "dask") and cfg.bin_length_m > 0
    bad = tmp_path / "score.yaml"
    bad.write_text("bin_length_m: 100.0\nbin_lenght_m: 5\n")
    with pytest.raises(ValueError, match=r"score\.yaml.*bin_lenght_m"):
        load_score_config(bad)
    bad.write_text("bin_length_m: -1.0\n")
    with pytest.raises(ValueError, match="bin_length_m must be positive"):
        load_score_config(bad)


class _VersionedSource(FakeSource):
    """The fake fleet with a content hash per run, as an ingested catalogue has."""

    def __init__(self, changed: str | None = None, **kw):
        super().__init__(**kw)
        self.changed = changed

    def catalogue(self):
        cat = super().catalogue()
        cat["content_sha256"] = [("new-" if rid == self.changed else "old-") + rid for rid in cat["run_id"]]
        return cat


def test_a_new_version_of_a_run_is_not_resumed_from_the_old_ones_partitions(tmp_path):
    # a new version keeps its run_id (issue 13 item 1), so the run_ids alone no longer say the data changed
    from pipeline.stages.score import run

    cfg = ScoreConfig(bin_length_m=400.0, runs_per_partition=2)
    run(cfg, _VersionedSource(n_runs=4), FakeModel(), tmp_path / "out", featurizer(), model_id="fake", report=False)
    with pytest.raises(ValueError, match="work folder of a different scoring run"):
        run(cfg, _VersionedSource(changed="r002", n_runs=4), FakeModel(), tmp_path / "out", featurizer(),
            model_id="fake", report=False)
    # the same data resumes
    run(cfg, _VersionedSource(n_runs=4), FakeModel(), tmp_path / "out", featurizer(), model_id="fake", report=False)


def test_a_run_without_the_sensors_of_some_inputs_is_flagged():
    """A logger without the wheelset sensors leaves the KBF columns NaN: the model scores, the summary says so."""
    from pipeline.partitions import format_summary
    from pipeline.scoring import missing_inputs

    def featurize_without_kbf(run_df, run_meta, ref_df, ref_meta):
        table, raw = featurizer()(run_df, run_meta, ref_df, ref_meta)
        return table.assign(kbf_M_rms__ws1_Nm=np.nan), raw

    source = FakeSource()
    df, meta = source.read_run("r002")  # section S03: no reference, so sg_ratio__acc is NaN by design
    model = FakeModel(feature_columns=("rms__acc_m_s2", "kbf_M_rms__ws1_Nm", "sg_ratio__acc"))
    report = {}
    w = score_partition(df, meta, None, model, CFG, featurize_without_kbf, report=report)
    assert len(w) == 8 and report["missing_inputs"] == ["kbf_M_rms__ws1_Nm"]  # the reference column is not counted
    X = pd.DataFrame({"a": [1.0, np.nan], "b": [np.nan, np.nan], "sg_x": [np.nan, np.nan]})
    assert missing_inputs(X, has_reference=True) == ["b", "sg_x"]
    assert missing_inputs(X, has_reference=False) == ["b"]
    assert missing_inputs(np.zeros((2, 3)), has_reference=True) == []  # raw windows
    summary = {"runs": 1, "windows": 8, "track_km": 2.2, "sections": 1, "bins": 6, "windows_by_level": {},
               "runs_without_reference": ["r002"], "runs_with_missing_inputs": {"r002": report["missing_inputs"]}}
    text = format_summary(summary)
    assert "FLAG: 1 run(s) lack the sensors for some model inputs" in text and "kbf_M_rms__ws1_Nm" in text
