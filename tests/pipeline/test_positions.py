"""Sections from position: map-matching simulated runs with synthetic GNSS tracks (1 Hz, 3-5 m noise).

Goal (issue 14): >= 99 % of 5 s windows on the right section with the chainage within 20 m.
The network: a main line ML (2 km straight east, a 1500 m radius curve through 60 degrees,
then 4 km straight) and a branch BR leaving ML at chainage 2000 m on a 500 m radius turnout
curve; sections are chainage ranges. Truth comes from the same geometry sampled every
2 m (the table's polyline has a vertex every 50 m).
"""

import numpy as np
import pandas as pd
import pytest

from features.mapmatch import Line, lat_lon_deg, local_xy_m, match_fixes, project
from pipeline.config import ConfigError
from pipeline.positions import LineSpec, SectionSpec, SectionTable, apply_positions, load_section_table, match_run

LAT0, LON0 = 52.0, -1.0


def _path(segments, step_m=2.0, x0=0.0, y0=0.0, heading_rad=0.0):
    """Points every ``step_m`` along (length_m, radius_m or inf) segments, starting east."""
    xs, ys, h = [x0], [y0], heading_rad
    for length, radius in segments:
        for _ in range(int(round(length / step_m))):
            h += 0.0 if np.isinf(radius) else step_m / radius
            xs.append(xs[-1] + step_m * np.cos(h))
            ys.append(ys[-1] + step_m * np.sin(h))
    return np.array(xs), np.array(ys), h


def _network():
    mx, my, _ = _path([(2000.0, np.inf), (1500.0 * np.pi / 3, 1500.0), (4000.0, np.inf)])
    bx, by, _ = _path([(600.0, -500.0), (2000.0, np.inf)], x0=mx[1000], y0=my[1000])  # leaves at ML 2000 m
    return {"ML": (mx, my, 0.0), "BR": (bx, by, 2000.0)}


def _table(net):
    lines = []
    for name, (x, y, c0) in net.items():
        keep = np.r_[np.arange(0, len(x) - 1, 25), len(x) - 1]  # a vertex every 50 m, and the end
        lat, lon = lat_lon_deg(x[keep], y[keep], LAT0, LON0)
        lines.append(LineSpec(line=name, polyline_lat_lon_deg=[[a, b] for a, b in zip(lat, lon)], chainage_start_m=c0))
    lines[0] = LineSpec(line="ML", polyline_lat_lon_deg=[[LAT0, LON0]] + lines[0].polyline_lat_lon_deg[1:])
    sections = [SectionSpec("S01", "ML", 0.0, 2000.0), SectionSpec("S02", "ML", 2000.0, 4500.0),
                SectionSpec("S03", "ML", 4500.0, 8000.0), SectionSpec("B01", "BR", 2000.0, 5000.0)]
    return SectionTable(lines=lines, sections=sections)


def _truth_section(line, chain):
    if line == "BR":
        return "B01"
    return "S01" if chain < 2000 else ("S02" if chain < 4500 else "S03")


def _run(net, line, start_m, speed_m_s, duration_s, noise_m, seed):
    """A 100 Hz run along ``line`` with GNSS fixes at 1 Hz (NaN between), and its true chainage."""
    x, y, c0 = net[line]
    if line == "BR":  # the branch run comes along ML up to the junction
        mx, my, _ = net["ML"]
        x, y, c0 = np.concatenate([mx[:1000], x]), np.concatenate([my[:1000], y]), 0.0
    chain_v = c0 + 2.0 * np.arange(len(x))
    t = np.arange(int(duration_s * 100)) / 100.0
    s = start_m + speed_m_s * t
    px, py = np.interp(s, chain_v, x), np.interp(s, chain_v, y)
    rng = np.random.default_rng(seed)
    fix = np.arange(len(t)) % 100 == 0
    lat, lon = lat_lon_deg(px + noise_m * rng.standard_normal(len(t)), py + noise_m * rng.standard_normal(len(t)),
                           LAT0, LON0)
    df = pd.DataFrame({"time_s": t, "distance_m": speed_m_s * t, "speed_m_s": speed_m_s,
                       "gnss_lat_deg": np.where(fix, lat, np.nan), "gnss_lon_deg": np.where(fix, lon, np.nan)})
    on_branch = (line == "BR") & (s >= 2000.0)
    truth = [_truth_section("BR" if b else "ML", c) for b, c in zip(on_branch, s)]
    return df, s, np.array(truth, dtype=object)


