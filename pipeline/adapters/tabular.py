"""Adapters: channel-mapped CSV and Parquet logger files, read in chunks.

The channel map (:class:`~pipeline.adapters.base.ChannelMap`) names the source
columns; each chunk comes out with canonical SI names: ``time_s``,
``speed_m_s`` and/or ``distance_m``, the mapped channels and, when the map has
a ``label_column``, ``adhesion_level`` (float while resampling, -1 unknown).
"""

from __future__ import annotations

import itertools
import re
from datetime import date as _date
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from pipeline.adapters.base import (
    ChannelMap, CorruptFileError, EmptyFileError, IngestError, MissingColumnError, NonNumericError,
    SourceRun, SpeedDistanceError, check_kind, register, safe_id,
)
from pipeline.adapters.csvcheck import check_rows, read_head
from pipeline.adapters.orientation import apply_orientation
from pipeline.adapters.kinematics import DistanceClock, SpeedDistanceCheck, speed_from_positions
from pipeline.adapters.sim import open_parquet
from pipeline.adapters.textfields import (
    EpochAxis, fields_from, parse_chainage, parse_coordinate, parse_iso_ns, path_text, strip_values,
)
from railsim.params import AdhesionLevel


def metadata_fields(path: Path, cmap: ChannelMap, preamble: str = "", first_date: str | None = None) -> dict:
    """Run metadata found in the input: ``path_fields`` on its path, overridden by ``preamble`` fields.

    ``first_date`` (the UTC date of the first epoch/ISO sample) is the date when neither gives one.
    """
    where = cmap.source_path or "<channel map>"
    out = {} if first_date is None else {"date": first_date}
    for key, text in (("path_fields", path_text(path)), ("preamble", preamble)):
        try:
            out.update(fields_from(getattr(cmap, key), text))
        except ValueError as exc:
            raise IngestError(path, f"{key} of {where}: {exc}") from None
    return out


def vehicle_metadata(path: Path, cmap: ChannelMap, date: str | None = None, fields: dict | None = None) -> dict:
    """Run metadata of a logger file: vehicle, section, date.

    Date: ``date`` (the adapter's), else the map's ``date``, else ``fields`` (preamble, path
    patterns, first epoch sample; :func:`metadata_fields`), else ``date_regex`` on the file name.
    Vehicle and section: ``fields``, else the map's.
    """
    fields = fields or {}
    if date is None:
        date = cmap.date or fields.get("date")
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
    vehicle = fields.get("vehicle", cmap.vehicle)
    try:
        vehicle_id = safe_id(vehicle)
    except ValueError as exc:
        raise IngestError(path, f"bad vehicle: {exc}") from None
    return {"source": "vehicle", "vehicle": vehicle_id, "section": fields.get("section", cmap.section),
            "date": date, "channel_map": cmap.source_path, "base_run_id": safe_id(f"{vehicle}_{run_name(path, cmap)}"),
            "channel_sources": channel_sources(cmap)}


def run_name(path: Path, cmap: ChannelMap) -> str:
    """The run's name: the file stem, or (``run_id_from: folder``, and for recordings) the folder name."""
    if cmap.run_id_from == "folder" or cmap.recording is not None:
        return path.name if path.is_dir() else path.parent.name
    return path.stem


def channel_sources(cmap: ChannelMap) -> dict[str, str]:
    """Canonical name -> source column, for messages that name the file's column."""
    out = {"time_s": cmap.time.source} if cmap.time is not None else {}
    for spec, name in ((cmap.speed, "speed_m_s"), (cmap.distance, "distance_m")):
        if spec is not None:
            out[name] = spec.source
    out.update({c.name: c.source for c in cmap.channels})
    return out


def _numeric(col: pd.Series, path: Path, name: str, row_offset: int) -> np.ndarray:
    if pd.api.types.is_bool_dtype(col):
        raise NonNumericError(path, f"boolean values (True/False) from data row {row_offset + 1}: a channel "
                              f"must be numeric (map a flag column through label_column or not at all)", column=name)
    if pd.api.types.is_numeric_dtype(col):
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


