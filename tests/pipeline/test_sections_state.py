"""The current state of a bin (sections.parquet) and its timeline: window, decay, stale bins, vehicles.

Reference values are computed by hand from the definitions in pipeline/sections.py's
docstring: weight w = 2 ** (-age_h / half_life_h), mean_p = sum(w p) / sum(w).
"""

import numpy as np
import pandas as pd
import pytest

from pipeline.sections import PROBA_COLUMNS, SectionAccumulator, aggregate_sections, latest_run_time

DRY = (0.8, 0.2, 0.0, 0.0)
VERY_LOW = (0.05, 0.05, 0.1, 0.8)
NOW = pd.Timestamp("2026-12-16T12:00:00")


def _passes(specs, section="S1", n_windows=4, window_m=100.0):
    """Windows of one pass per spec (run_id, vehicle, start time, probabilities), bins of 200 m: 2 per pass."""
    frames = []
    for run_id, vehicle, when, p in specs:
        p = np.tile(np.asarray(p, float), (n_windows, 1))
        df = pd.DataFrame({
            "run_id": run_id, "vehicle": vehicle, "section": section,
            "window_start_m": np.arange(n_windows) * window_m, "window_end_m": np.arange(1, n_windows + 1) * window_m,
            "predicted_level": p.argmax(axis=1).astype("int8"), "has_reference": True,
            "run_time": pd.Timestamp(when),
        })
        for j, c in enumerate(PROBA_COLUMNS):
            df[c] = p[:, j]
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


STATE = {"state_window_h": 6.0, "state_half_life_h": 2.0, "timeline_period_h": 24.0}