RUNS = [  # line, start chainage [m], speed [m/s], duration [s], GNSS noise sigma per axis [m], seed
    ("ML", 0.0, 200 / 3.6, 120.0, 3.0, 1), ("ML", 300.0, 100 / 3.6, 200.0, 5.0, 2), ("ML", 3000.0, 160 / 3.6, 90.0, 4.0, 3),
    ("BR", 500.0, 100 / 3.6, 150.0, 4.0, 4), ("BR", 1200.0, 200 / 3.6, 60.0, 5.0, 5), ("ML", 1500.0, 60 / 3.6, 120.0, 5.0, 6),
]


def test_goal_99_percent_of_windows_on_the_right_section_within_20_m():
    net = _network()
    table = _table(net)
    right, total, errors = 0, 0, []
    for line, start, speed, dur, noise, seed in RUNS:
        df, true_chain, true_sec = _run(net, line, start, speed, dur, noise, seed)
        m = match_run(df, table)
        centres = np.arange(250, len(df) - 250, 50)  # centres of 5 s windows, 0.5 s stride
        err = np.abs(m["chainage_m"].to_numpy()[centres] - true_chain[centres])
        ok = (m["matched_section"].to_numpy()[centres] == true_sec[centres]) & (err <= 20.0)
        right += int(ok.sum())
        total += len(centres)
        errors.append(err)
    err = np.concatenate(errors)
    assert right / total >= 0.99, f"{right}/{total} windows right"
    assert np.median(err) < 5.0  # the local fit averages ~11 fixes of 3-5 m noise


def test_sigma_is_an_honest_uncertainty():
    net = _network()
    df, true_chain, _ = _run(net, "ML", 0.0, 30.0, 200.0, 4.0, 11)
    m = match_run(df, _table(net))
    fix = np.isfinite(df["gnss_lat_deg"]).to_numpy()
    z = (m["chainage_m"].to_numpy() - true_chain)[fix] / m["chainage_sigma_m"].to_numpy()[fix]
    assert 0.5 < np.std(z[10:-10]) < 2.0  # errors of about the size the sigma says (interior fixes)


def test_projection_and_frame_reference_values():
    # One degree of latitude on a sphere of the IUGG mean radius: 6371008.8 * pi / 180 = 111195.08 m.
    _, y = local_xy_m(np.array([53.0]), np.array([-1.0]), 52.0, -1.0)
    assert y[0] == pytest.approx(111195.08, abs=0.01)
    lat, lon = lat_lon_deg(*local_xy_m(np.array([52.01]), np.array([-0.99]), LAT0, LON0), LAT0, LON0)
    assert lat[0] == pytest.approx(52.01, abs=1e-12) and lon[0] == pytest.approx(-0.99, abs=1e-12)
    ln = Line.from_xy("L", [0.0, 100.0, 100.0], [0.0, 0.0, 50.0], chainage_start_m=1000.0)
    chain, off = project(np.array([30.0, 120.0, -10.0]), np.array([5.0, 20.0, 0.0]), ln)
    np.testing.assert_allclose(chain, [1030.0, 1120.0, 1000.0])  # by hand: foot points (30,0), (100,20), (0,0)
    np.testing.assert_allclose(off, [5.0, 20.0, 10.0])