def _parsed(col: pd.Series, fmt: str, path: Path, name: str, row_offset: int, strip: str) -> np.ndarray:
    """One source column as numbers by its map ``format`` (number, chainage, coordinate)."""
    col = strip_values(col, strip)
    if fmt == "number":
        return _numeric(col, path, name, row_offset)
    value, bad = (parse_chainage if fmt == "chainage" else parse_coordinate)(col)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise NonNumericError(path, f"value {col.iloc[i]!r} at data row {row_offset + i + 1} is not a {fmt} "
                              f"({int(bad.sum())} such value(s) in this chunk)", column=name)
    return value


def _time(raw: pd.DataFrame, cmap: ChannelMap, factor: float, path: Path, row_offset: int,
          axis: EpochAxis | None) -> np.ndarray:
    spec = cmap.time
    col = strip_values(raw[spec.source], cmap.value_strip)
    if not spec.absolute:
        return _numeric(col, path, spec.source, row_offset) * factor
    axis = axis or EpochAxis(factor)
    if spec.format == "iso":
        ns, bad = parse_iso_ns(col, spec.timezone)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise NonNumericError(path, f"value {col.iloc[i]!r} at data row {row_offset + i + 1} is not an ISO "
                                  f"8601 time ({int(bad.sum())} such value(s) in this chunk)", column=spec.source)
        return axis.from_ns(ns)
    if col.dtype.kind in "iu" and not col.isna().any():
        return axis.from_numbers(col.to_numpy())  # integer epochs (ns) stay exact
    return axis.from_numbers(_numeric(col, path, spec.source, row_offset))


def map_chunk(raw: pd.DataFrame, cmap: ChannelMap, factors: dict[str, float], path: Path,
              row_offset: int, axis: EpochAxis | None = None, clock: DistanceClock | None = None) -> pd.DataFrame:
    """Rename, convert and scale one raw chunk to canonical SI columns.

    ``axis`` carries the origin of epoch / ISO times from chunk to chunk, ``clock`` the time of
    distance-referenced rows (no time column: time from distance and speed).
    """
    out = {}
    strip = cmap.value_strip
    for spec, name in ((cmap.speed, "speed_m_s"), (cmap.distance, "distance_m")):
        if spec is not None:
            out[name] = _parsed(raw[spec.source], spec.format, path, spec.source, row_offset, strip) * factors[name]
    if cmap.distance_step_m is not None:
        out["distance_m"] = (row_offset + np.arange(len(raw))) * cmap.distance_step_m
    if cmap.time is not None:
        time_s = _time(raw, cmap, factors["time_s"], path, row_offset, axis)
    elif cmap.sample_rate_Hz is not None:
        time_s = (row_offset + np.arange(len(raw))) / cmap.sample_rate_Hz
    else:
        time_s = (clock or DistanceClock())(out["distance_m"], out["speed_m_s"])
    out = {"time_s": time_s, **out}
    for c in cmap.channels:
        out[c.name] = _parsed(raw[c.source], c.format, path, c.source, row_offset, strip) * factors[c.name]
    if cmap.label_column:
        out["adhesion_level"] = _labels(raw[cmap.label_column], path, cmap.label_column)
    frame = pd.DataFrame(out)
    if getattr(cmap, "orientation", None) is not None:
        try:
            frame, _ = apply_orientation(frame, cmap.orientation, 0.0)
        except ValueError as exc:
            raise IngestError(path, str(exc)) from None
    return frame


def derived(frames: Iterator[pd.DataFrame], cmap: ChannelMap, path: Path) -> Iterator[pd.DataFrame]:
    """Speed from GNSS positions (``speed_from_positions``, each row a fix), and the check that a
    speed column and a distance column agree (time-referenced maps with both)."""
    both = cmap.speed is not None and (cmap.distance is not None or cmap.distance_step_m is not None)
    check = SpeedDistanceCheck(cmap.speed_distance_tolerance) if both and not cmap.distance_referenced else None
    prev = None
    for f in frames:
        if cmap.speed is None and cmap.speed_from_positions and len(f):
            cols = [f["time_s"].to_numpy(float), f["gnss_lat_deg"].to_numpy(float), f["gnss_lon_deg"].to_numpy(float)]
            full = [np.concatenate([[p], c]) for p, c in zip(prev, cols)] if prev is not None else cols
            v = speed_from_positions(*full)
            f.insert(1, "speed_m_s", v[1:] if prev is not None else v)
            prev = [c[-1] for c in cols]
        if check is not None:
            check.add(f["time_s"].to_numpy(float), f["speed_m_s"].to_numpy(float), f["distance_m"].to_numpy(float))
        yield f
    if check is not None:
        try:
            check.check(str(path))
        except IngestError as exc:
            raise SpeedDistanceError(path, exc.problem, column=cmap.speed.source) from None


