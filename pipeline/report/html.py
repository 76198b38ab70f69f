"""The HTML scoring report (``report.html``): one self-contained file.

Matplotlib PNGs are embedded as base64 ``data:`` URIs and nothing is fetched
from the network. Per section it draws the current state (``sections.parquet``)
and, beside it, the timeline (``timeline.parquet``: level over distance and time, a
heat map); both tables are :mod:`pipeline.sections`.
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
    fig.savefig(buf, format="png", dpi=90)  # the figures are laid out tight already: "tight" bbox drew each twice
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def section_figure(sec: pd.DataFrame, section: str):
    """Current adhesion level along one section: most likely (bars, shade = confidence; hatched: stale) and worst."""
    plt = pyplot()
    sec = sec.sort_values("bin_start_m")
    km0, km1 = sec["bin_start_m"].to_numpy() / 1000.0, sec["bin_end_m"].to_numpy() / 1000.0
    stale = sec["stale"].to_numpy(bool) if "stale" in sec else np.zeros(len(sec), dtype=bool)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.2, 3.6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    from matplotlib.colors import to_rgba_array  # noqa: PLC0415 (matplotlib is lazy: pyplot())

    lvl = sec["most_likely_level"].to_numpy(int)
    rgba = to_rgba_array([LEVEL_COLOURS[i] for i in lvl], alpha=0.25 + 0.75 * sec["confidence"].to_numpy(float))
    for old in (False, True):  # one bar call per hatch (a bar per bin was a call per bin)
        m = stale == old
        if m.any():
            ax.bar(km0[m], lvl[m] + 0.8, width=(km1 - km0)[m], bottom=-0.4, align="edge", color=rgba[m],
                   linewidth=0, hatch="//" if old else None)
    edges = np.append(km0, km1[-1])
    worst = sec["worst_level"].to_numpy(float)
    ax.stairs(worst, edges, color="black", linewidth=1.2, label="worst level in bin", baseline=None)
    ax.set_yticks(range(len(LEVEL_NAMES)), [n.replace("_", " ") for n in LEVEL_NAMES])
    ax.set_ylim(-0.5, len(LEVEL_NAMES) - 0.5)
    ax.set_ylabel("adhesion level")
    ax.set_title(f"section {section} now: most likely (bars; shade = confidence,\nhatched = no recent pass) "
                 f"and worst (line)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    ax2.stairs(sec["passes"].to_numpy(float), edges, fill=True, color="#868e96")
    ax2.set_ylim(0, max(1.0, float(sec["passes"].max())))
    ax2.set_ylabel("recent\npasses")
    ax2.set_xlabel("distance along section [km]")
    fig.tight_layout()
    return fig


def timeline_figure(tl: pd.DataFrame, section: str):
    """Heat map of one section's timeline: most likely level per distance bin (x) and period (y); blank: no pass.

    Periods run evenly from the first to the last with a pass (at most 400 rows; beyond
    that only the periods with a pass are drawn)."""
    plt = pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: PLC0415 (matplotlib is lazy: pyplot())

    bins = np.sort(tl["bin_index"].unique())
    step_ns = (tl["period_end"] - tl["period_start"]).iloc[0]
    periods = pd.date_range(tl["period_start"].min(), tl["period_start"].max(), freq=step_ns).to_numpy()
    periods = periods if len(periods) <= 400 else np.sort(tl["period_start"].unique())  # a long gap: periods seen only
    grid = np.full((len(periods), len(bins)), np.nan)
    grid[np.searchsorted(periods, tl["period_start"].to_numpy()), np.searchsorted(bins, tl["bin_index"].to_numpy())] = \
        tl["most_likely_level"].to_numpy(float)
    length_km = float((tl["bin_end_m"] - tl["bin_start_m"]).iloc[0]) / 1000.0
    x = np.append(bins, bins[-1] + 1) * length_km
    fig, ax = plt.subplots(figsize=(5.4, 3.6))
    cmap = ListedColormap(LEVEL_COLOURS)
    mesh = ax.pcolormesh(x, np.arange(len(periods) + 1), np.ma.masked_invalid(grid), cmap=cmap,
                         norm=BoundaryNorm(np.arange(-0.5, len(LEVEL_NAMES)), cmap.N))
    step = max(1, len(periods) // 8)
    ax.set_yticks(np.arange(len(periods))[::step] + 0.5,
                  [pd.Timestamp(p).strftime("%Y-%m-%d %H:%M") for p in periods[::step]], fontsize=7)
    ax.set_xlabel("distance along section [km]")
    ax.set_title(f"section {section}: timeline (most likely level per period)", fontsize=9)
    bar = fig.colorbar(mesh, ax=ax, ticks=range(len(LEVEL_NAMES)))
    bar.ax.set_yticklabels([n.replace("_", " ") for n in LEVEL_NAMES], fontsize=7)
    fig.tight_layout()
    return fig


def _img(fig, alt: str) -> str:
    uri = _png_data_uri(fig)
    pyplot().close(fig)
    return f"<img alt='{html.escape(alt)}' src='{uri}'>"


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
        ".pair{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start} .pair img{max-width:100%}",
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
        imgs = [_img(section_figure(sec, name), f"current adhesion level along section {name}")]
        tl = timeline[timeline["section"] == name] if timeline is not None and len(timeline) else None
        if tl is not None and len(tl):
            imgs.append(_img(timeline_figure(tl, name), f"timeline of section {name}"))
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