def test_off_line_fixes_are_unmatched():
    ln = Line.from_xy("L", [0.0, 1000.0], [0.0, 0.0])
    t = np.arange(20.0)
    y = np.where(t < 10, 0.0, 200.0)  # the last ten fixes 200 m away
    m = match_fixes(t, 20.0 * t, y, [ln], max_offset_m=30.0)
    assert (m.line[:10] == 0).all() and (m.line[10:] == -1).all() and np.isnan(m.chainage_m[10:]).all()


def test_runs_with_a_section_id_are_left_exactly_as_they_are():
    net = _network()
    df, _, _ = _run(net, "ML", 0.0, 30.0, 20.0, 4.0, 1)
    meta = {"run_id": "r1", "section": "S09"}
    out, out_meta = apply_positions(df, meta, _table(net))
    assert out is df and out_meta == meta
    out2, meta2 = apply_positions(df.drop(columns=["gnss_lat_deg", "gnss_lon_deg"]), {"run_id": "r2"}, _table(net))
    assert "section" not in meta2 and "chainage_m" not in out2


def test_apply_positions_gives_section_and_chainage():
    net = _network()
    df, true_chain, _ = _run(net, "ML", 2100.0, 30.0, 60.0, 4.0, 8)
    out, meta = apply_positions(df, {"run_id": "g1", "section": None}, _table(net))
    assert meta["section"] == "S02" and meta["section_matched"] and 0 < meta["chainage_sigma_m"] < 5
    assert np.abs(out["distance_m"].to_numpy() - true_chain).max() < 20.0


def test_section_table_yaml(tmp_path):
    table = load_section_table()  # the example configs/sections.yaml parses and is consistent
    assert table.lines and table.sections
    bad = tmp_path / "s.yaml"
    bad.write_text("lines:\n  - line: A\n    polyline_lat_lon_deg: [[52, -1], [52.01, -1]]\n"
                   "sections:\n  - section: X\n    line: B\n    chainage_from_m: 0\n    chainage_to_m: 10\n")
    with pytest.raises(ConfigError, match="unknown line 'B'"):
        load_section_table(bad)
    bad.write_text("lines: []\ncolour: red\n")
    with pytest.raises(ConfigError, match="colour"):
        load_section_table(bad)


def test_dataset_source_matches_runs_and_picks_the_reference_of_the_same_stretch(monkeypatch):
    # Two dry GNSS runs (one on S02, one on B01) and a GNSS condition run on S02, none with a
    # section id, plus a simulator-style run with one: read through DatasetSource with the table.
    import pipeline.scoring as scoring

    net = _network()
    runs = {"dry_s02": _run(net, "ML", 2100.0, 30.0, 40.0, 4.0, 21)[0], "dry_b01": _run(net, "BR", 2300.0, 30.0, 40.0, 4.0, 22)[0],
            "wet_s02": _run(net, "ML", 2150.0, 31.0, 40.0, 4.0, 23)[0],
            "sim": pd.DataFrame({"time_s": np.arange(100) / 100.0, "distance_m": np.arange(100) * 0.3})}
    cat = pd.DataFrame({"run_id": list(runs), "section": [None, None, None, "S09"],
                        "scenario": ["constant_dry", "constant_dry", "wet", "wet"],
                        "speed_m_s": [30.0, 30.0, 31.0, 30.0], "pass_index": [0, 0, 1, 1]})
    monkeypatch.setattr(scoring, "_latest", lambda dataset: cat)
    monkeypatch.setattr(scoring, "read_run", lambda dataset, run_id, **_: (runs[run_id], cat.set_index("run_id").loc[run_id]
                                                                     .to_dict()))
    source = scoring.DatasetSource("ds", positions=_table(net))
    df, meta = source.read_run("wet_s02")
    assert meta["section"] == "S02" and meta["section_matched"]
    assert df["distance_m"].iloc[0] == pytest.approx(2150.0, abs=20.0)  # chainage, not the odometer's 0
    assert source.reference_id(meta) == "dry_s02"  # the dry run of the same stretch, matched too
    sim_df, sim_meta = source.read_run("sim")
    assert sim_df is runs["sim"] and sim_meta["section"] == "S09" and "section_matched" not in sim_meta
