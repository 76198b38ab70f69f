"""Adapters: channel-mapped CSV and Parquet logger files, read in chunks.

The channel map (:class:`~pipeline.adapters.base.ChannelMap`) names the source
columns; each chunk comes out with canonical SI names: ``time_s``,
``speed_m_s`` and/or ``distance_m``, the mapped channels and, when the map has
a ``label_column``, ``adhesion_level`` (float while resampling, -1 unknown).
"""

from __future__ import annotations

import re
from datetime import date as _date
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from pipeline.adapters.base import (
    ChannelMap, CorruptFileError, EmptyFileError, IngestError, MissingColumnError, NonNumericError,
    SourceRun, check_kind, register, safe_id,
)
from pipeline.adapters.sim import open_parquet
from railsim.params import AdhesionLevel


def vehicle_metadata(path: Path, cmap: ChannelMap, date: str | None = None) -> dict:
    """Run metadata of a logger file: vehicle, section, date (map, file name or ``date``)."""
    if date is None:
        date = cmap.date
    if date is None:
        m = re.search(cmap.date_regex, path.name)
        if not m:
            raise IngestError(path, f"no date: the channel map {cmap.source_path} has no 'date' and the file "
                              f"name does not match date_regex {cmap.date_regex!r}")
        date = "-".join(m.groups()[:3])
    try:
        date = _date.fromisoformat(date).isoformat()
    except ValueError:
        raise IngestError(path, f"bad date {date!r}: expected YYYY-MM-DD") from None
    return {"source": "vehicle", "vehicle": safe_id(cmap.vehicle), "section": cmap.section, "date": date,
            "channel_map": cmap.source_path, "base_run_id": safe_id(f"{cmap.vehicle}_{path.stem}")}


def _numeric(col: pd.Series, path: Path, name: str, row_offset: int) -> np.ndarray:
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return col.to_numpy(dtype=float)
    num = pd.to_numeric(col, errors="coerce")
    bad = np.flatnonzero(col.notna().to_numpy() & num.isna().to_numpy())
    if bad.size:
        i = bad[0]
        raise NonNumericError(path, f"non-numeric value {col.iloc[i]!r} at data row {row_offset + i + 1} "
                              f"({bad.size} such value(s) in this chunk)", column=name)
    return num.to_numpy(dtype=float)


def _labels(col: pd.Series, path: Path, name: str) -> np.ndarray:
    out = np.full(len(col), -1.0)
    for value in pd.unique(col.dropna()):
        try:
            level = AdhesionLevel.parse(int(value) if isinstance(value, (int, np.integer, float, np.floating))
                                        and float(value).is_integer() else value)
        except (ValueError, TypeError) as exc:
            raise NonNumericError(path, f"bad adhesion label: {exc}", column=name) from None
        out[(col == value).to_numpy()] = float(level)
    return out


def map_chunk(raw: pd.DataFrame, cmap: ChannelMap, factors: dict[str, float], path: Path,
              row_offset: int) -> pd.DataFrame:
    """Rename, convert and scale one raw chunk to canonical SI columns."""
    out = {}
    if cmap.time is not None:
        out["time_s"] = _numeric(raw[cmap.time.source], path, cmap.time.source, row_offset) * factors["time_s"]
    else:
        out["time_s"] = (row_offset + np.arange(len(raw))) / cmap.sample_rate_Hz
    for spec, name in ((cmap.speed, "speed_m_s"), (cmap.distance, "distance_m")):
        if spec is not None:
            out[name] = _numeric(raw[spec.source], path, spec.source, row_offset) * factors[name]
    for c in cmap.channels:
        out[c.name] = _numeric(raw[c.source], path, c.source, row_offset) * factors[c.name]
    if cmap.label_column:
        out["adhesion_level"] = _labels(raw[cmap.label_column], path, cmap.label_column)
    return pd.DataFrame(out)


def require_columns(path: Path, present, cmap: ChannelMap, what: str = "column") -> None:
    """Raise :class:`MissingColumnError` naming every source column the map needs but the file lacks."""
    missing = [c for c in cmap.source_columns() if c not in set(present)]
    if missing:
        raise MissingColumnError(path, f"{what}(s) {', '.join(map(repr, missing))} named by the channel map "
                                 f"{cmap.source_path} not in the file (it has: {', '.join(map(str, present))})",
                                 column=missing[0])


@register("csv", (".csv", ".txt"))
def open_csv(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """A channel-mapped CSV file, streamed in chunks of ``chunk_rows`` rows."""
    check_kind(path, ("text",), "CSV")
    try:
        header = pd.read_csv(path, sep=cmap.csv_delimiter, nrows=0).columns.tolist()
    except pd.errors.EmptyDataError:
        raise EmptyFileError(path, "CSV has no header line") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise CorruptFileError(path, f"cannot parse CSV header: {exc}") from None
    require_columns(path, header, cmap)
    factors = cmap.factors()
    cols = cmap.source_columns()

    def chunks() -> Iterator[pd.DataFrame]:
        offset = 0
        try:
            reader = pd.read_csv(path, sep=cmap.csv_delimiter, usecols=cols, chunksize=chunk_rows,
                                 engine="c")
            for raw in reader:
                yield map_chunk(raw, cmap, factors, path, offset)
                offset += len(raw)
        except pd.errors.ParserError as exc:
            raise CorruptFileError(path, f"malformed CSV after data row {offset}: {exc}") from None
        if offset == 0:
            raise EmptyFileError(path, "CSV has a header but no data rows")

    return SourceRun(source="vehicle", metadata=vehicle_metadata(path, cmap), chunks=chunks(),
                     sample_rate_Hz=cmap.sample_rate_Hz)


@register("parquet", (".parquet", ".pq"))
def open_table_parquet(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """A channel-mapped logger Parquet file, streamed in record batches."""
    pf = open_parquet(path)
    require_columns(path, pf.schema_arrow.names, cmap)
    if pf.metadata.num_rows == 0:
        raise EmptyFileError(path, "Parquet file has no rows")
    factors = cmap.factors()

    def chunks() -> Iterator[pd.DataFrame]:
        offset = 0
        try:
            for batch in pf.iter_batches(batch_size=chunk_rows, columns=cmap.source_columns()):
                raw = batch.to_pandas()
                yield map_chunk(raw, cmap, factors, path, offset)
                offset += len(raw)
        except OSError as exc:
            raise CorruptFileError(path, f"corrupt Parquet data after row {offset}: {exc}") from None

    return SourceRun(source="vehicle", metadata=vehicle_metadata(path, cmap), chunks=chunks(),
                     sample_rate_Hz=cmap.sample_rate_Hz)
