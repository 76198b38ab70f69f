"""The HTML scoring report (``report.html``): one self-contained file.

The figures are inline SVG (:mod:`pipeline.report.svg`) and nothing is fetched
from the network. Per section it draws the current state (``sections.parquet``)
and, beside it, the timeline (``timeline.parquet``: level over distance and time, a
heat map); both tables are :mod:`pipeline.sections`.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from pipeline.report.svg import section_svg, timeline_svg
from pipeline.storage import write_text_atomic


def build_report(sections: pd.DataFrame, summary: Mapping[str, Any], max_sections: int = 100,
                 timeline: pd.DataFrame | None = None) -> str:
    """The report as one self-contained HTML string (no external URLs); ``timeline`` adds the heat maps."""
    e = html.escape
    rows = "".join(f"<tr><th>{e(str(k))}</th><td>{e(_fmt(v))}</td></tr>" for k, v in summary.items())
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>Adhesion scoring report</title><style>",
        "body{font-family:sans-serif;margin:2em;max-width:70em} table{border-collapse:collapse}",
        "td,th{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:90%} .flag{color:#c92a2a}",
        ".pair{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start} .pair svg{max-width:100%;height:auto}",
        "</style></head><body><h1>Low-adhesion scoring report</h1>",
        f"<h2>Summary</h2><table>{rows}</table>",
    ]
    mostly = summary.get("runs_mostly_ood") or []
    if mostly:  # a run unlike the training data must not read as "dry"
        parts.append(f"<p class='flag'>{len(mostly)} run(s) look like nothing the model was trained on (most of "
                     f"their windows out of distribution): their levels are not to be trusted, dry included: "
                     f"{e(', '.join(mostly[:10]))}{' ...' if len(mostly) > 10 else ''}.</p>")
    if summary.get("ood_windows"):
        parts.append(f"<p class='flag'>{summary['ood_windows']} of {summary.get('windows', '?')} windows were out of "
                     f"distribution (their features far from the training windows; models/ood.py).</p>")
    noref = summary.get("runs_without_reference") or []
    if noref:
        parts.append(f"<p class='flag'>{len(noref)} run(s) had no dry reference for their section and were "
                     f"scored with reference-free features only.</p>")
    gaps = summary.get("runs_with_missing_inputs") or {}
    if gaps:
        cols = sorted({c for v in gaps.values() for c in v})
        parts.append(f"<p class='flag'>{len(gaps)} run(s) lack the sensors for some of the model's inputs "
                     f"({e(', '.join(cols[:6]))}{' ...' if len(cols) > 6 else ''}): NaN in every window, the model "
                     f"scored them without those inputs.</p>")
    sections_list = sorted(sections["section"].unique()) if len(sections) else []
    for i, name in enumerate(sections_list):
        if i >= max_sections:
            parts.append(f"<p>{len(sections_list) - max_sections} more section(s) not drawn.</p>")
            break
        sec = sections[sections["section"] == name]
        imgs = [section_svg(sec, str(name))]
        tl = timeline[timeline["section"] == name] if timeline is not None and len(timeline) else None
        if tl is not None and len(tl):
            imgs.append(timeline_svg(tl, str(name)))
        worst = sec.sort_values(["most_likely_level", "worst_level", "confidence"], ascending=False).head(5)
        trs = "".join(
            f"<tr><td>{r.bin_start_m / 1000:.2f}-{r.bin_end_m / 1000:.2f}</td><td>"
            + ("<span class='flag'>out of distribution</span>" if getattr(r, "mostly_ood", False)
               else e(r.most_likely_label)) + f"{' (stale)' if getattr(r, 'stale', False) else ''}</td>"
            f"<td>{r.confidence:.2f}</td><td>{e(r.worst_label)}</td><td>{r.passes}</td>"
            f"<td>{getattr(r, 'vehicles', '')}</td><td>{e(_fmt(r.last_seen))}</td>"
            f"<td>{e(str(getattr(r, 'last_label', '')))}</td><td>{r.reference_free_fraction:.0%}</td>"
            f"<td>{getattr(r, 'ood_fraction', 0.0):.0%}</td></tr>"
            for r in worst.itertuples())
        ref_free = float((sec["reference_free_fraction"] * sec["n_windows"]).sum() / max(sec["n_windows"].sum(), 1))
        note = (f"<p class='flag'>{ref_free:.0%} of this section's windows were scored without a dry reference."
                f"</p>" if ref_free > 0 else "")
        n_ood = int(sec["n_ood_windows"].sum()) if "n_ood_windows" in sec else 0
        if n_ood:
            note += (f"<p class='flag'>{n_ood} of {int(sec['n_windows'].sum())} windows here were out of distribution"
                     f"{' (most of the section: its levels are not to be trusted)' if n_ood > 0.5 * sec['n_windows'].sum() else ''}.</p>")
        parts.append(
            f"<h2>Section {e(str(name))}</h2>{note}<div class='pair'>{''.join(imgs)}</div>"
            f"<table><tr><th>km</th><th>now: most likely</th><th>confidence</th><th>worst</th>"
            f"<th>recent passes</th><th>vehicles</th><th>last pass</th><th>its level</th>"
            f"<th>without reference</th><th>out of distribution</th></tr>{trs}</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(map(str, v[:10])) + (" ..." if len(v) > 10 else "") if v else "none"
    if isinstance(v, dict):
        return ", ".join(f"{k} {x}" for k, x in v.items())
    if v is pd.NaT or (isinstance(v, pd.Timestamp) and pd.isna(v)):
        return "unknown"
    return str(v)


def write_report(sections: pd.DataFrame, summary: Mapping[str, Any], path: str | Path,
                 timeline: pd.DataFrame | None = None) -> Path:
    """Write :func:`build_report` atomically to ``path``."""
    return write_text_atomic(build_report(sections, summary, timeline=timeline), path)
