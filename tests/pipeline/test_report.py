"""The HTML report is self-contained: embedded PNGs, one plot per section, no network references."""

import base64
import re

from pipeline.report.html import build_report
from test_score_fakes import score_fake


def test_report_self_contained_with_one_plot_per_section(tmp_path):
    res = score_fake(tmp_path / "out", "serial", n_runs=6)
    text = res.report_path.read_text()
    assert text.startswith("<!DOCTYPE html>")
    # Nothing to fetch: no URL schemes other than data:, no external scripts or stylesheets.
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", text)
    markup = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert not re.search(r"(https?:|//[a-z]|<script|<link|url\()", markup, flags=re.I)
    assert len(images) == 6  # sections S01, S02, S03 of the fake fleet: current state and timeline each
    assert text.count("alt='current adhesion level along section") == 3
    assert text.count("alt='timeline of section") == 3
    for b64 in images:
        png = base64.b64decode(b64, validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    for name in ("S01", "S02", "S03"):
        assert f"Section {name}" in text
    # S03 runs have no reference: the report says so.
    assert "no dry reference" in text
    assert text.count("scored without a dry reference") == 1  # S03 only: S01/S02 runs all have one


def test_report_escapes_section_names():
    from pipeline.sections import aggregate_sections
    from test_score import _hand_windows

    w = _hand_windows()
    w["section"] = w["section"].replace({"A": "<b>x</b>"})
    html = build_report(aggregate_sections(w, 200.0), {"runs": 3, "runs_without_reference": []})
    assert "<b>x</b>" not in html and "&lt;b&gt;x&lt;/b&gt;" in html
