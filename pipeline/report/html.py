"""The HTML scoring report (``report.html``): one self-contained file.

Matplotlib PNGs are embedded as base64 ``data:`` URIs and nothing is fetched
from the network. The table it draws is :mod:`pipeline.sections`.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES
from pipeline.report.plotting import pyplot
from pipeline.storage import write_text_atomic

LEVEL_COLOURS = ("#2b8a3e", "#f0c419", "#e8590c", "#c92a2a")  # dry, wet, low, very low


def _png_data_uri(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def section_figure(sec: pd.DataFrame, section: str):
    """Adhesion level along the track of one section: most likely (bars, shade = confidence) and worst."""
    plt = pyplot()
    sec = sec.sort_values("bin_start_m")
    km0, km1 = sec["bin_start_m"].to_numpy() / 1000.0, sec["bin_end_m"].to_numpy() / 1000.0
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 3.6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for a, b, lvl, conf in zip(km0, km1, sec["most_likely_level"], sec["confidence"]):
        ax.bar(a, int(lvl) + 0.8, width=b - a, bottom=-0.4, align="edge", color=LEVEL_COLOURS[int(lvl)],
               alpha=0.25 + 0.75 * float(conf), linewidth=0)
    edges = np.append(km0, km1[-1])
    worst = sec["worst_level"].to_numpy(float)
    ax.stairs(worst, edges, color="black", linewidth=1.2, label="worst level in bin", baseline=None)
    ax.set_yticks(range(len(LEVEL_NAMES)), [n.replace("_", " ") for n in LEVEL_NAMES])
    ax.set_ylim(-0.5, len(LEVEL_NAMES) - 0.5)
    ax.set_ylabel("adhesion level")
    ax.set_title(f"section {section}: most likely level (bars; shade = confidence) and worst level (line)")
    ax.legend(loc="upper right", fontsize=8)
    ax2.stairs(sec["passes"].to_numpy(float), edges, fill=True, color="#868e96")
    ax2.set_ylabel("passes")
    ax2.set_xlabel("distance along section [km]")
    fig.tight_layout()
    return fig


def build_report(sections: pd.DataFrame, summary: Mapping[str, Any], max_sections: int = 100) -> str:
    """The report as one self-contained HTML string (no external URLs)."""
    plt = pyplot()
    e = html.escape
    rows = "".join(f"<tr><th>{e(str(k))}</th><td>{e(_fmt(v))}</td></tr>" for k, v in summary.items())
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>Adhesion scoring report</title><style>",
        "body{font-family:sans-serif;margin:2em;max-width:70em} table{border-collapse:collapse}",
        "td,th{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:90%} .flag{color:#c92a2a}",
        "</style></head><body><h1>Low-adhesion scoring report</h1>",
        f"<h2>Summary</h2><table>{rows}</table>",
    ]
    noref = summary.get("runs_without_reference") or []
    if noref:
        parts.append(f"<p class='flag'>{len(noref)} run(s) had no dry reference for their section and were "
                     f"scored with reference-free features only.</p>")
    sections_list = sorted(sections["section"].unique()) if len(sections) else []
    for i, name in enumerate(sections_list):
        if i >= max_sections:
            parts.append(f"<p>{len(sections_list) - max_sections} more section(s) not drawn.</p>")
            break
        sec = sections[sections["section"] == name]
        fig = section_figure(sec, name)
        uri = _png_data_uri(fig)
        plt.close(fig)
        worst = sec.sort_values(["worst_level", "confidence"], ascending=False).head(5)
        trs = "".join(
            f"<tr><td>{r.bin_start_m / 1000:.2f}-{r.bin_end_m / 1000:.2f}</td><td>{e(r.most_likely_label)}</td>"
            f"<td>{r.confidence:.2f}</td><td>{e(r.worst_label)}</td><td>{r.passes}</td>"
            f"<td>{e(_fmt(r.last_seen))}</td><td>{r.reference_free_fraction:.0%}</td></tr>"
            for r in worst.itertuples())
        ref_free = float((sec["reference_free_fraction"] * sec["n_windows"]).sum() / max(sec["n_windows"].sum(), 1))
        note = (f"<p class='flag'>{ref_free:.0%} of this section's windows were scored without a dry reference."
                f"</p>" if ref_free > 0 else "")
        parts.append(
            f"<h2>Section {e(str(name))}</h2>{note}<img alt='adhesion level along section {e(str(name))}' "
            f"src='{uri}'><table><tr><th>km</th><th>most likely</th><th>confidence</th><th>worst</th>"
            f"<th>passes</th><th>last seen</th><th>without reference</th></tr>{trs}</table>")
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


def write_report(sections: pd.DataFrame, summary: Mapping[str, Any], path: str | Path) -> Path:
    """Write :func:`build_report` atomically to ``path``."""
    return write_text_atomic(build_report(sections, summary), path)
