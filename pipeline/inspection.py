"""What ingest sees in an unknown export, and a draft channel map (``adhesion inspect``).

For each CSV file: encoding (BOM), delimiter, the header row (preamble lines before it),
columns with their types (number, epoch time and its unit, ISO time, chainage, coordinate,
boolean, text, all-NaN), the time or distance axis with its rate and jitter, and the
all-NaN columns. A folder of several CSV files with epoch times is drafted as a
``recording`` map. The draft (``--map-out``, default ``<input name>.channel-map.yaml``)
is a starting point: rename the channels to canonical names with their units
(docs/ingest.md, "Channel maps"), then ``adhesion ingest ... --channel-map`` it.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.adapters.textfields import parse_chainage, parse_coordinate, parse_iso_ns

SAMPLE_ROWS = 5000
HEAD_LINES = 60
DELIMITERS = [",", ";", "\t", "|"]
_TIME_NAME = re.compile(r"^(t|time|timestamp|time_?s|zeit|date_?time|utc|seconds_elapsed)\b", re.I)
_SPEED_NAME = re.compile(r"speed|velocity|geschw|^v(_|$)", re.I)
_DIST_NAME = re.compile(r"chainage|distance|dist|km|position|odometer", re.I)
#: epoch units by magnitude of a 2000-2100 timestamp
EPOCH_UNITS = (("ns", 1e18), ("us", 1e15), ("ms", 1e12), ("s", 1e9))


@dataclass
class FileReport:
    """What :func:`inspect_file` found in one file."""

    path: Path
    encoding: str = "utf-8"
    delimiter: str = ","
    header_index: int = 0
    preamble: list[str] = field(default_factory=list)
    columns: dict[str, str] = field(default_factory=dict)
    all_nan: list[str] = field(default_factory=list)
    axis: str | None = None
    axis_unit: str | None = None
    rate_Hz: float | None = None
    jitter_pct: float | None = None
    n_rows_sampled: int = 0


def _head(path: Path) -> tuple[list[str], str]:
    raw = path.open("rb").read(256 * 1024)
    encoding = "utf-8-sig (BOM)" if raw.startswith(b"\xef\xbb\xbf") else "utf-8"
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        text = raw[:exc.start].decode("utf-8-sig")
        encoding = f"not UTF-8 after byte {exc.start}"
    return text.splitlines()[:HEAD_LINES], encoding


def _find_header(lines: list[str]) -> tuple[int, str]:
    """(header line index, delimiter): the delimiter giving the widest table in the second half of the
    sample, and the first line of that width (lines before it are the preamble)."""
    best = (0, ",", 1)
    for delim in DELIMITERS:
        widths = [len(next(csv.reader([ln], delimiter=delim), [])) for ln in lines]
        tail = widths[len(widths) // 2:] or widths
        width = max(set(tail), key=tail.count)
        if width > best[2]:
            best = (widths.index(width), delim, width)
    return best[0], best[1]


def column_type(col: pd.Series) -> str:
    """One column's type as ingest would read it (see the module docstring)."""
    s = col.dropna().astype(str).str.strip()
    s = s[(s != "") & (s.str.lower() != "nan")]
    if s.empty:
        return "all-NaN"
    if s.str.lower().isin(["true", "false"]).all():
        return "boolean (rejected as a channel)"
    num = pd.to_numeric(s, errors="coerce")
    if num.notna().all():
        v = float(num.abs().median())
        integral = bool((num == num.round()).all())
        for unit, mag in EPOCH_UNITS:  # 1e9 s is 2001-09-09, 4.2e9 s is 2103
            if mag <= v < mag * 4.2 and (integral or unit == "s"):
                return f"epoch time [{unit}]"
        return "number"
    stripped = pd.to_numeric(s.str.rstrip(";,"), errors="coerce")
    if stripped.notna().all():
        return "number with stray characters (value_strip)"
    if not parse_chainage(s)[1].any():
        return "chainage km+m"
    if not parse_coordinate(s)[1].any():
        return "coordinate text"
    if not parse_iso_ns(s, "UTC")[1].any():
        return "ISO time"
    return "text"


def inspect_file(path: Path) -> FileReport:
    """Header, delimiter, encoding, column types, axis, rate and jitter of one CSV file."""
    lines, encoding = _head(path)
    rep = FileReport(path=path, encoding=encoding)
    if not lines:
        rep.encoding += ", empty"
        return rep
    rep.header_index, rep.delimiter = _find_header(lines)
    rep.preamble = lines[:rep.header_index]
    df = pd.read_csv(path, sep=rep.delimiter, skiprows=rep.header_index, nrows=SAMPLE_ROWS, dtype=str,
                     encoding="utf-8-sig", engine="python" if len(rep.delimiter) > 1 else "c", on_bad_lines="skip")
    rep.n_rows_sampled = len(df)
    rep.columns = {str(c): column_type(df[c]) for c in df.columns}
    rep.all_nan = [c for c, t in rep.columns.items() if t == "all-NaN"]
    _axis(rep, df)
    return rep