def require_columns(path: Path, present, cmap: ChannelMap, what: str = "column") -> None:
    """Raise :class:`MissingColumnError` naming every source column the map needs but the file lacks."""
    missing = [c for c in cmap.source_columns() if c not in set(present)]
    if missing:
        raise MissingColumnError(path, f"{what}(s) {', '.join(map(repr, missing))} named by the channel map "
                                 f"{cmap.source_path} not in the file (it has: {', '.join(map(str, present))})",
                                 column=missing[0])


def _text_columns(cmap: ChannelMap) -> list[str]:
    """Source columns read as text (ISO times, chainage, coordinates, values with stray characters)."""
    specs = [c for c in (cmap.time, cmap.speed, cmap.distance) if c is not None] + list(cmap.channels)
    if cmap.value_strip:
        return [s.source for s in specs]
    return [s.source for s in specs if s.format != "number"]


@register("csv", (".csv", ".txt"))
def open_csv(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """A channel-mapped CSV file, checked row by row (:mod:`pipeline.adapters.csvcheck`), then streamed
    in chunks of ``chunk_rows`` rows."""
    check_kind(path, ("text",), "CSV")
    head = read_head(path, cmap)
    require_columns(path, head.header, cmap)
    if check_rows(path, cmap, head) == 0:
        raise EmptyFileError(path, "CSV has a header but no data rows")
    factors = cmap.factors()
    cols = cmap.source_columns()
    axis = EpochAxis(factors["time_s"]) if cmap.time is not None and cmap.time.absolute else None
    clock = DistanceClock() if cmap.distance_referenced else None

    def chunks() -> Iterator[pd.DataFrame]:
        offset = 0
        try:
            reader = pd.read_csv(path, sep=cmap.csv_delimiter, usecols=cols, chunksize=chunk_rows, engine="c",
                                 skiprows=head.header_index, encoding="utf-8-sig",
                                 dtype={c: str for c in _text_columns(cmap)})
            for raw in reader:
                yield map_chunk(raw, cmap, factors, path, offset, axis, clock)
                offset += len(raw)
        except (pd.errors.ParserError, UnicodeDecodeError) as exc:
            raise CorruptFileError(path, f"malformed CSV after data row {offset}: {exc}") from None

    stream = derived(chunks(), cmap, path)
    first = next(stream)  # the first epoch sample gives the date
    fields = metadata_fields(path, cmap, head.preamble, axis.date if axis else None)
    meta = vehicle_metadata(path, cmap, fields=fields)
    if axis is not None:
        meta["time_origin_utc"] = axis.origin_utc
    return SourceRun(source="vehicle", metadata=meta, chunks=itertools.chain([first], stream),
                     sample_rate_Hz=cmap.sample_rate_Hz)


@register("parquet", (".parquet", ".pq"))
def open_table_parquet(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """A channel-mapped logger Parquet file, streamed in record batches."""
    pf = open_parquet(path)
    require_columns(path, pf.schema_arrow.names, cmap)
    if pf.metadata.num_rows == 0:
        raise EmptyFileError(path, "Parquet file has no rows")
    factors = cmap.factors()
    axis = EpochAxis(factors["time_s"]) if cmap.time is not None and cmap.time.absolute else None
    clock = DistanceClock() if cmap.distance_referenced else None

    def chunks() -> Iterator[pd.DataFrame]:
        offset = 0
        try:
            for batch in pf.iter_batches(batch_size=chunk_rows, columns=cmap.source_columns()):
                raw = batch.to_pandas()
                yield map_chunk(raw, cmap, factors, path, offset, axis, clock)
                offset += len(raw)
        except OSError as exc:
            raise CorruptFileError(path, f"corrupt Parquet data after row {offset}: {exc}") from None

    return SourceRun(source="vehicle", metadata=vehicle_metadata(path, cmap, fields=metadata_fields(path, cmap)),
                     chunks=derived(chunks(), cmap, path), sample_rate_Hz=cmap.sample_rate_Hz)
