"""What the operator sees: the section x distance-bin table and the HTML report.

``sections.parquet`` has one row per (section, distance bin of ``bin_length_m``):

- ``most_likely_level``: argmax of the bin's mean class probabilities (a tie goes to the worse level);
- ``confidence``: that mean probability [-];
- ``worst_level``: the worst (highest) level predicted for any window in the bin;
- ``passes``: distinct runs with a window in the bin; ``n_windows``;
- ``reference_free_fraction``: share of the bin's windows scored without a reference;
- ``last_seen`` / ``last_seen_run_id``: the latest run over the bin (run start time
  from the run metadata when known, NaT otherwise; ties and NaT by run_id).

A window belongs to the bin holding its centre distance. The aggregation is
incremental (:class:`SectionAccumulator`: per-partition partial sums, reduced at
the end), so memory stays bounded by the number of bins, not of windows.

The report (``report.html``) is one self-contained file: matplotlib PNGs are
embedded as base64 ``data:`` URIs and nothing is fetched from the network.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from railsim.params import AdhesionLevel

LEVEL_NAMES: tuple[str, ...] = tuple(level.label for level in AdhesionLevel)
PROBA_COLUMNS: list[str] = [f"proba_{name}" for name in LEVEL_NAMES]
_TIME_KEYS = ("start_time_utc", "start_time", "recorded_at", "date")
LEVEL_COLOURS = ("#2b8a3e", "#f0c419", "#e8590c", "#c92a2a")  # dry, wet, low, very low

SECTION_COLUMNS = [
    "section", "bin_index", "bin_start_m", "bin_end_m", "most_likely_level", "most_likely_label",
    "confidence", "worst_level", "worst_label", "passes", "n_windows", "reference_free_fraction",
    "last_seen", "last_seen_run_id", *[f"mean_{c}" for c in PROBA_COLUMNS],
]


def run_time_of(run_meta: Mapping[str, Any]) -> pd.Timestamp:
    """Start time of a run from its metadata (UTC, tz-naive), or NaT when it has none."""
    for key in _TIME_KEYS:
        value = run_meta.get(key)
        if value is None or value == "":
            continue
        try:
            ts = pd.Timestamp(value)
        except (ValueError, TypeError):
            continue
        if ts.tzinfo is not None:
            ts = ts.tz_convert("UTC").tz_localize(None)
        return ts
    return pd.NaT



def _last_seen(df: pd.DataFrame) -> pd.DataFrame:
    """Per (section, bin_index): the latest ``run_time`` and its ``run_id`` (ties and NaT: by run_id)."""
    return (df.assign(_t=df["run_time"].fillna(pd.Timestamp.min))
            .sort_values(["section", "bin_index", "_t", "run_id"])
            .groupby(["section", "bin_index"], sort=True).tail(1)
            .set_index(["section", "bin_index"])[["run_time", "run_id"]])

def _partial(windows: pd.DataFrame, bin_length_m: float) -> pd.DataFrame:
    centre = 0.5 * (windows["window_start_m"].to_numpy(float) + windows["window_end_m"].to_numpy(float))
    df = pd.DataFrame({
        "section": windows["section"].astype(str).to_numpy(),
        "bin_index": np.floor(centre / bin_length_m).astype(np.int64),
        "run_id": windows["run_id"].astype(str).to_numpy(),
        "worst_level": windows["predicted_level"].to_numpy(np.int64),
        "n_noref": (~windows["has_reference"].to_numpy(bool)).astype(np.int64),
        "run_time": pd.to_datetime(windows["run_time"]).to_numpy("datetime64[ns]"),
    })
    for c in PROBA_COLUMNS:
        df[c] = windows[c].to_numpy(float)
    g = df.groupby(["section", "bin_index"], sort=True)
    part = g.agg(n_windows=("run_id", "size"), passes=("run_id", "nunique"), worst_level=("worst_level", "max"),
                 n_noref=("n_noref", "sum"), **{c: (c, "sum") for c in PROBA_COLUMNS})
    return part.join(_last_seen(df)).reset_index()


class SectionAccumulator:
    """Incremental section x distance-bin aggregation over window tables.

    Each run must fall in one call of :meth:`add` (runs never span partitions),
    so per-call distinct-run counts add up to distinct passes.
    """

    def __init__(self, bin_length_m: float):
        if not bin_length_m > 0:
            raise ValueError(f"bin_length_m must be positive, got {bin_length_m!r}")
        self.bin_length_m = float(bin_length_m)
        self._partials: list[pd.DataFrame] = []

    def add(self, windows: pd.DataFrame) -> None:
        """Fold in the windows of one partition."""
        if len(windows):
            self._partials.append(_partial(windows, self.bin_length_m))
            if len(self._partials) >= 64:  # keep memory ~ number of bins
                self._partials = [self._reduce(pd.concat(self._partials, ignore_index=True))]

    @staticmethod
    def _reduce(df: pd.DataFrame) -> pd.DataFrame:
        g = df.groupby(["section", "bin_index"], sort=True)
        red = g.agg(n_windows=("n_windows", "sum"), passes=("passes", "sum"), worst_level=("worst_level", "max"),
                    n_noref=("n_noref", "sum"), **{c: (c, "sum") for c in PROBA_COLUMNS})
        return red.join(_last_seen(df)).reset_index()

    def result(self) -> pd.DataFrame:
        """The sections table (columns :data:`SECTION_COLUMNS`), sorted by section and bin."""
        if not self._partials:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in SECTION_COLUMNS})
        red = self._reduce(pd.concat(self._partials, ignore_index=True))
        n = red["n_windows"].to_numpy(float)
        mean_p = np.column_stack([red[c].to_numpy(float) / n for c in PROBA_COLUMNS])
        ml = mean_p.shape[1] - 1 - mean_p[:, ::-1].argmax(axis=1)  # ties go to the worse level
        out = pd.DataFrame({
            "section": red["section"].astype(str),
            "bin_index": red["bin_index"].astype(np.int64),
            "bin_start_m": red["bin_index"].to_numpy(float) * self.bin_length_m,
            "bin_end_m": (red["bin_index"].to_numpy(float) + 1.0) * self.bin_length_m,
            "most_likely_level": ml.astype("int8"),
            "most_likely_label": [LEVEL_NAMES[i] for i in ml],
            "confidence": mean_p[np.arange(len(ml)), ml],
            "worst_level": red["worst_level"].astype("int8"),
            "worst_label": [LEVEL_NAMES[i] for i in red["worst_level"]],
            "passes": red["passes"].astype(np.int64),
            "n_windows": red["n_windows"].astype(np.int64),
            "reference_free_fraction": red["n_noref"].to_numpy(float) / n,
            "last_seen": pd.to_datetime(red["run_time"]),
            "last_seen_run_id": red["run_id"].astype(str),
        })
        for j, c in enumerate(PROBA_COLUMNS):
            out[f"mean_{c}"] = mean_p[:, j]
        return out[SECTION_COLUMNS].reset_index(drop=True)


def aggregate_sections(windows: pd.DataFrame, bin_length_m: float) -> pd.DataFrame:
    """The sections table of a whole window table at once (see the module docstring)."""
    acc = SectionAccumulator(bin_length_m)
    acc.add(windows)
    return acc.result()


# --------------------------------------------------------------------------- HTML
def _png_data_uri(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def section_figure(sec: pd.DataFrame, section: str):
    """Adhesion level along the track of one section: most likely (bars, shade = confidence) and worst."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    import matplotlib.pyplot as plt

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
    from pipeline.storage import write_text_atomic

    return write_text_atomic(build_report(sections, summary), path)