def _axis(rep: FileReport, df: pd.DataFrame) -> None:
    times = [c for c, t in rep.columns.items() if t.startswith("epoch") or t == "ISO time"]
    named = [c for c, t in rep.columns.items() if t == "number" and _TIME_NAME.match(c)]
    col = (times + named + [None])[0]
    if col is not None:
        kind = rep.columns[col]
        if kind == "ISO time":
            sec = parse_iso_ns(df[col].dropna(), "UTC")[0] * 1e-9
            rep.axis_unit = "iso"
        else:
            unit = kind[kind.index("[") + 1:-1] if kind.startswith("epoch") else "s"
            sec = pd.to_numeric(df[col], errors="coerce").dropna().to_numpy(float) * {"ns": 1e-9, "us": 1e-6,
                                                                                      "ms": 1e-3, "s": 1.0}[unit]
            rep.axis_unit = unit
        rep.axis = col
        d = np.diff(sec)
        d = d[d > 0]
        if d.size:
            rep.rate_Hz = float(1.0 / np.median(d))
            rep.jitter_pct = float(100.0 * np.std(d) / np.median(d))
        return
    dist = [c for c, t in rep.columns.items() if t == "chainage km+m" or (t == "number" and _DIST_NAME.search(c))]
    if dist:
        rep.axis, rep.axis_unit = dist[0], "distance"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_").lower() or "col"


def draft_map(reports: list[FileReport], folder: Path | None = None) -> dict:
    """A channel map to start from (channels named ``<column>_TODO`` in unit ``1``: rename them)."""
    def channels(rep: FileReport, skip: set[str], prefix: str = "") -> list[dict]:
        out = []
        for c, t in rep.columns.items():
            if c in skip or not t.startswith(("number", "coordinate", "chainage")):
                continue
            if t == "coordinate text" or re.search(r"lat|lon", c, re.I):
                name = "gnss_lat_deg" if re.search(r"lat", c, re.I) else "gnss_lon_deg"
                out.append({"source": c, "name": name, "unit": "deg", **({"format": "coordinate"}
                                                                          if t == "coordinate text" else {})})
            else:
                out.append({"source": c, "name": f"{prefix}{_safe(c)}_TODO", "unit": "1"})
        return out

    def time_spec(rep: FileReport) -> dict | None:
        if rep.axis is None or rep.axis_unit == "distance":
            return None
        if rep.axis_unit == "iso":
            return {"source": rep.axis, "unit": "s", "format": "iso", "timezone": "UTC"}
        epoch = rep.columns[rep.axis].startswith("epoch")
        return {"source": rep.axis, "unit": rep.axis_unit, **({"epoch": True} if epoch else {})}

    def speed(rep: FileReport) -> str | None:
        return next((c for c, t in rep.columns.items() if t.startswith("number") and _SPEED_NAME.search(c)), None)

    base = {"format": "table", "vehicle": "CHANGE-ME", "section": ""}
    if folder is not None and len(reports) > 1:
        files = []
        for rep in reports:
            if time_spec(rep) is None:
                continue
            sp = speed(rep)
            ch = channels(rep, {rep.axis, "seconds_elapsed", sp}, prefix=f"{_safe(rep.path.stem)}_")
            slow = rep.rate_Hz is not None and rep.rate_Hz < 5.0
            entry = {"file": rep.path.name, "time": time_spec(rep), **({"slow": True} if slow else {}),
                     **({"speed": {"source": sp, "unit": "m_s"}} if sp else {}), "channels": ch}
            files.append(entry)
        side = [r.path.name for r in reports if time_spec(r) is None]
        files.sort(key=lambda f: -max((r.rate_Hz or 0) for r in reports if r.path.name == f["file"]))
        return {**base, "format": "recording", "recording": {"files": files, "ignore": side}}
    rep = reports[0]
    out = dict(base)
    if rep.header_index:
        out["skip_rows"] = rep.header_index
    if rep.delimiter != ",":
        out["csv_delimiter"] = rep.delimiter
    if any("stray" in t for t in rep.columns.values()):
        out["value_strip"] = ";"
    ts, sp = time_spec(rep), speed(rep)
    if ts:
        out["time"] = ts
    if sp:
        out["speed"] = {"source": sp, "unit": "m_s"}
    if rep.axis_unit == "distance":
        fmt = {"format": "chainage"} if rep.columns[rep.axis] == "chainage km+m" else {}
        out["distance"] = {"source": rep.axis, "unit": "m", **fmt}
    chans = channels(rep, {rep.axis, sp})
    if not sp and {"gnss_lat_deg", "gnss_lon_deg"} <= {c["name"] for c in chans}:
        out["speed_from_positions"] = True
    out["channels"] = chans
    return out


def format_report(rep: FileReport) -> str:
    lines = [f"{rep.path}", f"  encoding: {rep.encoding}; delimiter {rep.delimiter!r}; header row: line "
             f"{rep.header_index + 1}" + (f" (after {len(rep.preamble)} preamble line(s))" if rep.preamble else "")]
    for p in rep.preamble[:5]:
        lines.append(f"    preamble: {p[:100]}")
    lines.append(f"  columns ({len(rep.columns)}, types from the first {rep.n_rows_sampled} rows):")
    lines += [f"    {c!r}: {t}" for c, t in rep.columns.items()]
    if rep.axis is None:
        lines.append("  axis: none found (give time: or sample_rate_Hz: in the map)")
    elif rep.axis_unit == "distance":
        lines.append(f"  axis: distance {rep.axis!r} (no time column: distance-referenced, needs a speed)")
    else:
        rate = f"{rep.rate_Hz:.3f} Hz, jitter {rep.jitter_pct:.1f} %" if rep.rate_Hz else "rate unknown"
        lines.append(f"  axis: time {rep.axis!r} [{rep.axis_unit}], {rate}")
    lines.append(f"  all-NaN columns: {', '.join(rep.all_nan) if rep.all_nan else 'none'}")
    return "\n".join(lines)
