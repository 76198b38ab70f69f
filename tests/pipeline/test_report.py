"""The HTML report is self-contained: inline SVG figures (current state and timeline per section), no
network references; the figures draw what the tables say (read back from their marks)."""

import re
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest

from pipeline.report.html import build_report
from pipeline.report.svg import LEVEL_COLOURS, nice_ticks, section_svg, timeline_svg
from test_score_fakes import score_fake

SVG = "{http://www.w3.org/2000/svg}"


def _svgs(text: str) -> list[ET.Element]:
    return [ET.fromstring(s) for s in re.findall(r"<svg .*?</svg>", text, flags=re.S)]


def test_report_self_contained_with_two_figures_per_section(tmp_path):
    res = score_fake(tmp_path / "out", "serial", n_runs=6)
    text = res.report_path.read_text()
    assert text.startswith("<!DOCTYPE html>")
    # Nothing to fetch: no URL schemes, no external scripts or stylesheets (the SVG namespace is a name,
    # not a fetch; the hatch is an in-document url(#id) reference).
    markup = text.replace("xmlns='http://www.w3.org/2000/svg'", "").replace("url(#stale)", "")
    assert not re.search(r"(https?:|//[a-z]|<script|<link|<img|url\()", markup, flags=re.I)
    figures = _svgs(text)  # each parses as XML
    labels = [f.get("aria-label") for f in figures]
    assert len(figures) == 6  # sections S01, S02, S03 of the fake fleet: current state and timeline each
    assert sum(label.startswith("current adhesion level along section") for label in labels) == 3
    assert sum(label.startswith("timeline of section") for label in labels) == 3
    for name in ("S01", "S02", "S03"):
        assert f"Section {name}" in text
    # S03 runs have no reference: the report says so.
    assert "no dry reference" in text
    assert text.count("scored without a dry reference") == 1  # S03 only: S01/S02 runs all have one


def test_section_figure_draws_every_bin_as_its_table_row(tmp_path):
    res = score_fake(tmp_path / "out", "serial", n_runs=6)
    sections = pd.read_parquet(res.sections_path)
    for name, sec in sections.groupby("section"):
        fig = ET.fromstring(section_svg(sec, str(name)))
        sec = sec.sort_values("bin_start_m").reset_index(drop=True)
        bars = [r for r in fig.iter(f"{SVG}rect") if r.get("data-level") is not None]
        assert len(bars) == len(sec)
        for bar in bars:
            row = sec.iloc[int(bar.get("data-bin"))]
            assert int(bar.get("data-level")) == row["most_likely_level"]
            assert bar.get("fill") == LEVEL_COLOURS[int(row["most_likely_level"])]
            assert float(bar.get("fill-opacity")) == pytest.approx(0.25 + 0.75 * row["confidence"], abs=1e-3)
        # taller bar for a worse level: height is linear in level + 0.8 (bottom at -0.4)
        h = np.array([float(b.get("height")) for b in bars])
        lv = np.array([int(b.get("data-level")) for b in bars]) + 0.8
        np.testing.assert_allclose(h / lv, (h / lv)[0], rtol=1e-3)
        stale = {int(r.get("data-stale-bin")) for r in fig.iter(f"{SVG}rect") if r.get("data-stale-bin")}
        assert stale == set(np.flatnonzero(sec["stale"].to_numpy(bool)))
        passes = [int(r.get("data-passes")) for r in fig.iter(f"{SVG}rect") if r.get("data-passes") is not None]
        assert passes == sec["passes"].astype(int).tolist()


def test_timeline_figure_has_a_cell_per_pass_and_blank_periods(tmp_path):
    res = score_fake(tmp_path / "out", "serial", n_runs=6)
    timeline = pd.read_parquet(res.report_path.parent / "timeline.parquet")
    for name, tl in timeline.groupby("section"):
        fig = ET.fromstring(timeline_svg(tl, str(name)))
        cells = [r for r in fig.iter(f"{SVG}rect") if r.get("data-row") is not None]
        assert len(cells) == len(tl)
        got = sorted((int(c.get("data-bin")), int(c.get("data-level"))) for c in cells)
        assert got == sorted(zip(tl["bin_index"].astype(int), tl["most_likely_level"].astype(int)))
        rows = {int(c.get("data-row")) for c in cells}
        periods = pd.date_range(tl["period_start"].min(), tl["period_start"].max(),
                                freq=(tl["period_end"] - tl["period_start"]).iloc[0])
        assert max(rows) == len(periods) - 1 and len(rows) == tl["period_start"].nunique()


@pytest.mark.parametrize("lo, hi, expected", [(0.0, 2.4, [0.0, 0.5, 1.0, 1.5, 2.0]), (0.2, 3.6, [0.5, 1.0, 1.5, 2.0,
                                               2.5, 3.0, 3.5]), (0.0, 1.0, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]),
                                              (3.0, 3.0, [3.0])])
def test_nice_ticks(lo, hi, expected):
    np.testing.assert_allclose(nice_ticks(lo, hi), expected)


def test_report_escapes_section_names():
    from pipeline.sections import aggregate_sections
    from test_score import _hand_windows

    w = _hand_windows()
    w["section"] = w["section"].replace({"A": "<b>x</b>"})
    html = build_report(aggregate_sections(w, 200.0), {"runs": 3, "runs_without_reference": []})
    assert "<b>x</b>" not in html and "&lt;b&gt;x&lt;/b&gt;" in html
    for fig in _svgs(html):
        assert fig.get("aria-label")  # still well-formed XML with the name escaped inside