def _goal_fleet():
    # Ten dry passes last week (one a day at 08:00 and 18:00 from Dec 5, two vehicles), one
    # very-low pass one hour before NOW.
    dry = [(f"dry{i:02d}", f"v{i % 2}", pd.Timestamp("2026-12-05T08:00") + pd.Timedelta(hours=10 * (i % 2))
            + pd.Timedelta(days=i // 2), DRY) for i in range(10)]
    return _passes(dry + [("wet_now", "v7", NOW - pd.Timedelta(hours=1), VERY_LOW)])


def test_goal_very_low_now_and_dry_in_last_weeks_view():
    w = _goal_fleet()
    now = aggregate_sections(w, 200.0, as_of=NOW, **STATE)
    assert (now["most_likely_label"] == "very_low").all() and not now["stale"].any()
    assert np.allclose(now["confidence"], 0.8, rtol=0, atol=1e-12)  # one recent pass: its own probability
    assert (now["passes"] == 1).all() and (now["vehicles"] == 1).all() and (now["passes_total"] == 11).all()
    assert (now["last_label"] == "very_low").all() and (now["last_seen"] == NOW - pd.Timedelta(hours=1)).all()
    # Last week's view: the state as of the last dry pass; the later very-low pass is left out.
    last_week = pd.Timestamp("2026-12-09T18:00")
    then = aggregate_sections(w, 200.0, as_of=last_week, **STATE)
    assert (then["most_likely_label"] == "dry").all() and (then["passes_total"] == 10).all()
    # The per-day timeline: dry on each day of last week, very low today.
    acc = SectionAccumulator(200.0, as_of=NOW, **STATE)
    acc.add(w)
    tl = acc.timeline()
    by_day = tl.groupby("period_start")["most_likely_label"].agg(set)
    assert by_day[pd.Timestamp("2026-12-16")] == {"very_low"}
    assert all(by_day[pd.Timestamp(f"2026-12-{d:02d}")] == {"dry"} for d in range(5, 10))
    assert tl.loc[tl["period_start"] == pd.Timestamp("2026-12-05"), "passes"].tolist() == [2, 2]
    assert (tl["period_end"] - tl["period_start"] == pd.Timedelta(hours=24)).all()


def test_plain_mean_of_old_sections_table_would_say_dry():
    # The table before issue 14 (no window, no decay): ten dry passes outvote the recent very-low one.
    s = aggregate_sections(_goal_fleet(), 200.0, as_of=NOW, state_window_h=None, state_half_life_h=None)
    assert (s["most_likely_label"] == "dry").all()
    # by hand: dry (10 * 0.8 + 0.05) / 11
    assert s["confidence"].iloc[0] == pytest.approx((10 * 0.8 + 0.05) / 11, abs=1e-12)


def test_decay_weights_by_hand():
    # Ages 0 h and 2 h with a 2 h half-life: weights 1 and 1/2.
    w = _passes([("a", "v1", NOW, (1.0, 0.0, 0.0, 0.0)), ("b", "v2", NOW - pd.Timedelta(hours=2), (0.0, 0.0, 0.0, 1.0))])
    s = aggregate_sections(w, 200.0, as_of=NOW, **STATE)
    assert s["mean_proba_dry"].iloc[0] == pytest.approx(1 / 1.5, abs=1e-12)
    assert s["mean_proba_very_low"].iloc[0] == pytest.approx(0.5 / 1.5, abs=1e-12)
    assert s["most_likely_label"].iloc[0] == "dry" and s["worst_label"].iloc[0] == "very_low"
    assert s["vehicles"].iloc[0] == 2 and s["passes"].iloc[0] == 2


def test_window_drops_older_passes_and_stale_bins_show_the_last_pass():
    w = _passes([("new", "v1", NOW - pd.Timedelta(hours=1), VERY_LOW), ("old", "v1", NOW - pd.Timedelta(hours=7), DRY)])
    s = aggregate_sections(w, 200.0, as_of=NOW, **STATE)
    assert np.allclose(s["mean_proba_very_low"], 0.8, rtol=0, atol=1e-12)  # the 7 h old pass is outside the 6 h window
    assert (s["passes"] == 1).all() and (s["passes_total"] == 2).all()
    # A bin seen only three days ago: stale, with that pass's level and probabilities.
    old = _passes([("x", "v3", NOW - pd.Timedelta(days=3), (0.1, 0.6, 0.3, 0.0))], section="S2")
    s2 = aggregate_sections(old, 200.0, as_of=NOW, **STATE)
    assert s2["stale"].all() and (s2["passes"] == 0).all() and (s2["vehicles"] == 0).all()
    assert (s2["most_likely_label"] == "wet").all() and np.allclose(s2["confidence"], 0.6, rtol=0, atol=1e-12)
    assert (s2["last_label"] == "wet").all() and (s2["worst_label"] == "wet").all()


def test_vehicles_counted_once_across_partitions():
    runs = [("r1", "v1", NOW - pd.Timedelta(hours=1), DRY), ("r2", "v1", NOW - pd.Timedelta(hours=2), DRY),
            ("r3", "v2", NOW - pd.Timedelta(hours=3), DRY)]
    acc = SectionAccumulator(200.0, as_of=NOW, **STATE)
    for spec in runs:  # one run per partition
        acc.add(_passes([spec]))
    s = acc.result()
    assert (s["passes"] == 3).all() and (s["vehicles"] == 2).all()


def test_incremental_equals_one_shot_with_ageing():
    # Two routes: the whole table at once against one run per add(), forcing the 64-partial compaction.
    rng = np.random.default_rng(3)
    specs = []
    for i in range(70):
        p = rng.dirichlet(np.ones(4))
        specs.append((f"r{i:03d}", f"v{i % 5}", NOW - pd.Timedelta(minutes=int(rng.integers(0, 3 * 24 * 60))), p))
    w = _passes(specs)
    one = SectionAccumulator(200.0, as_of=NOW, **STATE)
    one.add(w)
    inc = SectionAccumulator(200.0, as_of=NOW, **STATE)
    for _, g in w.groupby("run_id", sort=True):
        inc.add(g)
    pd.testing.assert_frame_equal(one.result(), inc.result(), check_exact=False, rtol=1e-12, atol=1e-12)
    pd.testing.assert_frame_equal(one.timeline(), inc.timeline(), check_exact=False, rtol=1e-12, atol=1e-12)
    assert one.result()["passes"].between(1, 69).all()


def test_undated_runs_count_as_recent_and_latest_run_time():
    w = _passes([("u", "v1", None, VERY_LOW), ("d", "v1", NOW - pd.Timedelta(hours=30), DRY)])
    s = aggregate_sections(w, 200.0, as_of=NOW, **STATE)
    assert (s["most_likely_label"] == "very_low").all() and (s["passes"] == 1).all()
    acc = SectionAccumulator(200.0, as_of=NOW, **STATE)
    acc.add(w)
    assert set(acc.timeline()["passes"]) == {1}  # the undated run has no period
    rows = [{"date": None}, {"start_time_utc": "2026-12-16T10:00:00+01:00"}, {"date": "2026-12-15"}]
    assert latest_run_time(rows) == pd.Timestamp("2026-12-16T09:00:00")
    assert latest_run_time([{"date": None}]) is pd.NaT


def test_bad_state_settings_rejected():
    from pipeline.scoring import ScoreConfig

    with pytest.raises(ValueError, match="state_half_life_h"):
        SectionAccumulator(200.0, state_half_life_h=0.0)
    with pytest.raises(ValueError, match="state_window_h"):
        ScoreConfig(state_window_h=-1.0)
    with pytest.raises(ValueError, match="underflow"):
        ScoreConfig(state_window_h=5000.0, state_half_life_h=1.0)


def test_other_state_settings_and_as_of_reuse_the_finished_partitions(tmp_path):
    # The partition files do not depend on the state settings or --as-of: a second call with
    # others resumes every partition and only re-reduces (two routes to one sections table).
    from dataclasses import replace

    from pipeline.engines import SerialEngine
    from pipeline.scoring import ScoreConfig
    from pipeline.stages.score import run
    from test_score_fakes import FakeModel, FakeSource, featurizer

    cfg = ScoreConfig(bin_length_m=400.0, runs_per_partition=2)
    first = run(cfg, FakeSource(n_runs=6), FakeModel(), tmp_path / "o", featurizer(), engine=SerialEngine(),
                model_id="fake", report=False)
    plain = replace(cfg, state_window_h=None, state_half_life_h=None)
    again = run(plain, FakeSource(n_runs=6), FakeModel(), tmp_path / "o", featurizer(), engine=SerialEngine(),
                model_id="fake", report=False, as_of=pd.Timestamp("2026-11-04T06:00"))
    assert again.summary["partitions_resumed"] == again.summary["partitions"] == 3
    assert first.summary["as_of"] == "2026-11-06T06:00:00" and again.summary["as_of"] == "2026-11-04T06:00:00"
    windows = pd.read_parquet(tmp_path / "o" / "windows.parquet")
    direct = aggregate_sections(windows, 400.0, as_of=pd.Timestamp("2026-11-04T06:00"), state_window_h=None,
                                state_half_life_h=None)
    pd.testing.assert_frame_equal(again.sections, direct)
    # r000 (S01, Nov 1) .. r005 (S03, Nov 6): r004 (S02) and r005 (S03) are after as_of
    total = again.sections.groupby("section")["passes_total"].max().to_dict()
    assert total == {"S01": 2, "S02": 1, "S03": 1}
    assert first.sections.groupby("section")["passes_total"].max().to_dict() == {"S01": 2, "S02": 2, "S03": 2}
