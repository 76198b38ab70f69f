"""Event labels for fleet data: time and distance ranges, validity dates, conflicts, validation."""

import numpy as np
import pandas as pd
import pytest

from pipeline.events import apply_events, label_windows, read_events, validate_events


def _windows():
    # run a1 over S01 (two 5 s / 100 m windows), run b1 over S01 a week later, run c1 over S02.
    return pd.DataFrame({
        "run_id": ["a1", "a1", "b1", "b1", "c1"],
        "section": ["S01", "S01", "S01", "S01", "S02"],
        "window_start_s": [0.0, 5.0, 0.0, 5.0, 0.0], "window_end_s": [5.0, 10.0, 5.0, 10.0, 5.0],
        "window_start_m": [0.0, 100.0, 0.0, 100.0, 0.0], "window_end_m": [100.0, 200.0, 100.0, 200.0, 100.0],
    })


def test_time_range_of_one_run():
    ev = validate_events(pd.DataFrame({"run_id": ["a1"], "start_s": [4.0], "end_s": [20.0], "level": ["low"]}))
    level, frac = label_windows(_windows(), ev)
    # window 0-5 s: 1 s of 5 covered (0.2); window 5-10 s fully covered; b1, c1 untouched
    np.testing.assert_allclose(frac, [0.2, 1.0, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(level, [2.0, 2.0, np.nan, np.nan, np.nan])


def test_section_distance_range_with_validity_dates():
    ev = validate_events(pd.DataFrame({"section": ["S01"], "start_m": [150.0], "end_m": [400.0], "level": [3],
                                       "valid_from": ["2026-11-05"], "valid_to": ["2026-11-30"]}))
    dates = pd.Series(pd.to_datetime(["2026-11-01", "2026-11-01", "2026-11-08", "2026-11-08", "2026-11-08"]))
    level, frac = label_windows(_windows(), ev, run_dates=dates)
    np.testing.assert_allclose(frac, [0.0, 0.0, 0.0, 0.5, 0.0], rtol=0, atol=1e-12)  # only b1 is in the dates
    assert level[3] == 3 and np.isnan(level[:3]).all()


def test_largest_cover_wins_and_ties_go_to_the_worse_level():
    ev = validate_events(pd.DataFrame({
        "run_id": ["a1", "a1", "a1"], "start_s": [0.0, 2.0, 5.0], "end_s": [2.0, 5.0, 7.5],
        "level": ["wet", "dry", "very_low"]}))
    w = _windows()
    level, frac = label_windows(w, ev)
    assert level[0] == 0 and frac[0] == pytest.approx(0.6)   # dry covers 3 s of 5, wet 2 s
    ev2 = validate_events(pd.DataFrame({"run_id": ["a1", "a1"], "start_s": [5.0, 7.5], "end_s": [7.5, 10.0],
                                        "level": ["very_low", "wet"]}))
    level2, frac2 = label_windows(w, ev2)
    assert level2[1] == 3 and frac2[1] == pytest.approx(0.5)  # tie 2.5 s / 2.5 s -> very low


def test_apply_events_keeps_channel_map_labels_unless_override():
    w = _windows().assign(label=[0.0, np.nan, np.nan, np.nan, np.nan], label_fraction=[1.0, 0, 0, 0, 0])
    ev = validate_events(pd.DataFrame({"run_id": ["a1"], "start_s": [0.0], "end_s": [10.0], "level": ["wet"]}))
    out = apply_events(w, ev)
    np.testing.assert_array_equal(out["label"].to_numpy(), [0.0, 1.0, np.nan, np.nan, np.nan])
    assert apply_events(w, ev, override=True)["label"].iloc[0] == 1.0


@pytest.mark.parametrize("frame, message", [
    ({"run_id": ["a1"], "start_s": [0.0], "end_s": [1.0], "level": ["slippery"]}, r"row 1, column level: unknown"),
    ({"run_id": ["a1"], "section": ["S01"], "start_m": [0.0], "end_m": [1.0], "level": [1]}, "exactly one of run_id"),
    ({"section": ["S01"], "start_s": [0.0], "end_s": [1.0], "level": [1]}, "time ranges need a run_id"),
    ({"run_id": ["a1"], "start_m": [5.0], "end_m": [1.0], "level": [1]}, "end_m must both be numbers with end > start"),
    ({"run_id": ["a1"], "start_m": [0.0], "end_m": [1.0], "level": [1], "colour": ["red"]}, "unknown column"),
])
def test_bad_events_name_row_and_problem(frame, message):
    with pytest.raises(ValueError, match=message):
        validate_events(pd.DataFrame(frame), source="ev.csv")


def test_read_events_csv(tmp_path):
    p = tmp_path / "events.csv"
    p.write_text("section,start_m,end_m,level,valid_from\nS01,0,50,very low,2026-11-01\n")
    ev = read_events(p)
    assert ev["level"].tolist() == [3] and ev["section"].tolist() == ["S01"]
    with pytest.raises(FileNotFoundError, match="events file"):
        read_events(tmp_path / "nope.csv")
