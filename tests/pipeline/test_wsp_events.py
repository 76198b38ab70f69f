"""WSP braking telemetry -> events rows: bands, episodes, positions, and the events round trip.

The fixture is generated here (seeded; no copied data): 10 Hz samples of two vehicles on
the synthetic network of test_positions.py, with 4 m GNSS noise, braking episodes of known
peak utilised adhesion at known chainages.
"""

import numpy as np
import pandas as pd
import pytest

from features.mapmatch import lat_lon_deg
from pipeline.events import apply_events, read_events
from pipeline.wsp_events import WspConfig, episodes, load_wsp_config, read_telemetry, to_events
from test_positions import LAT0, LON0, _network, _table

# vehicle, line, start chainage [m], speed [m/s], duration [s], peak utilised adhesion [-], start time
EPISODES = [("v1", "ML", 3000.0, 30.0, 6.0, 0.07, "2026-11-03T07:10:00Z"),     # low on S02
            ("v1", "BR", 3500.0, 25.0, 4.0, 0.035, "2026-11-03T07:40:00Z"),    # very low on B01
            ("v2", "ML", 1000.0, 40.0, 3.0, 0.18, "2026-11-04T17:00:00Z"),     # dry on S01 (a WSP false trigger)
            ("v2", "ML", 5000.0, 40.0, 3.0, 0.11, "2026-11-04T17:20:00Z")]     # wet on S03


def _telemetry(net, seed=5, off_line=True):
    rng = np.random.default_rng(seed)
    frames = []
    for vehicle, line, c0, v, dur, peak, when in EPISODES:
        x, y, cl0 = net[line]
        t = np.arange(-2.0, dur + 2.0, 0.1)  # 2 s of inactive samples either side
        s = c0 + v * t
        px, py = np.interp(s, cl0 + 2.0 * np.arange(len(x)), x), np.interp(s, cl0 + 2.0 * np.arange(len(x)), y)
        lat, lon = lat_lon_deg(px + 4.0 * rng.standard_normal(len(t)), py + 4.0 * rng.standard_normal(len(t)), LAT0, LON0)
        active = (t >= 0) & (t < dur)
        util = np.where(active, peak * (0.6 + 0.4 * np.sin(np.pi * np.clip(t / dur, 0, 1))), 0.02)
        frames.append(pd.DataFrame({
            "vehicle": vehicle, "time_utc": pd.Timestamp(when) + pd.to_timedelta(t, unit="s"), "wsp_active": active,
            "axle1_utilised_adhesion": util, "axle2_utilised_adhesion": 0.9 * util,  # the leading axle uses most
            "gnss_lat_deg": lat, "gnss_lon_deg": lon, "speed_m_s": v}))
    if off_line:  # an episode 2 km away from every line
        lat, lon = lat_lon_deg(np.full(20, 1000.0), np.full(20, 2000.0), LAT0, LON0)
        frames.append(pd.DataFrame({"vehicle": "v3", "time_utc": pd.Timestamp("2026-11-05T09:00Z")
                                    + pd.to_timedelta(np.arange(20) * 0.1, unit="s"), "wsp_active": True,
                                    "axle1_utilised_adhesion": 0.04, "gnss_lat_deg": lat, "gnss_lon_deg": lon}))
    return pd.concat(frames, ignore_index=True)


def test_bands_by_hand():
    cfg = load_wsp_config()  # configs/wsp_events.yaml
    assert cfg.level_of(np.array([0.2, 0.15, 0.1499, 0.09, 0.05, 0.0499, 0.01])).tolist() == [0, 0, 1, 1, 2, 3, 3]
    with pytest.raises(ValueError, match="decreasing"):
        WspConfig(bands={"dry": 0.05, "wet": 0.09, "low": 0.01})


def test_episodes_and_events_from_generated_telemetry(tmp_path):
    net = _network()
    path = tmp_path / "wsp.csv"
    _telemetry(net).to_csv(path, index=False)
    tel = read_telemetry(path)
    ep = episodes(tel, load_wsp_config())
    assert len(ep) == 5 and ep["n_samples"].tolist()[:2] == [60, 40]
    assert ep["max_utilised_adhesion"].iloc[0] == pytest.approx(0.07, abs=1e-3)  # the sine's peak, axle 1
    events, counts = to_events(tel, _table(net), load_wsp_config())
    assert counts == {"episodes": 5, "off_line": 1, "outside_sections": 0, "events": 4}
    by = events.set_index("section")
    assert by.loc["S02", "level"] == "low" and by.loc["B01", "level"] == "very_low"
    assert by.loc["S01", "level"] == "dry" and by.loc["S03", "level"] == "wet"
    # S02: 30 m/s for 6 s from chainage 3000 m, so about 3000-3180 m, widened to >= 200 m; 4 m noise.
    assert by.loc["S02", "start_m"] == pytest.approx(2990.0, abs=15.0) and by.loc["S02", "end_m"] == pytest.approx(3190.0, abs=15.0)
    assert by.loc["S02", "valid_from"] == "2026-11-03" == by.loc["S02", "valid_to"]
    # The round trip: the events file reads back and labels windows of a run over S02 that day.
    out = tmp_path / "events.csv"
    events.to_csv(out, index=False)
    ev = read_events(out)
    windows = pd.DataFrame({"run_id": "g1", "section": "S02", "window_start_s": [0.0, 5.0, 10.0],
                            "window_end_s": [5.0, 10.0, 15.0], "window_start_m": [2950.0, 3050.0, 3400.0],
                            "window_end_m": [3050.0, 3150.0, 3500.0], "label": np.nan})
    labelled = apply_events(windows, ev, run_dates=pd.Series(pd.to_datetime(["2026-11-03"] * 3)))
    assert labelled["label"].tolist()[:2] == [2.0, 2.0] and np.isnan(labelled["label"].iloc[2])
    other_day = apply_events(windows, ev, run_dates=pd.Series(pd.to_datetime(["2026-11-10"] * 3)))
    assert other_day["label"].isna().all()


def test_cli_writes_events_and_missing_column_is_one_line(tmp_path, capsys):
    import yaml

    from pipeline.cli import main

    net = _network()
    table = _table(net)
    sections = tmp_path / "sections.yaml"
    sections.write_text(yaml.safe_dump({
        "lines": [{"line": ln.line, "chainage_start_m": ln.chainage_start_m,
                   "polyline_lat_lon_deg": [[float(a), float(b)] for a, b in ln.polyline_lat_lon_deg]} for ln in table.lines],
        "sections": [{"section": s.section, "line": s.line, "chainage_from_m": s.chainage_from_m,
                      "chainage_to_m": s.chainage_to_m} for s in table.sections]}))
    tel = tmp_path / "wsp.parquet"
    _telemetry(net, off_line=False).to_parquet(tel)
    rc = main(["wsp-events", "--telemetry", str(tel), "--sections", str(sections), "--out", str(tmp_path / "ev.csv")])
    assert rc == 0 and "4 episode(s) -> 4 event(s)" in capsys.readouterr().out
    assert len(read_events(tmp_path / "ev.csv")) == 4
    bad = tmp_path / "bad.csv"
    _telemetry(net).drop(columns=["wsp_active"]).to_csv(bad, index=False)
    rc = main(["wsp-events", "--telemetry", str(bad), "--sections", str(sections), "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert rc == 1 and "missing column(s) wsp_active" in err and len(err.strip().splitlines()) == 1
