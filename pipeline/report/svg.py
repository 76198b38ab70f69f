"""The report's two section figures as inline SVG: the current state along a section, and its timeline.

Plain strings, no plotting library: ``report.html`` stays one self-contained file, the figures are
vector (sharp at any zoom, a few kB each), and writing them costs milliseconds where matplotlib's
import and rendering were about 1.5 s of a scoring call (docs/scoring.md). Every mark carries the
data it draws as attributes (``data-level``, ``data-bin``) so that tests and scripts can read a
figure back.

- :func:`section_svg`: per distance bin, a bar up to the most likely level (shade = confidence,
  hatched = no recent pass), the worst level as a line, and the recent passes below;
- :func:`timeline_svg`: a heat map of the most likely level per distance bin (x) and period (y),
  blank where no vehicle passed.
"""

from __future__ import annotations

import html
import math

import numpy as np
import pandas as pd

from models.labels import LEVEL_NAMES

LEVEL_COLOURS = ("#2b8a3e", "#f0c419", "#e8590c", "#c92a2a")  # dry, wet, low, very low
_FONT = "font-family='sans-serif'"
_LABELS = [n.replace("_", " ") for n in LEVEL_NAMES]


def nice_ticks(lo: float, hi: float, target: int = 6) -> list[float]:
    """Round tick values (1, 2, 2.5 or 5 times a power of ten apart) covering [lo, hi], about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    mag = 10.0 ** math.floor(math.log10((hi - lo) / max(1, target - 1)))

    def ticks(step: float) -> list[float]:
        first = math.ceil(lo / step - 1e-9) * step
        n = int(math.floor((hi - first) / step + 1e-9)) + 1
        return [round(first + i * step, 12) for i in range(n)]

    # the candidate step whose count is nearest the target (the larger step on a tie)
    steps = [m * mag for m in (1, 2, 2.5, 5, 10, 20)]
    return min((ticks(st) for st in reversed(steps)), key=lambda t: abs(len(t) - target))


def _fmt_tick(v: float) -> str:
    return f"{v:g}"


class _Axis:
    """A linear map from data [lo, hi] to pixels [p0, p1]."""

    def __init__(self, lo: float, hi: float, p0: float, p1: float):
        self.lo, self.hi, self.p0, self.p1 = lo, hi, p0, p1

    def __call__(self, v):
        span = (self.hi - self.lo) or 1.0
        return self.p0 + (np.asarray(v, float) - self.lo) / span * (self.p1 - self.p0)


def _open(width: int, height: int, label: str) -> list[str]:
    e = html.escape(label, quote=True)
    return [f"<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' "
            f"viewBox='0 0 {width} {height}' role='img' aria-label='{e}'><title>{e}</title>",
            f"<rect width='{width}' height='{height}' fill='white'/>"]


def _text(x: float, y: float, s: str, size: int = 11, anchor: str = "middle", extra: str = "") -> str:
    return (f"<text x='{x:.1f}' y='{y:.1f}' font-size='{size}' text-anchor='{anchor}' {_FONT}{extra}>"
            f"{html.escape(s)}</text>")


def _x_axis(parts: list[str], x: _Axis, y_px: float, label: str) -> None:
    parts.append(f"<line x1='{x.p0:.1f}' y1='{y_px:.1f}' x2='{x.p1:.1f}' y2='{y_px:.1f}' stroke='black'/>")
    for t in nice_ticks(x.lo, x.hi):
        px = float(x(t))
        parts.append(f"<line x1='{px:.1f}' y1='{y_px:.1f}' x2='{px:.1f}' y2='{y_px + 4:.1f}' stroke='black'/>")
        parts.append(_text(px, y_px + 16, _fmt_tick(t)))
    parts.append(_text((x.p0 + x.p1) / 2, y_px + 32, label, size=12))


def section_svg(sec: pd.DataFrame, section: str) -> str:
    """Current adhesion level along one section (the ``sections.parquet`` rows of it)."""
    sec = sec.sort_values("bin_start_m")
    km0, km1 = sec["bin_start_m"].to_numpy(float) / 1000.0, sec["bin_end_m"].to_numpy(float) / 1000.0
    lvl = sec["most_likely_level"].to_numpy(int)
    conf = np.clip(sec["confidence"].to_numpy(float), 0.0, 1.0)
    worst = sec["worst_level"].to_numpy(float)
    stale = sec["stale"].to_numpy(bool) if "stale" in sec else np.zeros(len(sec), dtype=bool)
    passes = sec["passes"].to_numpy(float)
    W, H, left, right = 560, 362, 78, 16
    top, top_h, gap, bottom_h = 56, 176, 14, 56
    x = _Axis(float(km0.min()), float(km1.max()), left, W - right)
    y = _Axis(-0.5, len(LEVEL_NAMES) - 0.5, top + top_h, top)  # level axis, upwards
    yb = _Axis(0.0, max(1.0, float(passes.max())), top + top_h + gap + bottom_h, top + top_h + gap)
    parts = _open(W, H, f"current adhesion level along section {section}")
    parts.append("<defs><pattern id='stale' width='6' height='6' patternUnits='userSpaceOnUse' "
                 "patternTransform='rotate(45)'><line x1='0' y1='0' x2='0' y2='6' stroke='#495057' "
                 "stroke-width='1.2'/></pattern></defs>")
    parts.append(_text(W / 2, 16, f"section {section} now: most likely (bars; shade = confidence,", size=11))
    parts.append(_text(W / 2, 30, "hatched = no recent pass) and worst (line)", size=11))
    for k, name in enumerate(_LABELS):  # level grid and labels
        py = float(y(k))
        parts.append(f"<line x1='{left}' y1='{py:.1f}' x2='{W - right}' y2='{py:.1f}' stroke='#e9ecef'/>")
        parts.append(_text(left - 6, py + 4, name, anchor="end"))
    base = float(y(-0.4))
    for i, (a, b, level, c, old) in enumerate(zip(km0, km1, lvl, conf, stale)):
        xa, xb, ytop = float(x(a)), float(x(b)), float(y(level + 0.4))
        rect = (f"x='{xa:.2f}' y='{ytop:.2f}' width='{max(xb - xa, 0.5):.2f}' height='{base - ytop:.2f}'")
        parts.append(f"<rect {rect} fill='{LEVEL_COLOURS[level]}' fill-opacity='{0.25 + 0.75 * c:.3f}' "
                     f"data-bin='{i}' data-level='{level}' data-confidence='{c:.4f}'/>")
        if old:
            parts.append(f"<rect {rect} fill='url(#stale)' data-stale-bin='{i}'/>")
    path = []  # the worst level as stairs
    for a, b, w in zip(km0, km1, worst):
        py = float(y(w))
        path.append(f"{'M' if not path else 'L'}{float(x(a)):.2f},{py:.2f} L{float(x(b)):.2f},{py:.2f}")
    parts.append(f"<path d='{' '.join(path)}' fill='none' stroke='black' stroke-width='1.4' data-series='worst'/>")
    parts.append(f"<rect x='{left}' y='{top}' width='{W - right - left}' height='{top_h}' fill='none' stroke='black'/>")
    lx, ly = W - right - 140, top - 9  # legend, above the panel: the bars reach its top
    parts.append(f"<line x1='{lx}' y1='{ly - 1}' x2='{lx + 20}' y2='{ly - 1}' stroke='black' stroke-width='1.4'/>")
    parts.append(_text(lx + 26, ly + 3, "worst level in bin", size=10, anchor="start"))
    b0 = float(yb(0.0))
    for i, (a, b, n) in enumerate(zip(km0, km1, passes)):  # recent passes below
        xa, xb, yt = float(x(a)), float(x(b)), float(yb(n))
        parts.append(f"<rect x='{xa:.2f}' y='{yt:.2f}' width='{max(xb - xa, 0.5):.2f}' height='{b0 - yt:.2f}' "
                     f"fill='#868e96' data-passes-bin='{i}' data-passes='{int(n)}'/>")
    parts.append(f"<rect x='{left}' y='{yb.p1}' width='{W - right - left}' height='{bottom_h}' fill='none' stroke='black'/>")
    for t in (0.0, yb.hi):
        parts.append(_text(left - 6, float(yb(t)) + 4, _fmt_tick(t), anchor="end"))
    parts.append(_text(18, (yb.p0 + yb.p1) / 2, "recent passes", size=11,
                       extra=f" transform='rotate(-90 18 {(yb.p0 + yb.p1) / 2:.1f})'"))
    parts.append(_text(14, (y.p0 + y.p1) / 2, "adhesion level", size=12,
                       extra=f" transform='rotate(-90 14 {(y.p0 + y.p1) / 2:.1f})'"))
    _x_axis(parts, x, yb.p0, "distance along section [km]")
    parts.append("</svg>")
    return "".join(parts)


def timeline_svg(tl: pd.DataFrame, section: str, max_rows: int = 400) -> str:
    """Heat map of one section's timeline (its ``timeline.parquet`` rows): most likely level per bin and period.

    Periods run evenly from the first to the last with a pass (at most ``max_rows``; beyond that only
    the periods with a pass are drawn); blank: no pass in that bin and period.
    """
    bins = np.sort(tl["bin_index"].unique())
    step = (tl["period_end"] - tl["period_start"]).iloc[0]
    periods = pd.date_range(tl["period_start"].min(), tl["period_start"].max(), freq=step).to_numpy()
    if len(periods) > max_rows:  # a long gap: the periods seen only
        periods = np.sort(tl["period_start"].unique())
    length_km = float((tl["bin_end_m"] - tl["bin_start_m"]).iloc[0]) / 1000.0
    W, left, right, top = 500, 118, 92, 34
    row_h = max(2.0, min(22.0, 300.0 / len(periods)))
    H = int(top + row_h * len(periods) + 46)
    x = _Axis(float(bins[0]) * length_km, float(bins[-1] + 1) * length_km, left, W - right)
    parts = _open(W, H, f"timeline of section {section}")
    parts.append(_text((left + W - right) / 2, 18, f"section {section}: timeline (most likely level per period)"))
    rows = np.searchsorted(periods, tl["period_start"].to_numpy())
    for r, b, level in zip(rows, tl["bin_index"].to_numpy(), tl["most_likely_level"].to_numpy(int)):
        xa, xb = float(x(b * length_km)), float(x((b + 1) * length_km))
        parts.append(f"<rect x='{xa:.2f}' y='{top + r * row_h:.2f}' width='{xb - xa:.2f}' height='{row_h:.2f}' "
                     f"fill='{LEVEL_COLOURS[level]}' data-row='{r}' data-bin='{b}' data-level='{level}'/>")
    bottom = top + row_h * len(periods)
    parts.append(f"<rect x='{left}' y='{top}' width='{W - right - left}' height='{bottom - top:.2f}' fill='none' stroke='black'/>")
    every = max(1, len(periods) // 8)
    for r in range(0, len(periods), every):
        label = pd.Timestamp(periods[r]).strftime("%Y-%m-%d %H:%M")
        parts.append(_text(left - 6, top + (r + 0.5) * row_h + 4, label, size=10, anchor="end"))
    _x_axis(parts, x, bottom, "distance along section [km]")
    lx = W - right + 12  # colour key
    for k, name in enumerate(_LABELS):
        ky = top + 6 + 20 * k
        parts.append(f"<rect x='{lx}' y='{ky}' width='14' height='14' fill='{LEVEL_COLOURS[k]}'/>")
        parts.append(_text(lx + 20, ky + 11, name, size=10, anchor="start"))
    parts.append("</svg>")
    return "".join(parts)
