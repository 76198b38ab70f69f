"""Simulator run chunks kept in Arrow from the input file to the dataset file (no pandas round trip).

A simulator run is already on the 100 Hz grid: ingest only checks it and adds ``run_id``. Turning each
Parquet batch into a DataFrame and back into an Arrow table cost about 14 of the default 212-run ingest's
28 CPU-s (cProfile: ``to_pandas``, ``Schema.from_pandas``, ``Table.from_pandas``). The functions here do
the same on the batch's columns:

- :func:`is_plain` says whether a batch can take this path: every column a float (32 or 64 bit), an
  integer or a boolean, integers and booleans without nulls, no ``run_id`` column, no repeated name and
  no pandas index stored as a column (``to_pandas`` makes that the index, which the pandas route drops).
  For such a batch ``batch.to_pandas()`` has one numeric numpy column per field, so the checks below
  see the values the pandas route sees; any other batch goes through pandas as before.
- :func:`columns` the float64 values of each column (nulls as NaN, as ``to_pandas`` gives them);
- :func:`check_ranges`, :func:`count_finite`: :func:`pipeline.adapters.normalise.check_ranges` and
  :meth:`~pipeline.adapters.normalise.FiniteCounter.add` on those arrays (same first column, row,
  value and message);
- :func:`table_with_run_id`: the table the pandas route writes (``Table.from_pandas`` of the frame with
  ``run_id`` added: NaN becomes null, ``run_id`` a string column), or None where the schema differs
  from ``schema`` (the caller then takes the pandas route, which casts or fails as before).

``tests/pipeline/test_ingest_arrow_chunks.py`` compares each with its pandas reference.
"""

from __future__ import annotations

import json
from typing import Iterable, Iterator, Mapping

import numpy as np
import pyarrow as pa

from pipeline.adapters import normalise
from pipeline.adapters.base import RangeError, SampleRateError
from pipeline.adapters.normalise import NormaliseConfig, check_time_order, range_for

RUN_ID = "run_id"


def _plain_type(t: pa.DataType) -> bool:
    return (pa.types.is_float32(t) or pa.types.is_float64(t) or pa.types.is_integer(t)
            or pa.types.is_boolean(t))


def is_plain(batch: pa.RecordBatch) -> bool:
    """True when ``batch`` can skip pandas (see the module docstring)."""
    names = batch.schema.names
    if RUN_ID in names or len(set(names)) != len(names) or _stored_index(batch.schema):
        return False
    for field, col in zip(batch.schema, batch.columns):
        if not _plain_type(field.type):
            return False
        if col.null_count and not pa.types.is_floating(field.type):
            return False
    return True


def _stored_index(schema: pa.Schema) -> bool:
    """True when the schema's pandas metadata names index columns stored as data (a written non-range index:
    ``to_pandas`` makes them the frame's index; a RangeIndex is kept as metadata only, a dict entry)."""
    raw = (schema.metadata or {}).get(b"pandas")
    if raw is None:
        return False
    try:
        index = json.loads(raw).get("index_columns", [])
    except (ValueError, AttributeError):
        return True  # unreadable pandas metadata: let pandas decide
    return any(isinstance(entry, str) for entry in index)


def columns(batch: pa.RecordBatch) -> dict[str, np.ndarray]:
    """Each column of a plain batch as float64 (nulls as NaN), in column order."""
    return {name: np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
            for name, col in zip(batch.schema.names, batch.columns)}


def check_ranges(cols: Mapping[str, np.ndarray], cfg: NormaliseConfig, file: str | None,
                 row_offset: int = 0) -> None:
    """Raise :class:`RangeError` naming the (first such) column, the first bad row and value."""
    for name, v in cols.items():
        rng = range_for(name, cfg)
        if rng is None:
            continue
        rows = np.flatnonzero((v < rng.min) | (v > rng.max))
        if rows.size:
            raise RangeError(file, f"{rows.size} value(s) outside the physical range [{rng.min}, {rng.max}], "
                             f"first {float(v[rows[0]])!r} at data row {row_offset + rows[0] + 1}", column=name)


def count_finite(counts: dict[str, int], cols: Mapping[str, np.ndarray]) -> None:
    """Add each column's number of finite values to ``counts`` (a :class:`FiniteCounter`'s)."""
    for name, v in cols.items():
        counts[name] = counts.get(name, 0) + int(np.isfinite(v).sum())


def table_with_run_id(batch: pa.RecordBatch, cols: Mapping[str, np.ndarray], run_id: str,
                      schema: pa.Schema | None = None) -> pa.Table | None:
    """The table of a plain batch plus a ``run_id`` column, as the pandas route builds it.

    ``cols`` are :func:`columns` of ``batch``. With ``schema`` (the file's, from the first batch),
    None when this batch's types differ from it.
    """
    arrays, fields = [], []
    for field, col in zip(batch.schema, batch.columns):
        if pa.types.is_floating(field.type):
            v = cols[field.name]
            if col.null_count or np.isnan(v).any():  # pandas' NaN is Arrow's null
                col = pa.array(v.astype(field.type.to_pandas_dtype(), copy=False), type=field.type,
                               from_pandas=True)
        arrays.append(col)
        fields.append(pa.field(field.name, field.type))
    arrays.append(pa.array(np.full(batch.num_rows, run_id, dtype=object), type=pa.string()))
    fields.append(pa.field(RUN_ID, pa.string()))
    out = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    if schema is not None:
        if not out.schema.equals(schema, check_metadata=False):
            return None
        out = out.replace_schema_metadata(schema.metadata)
    return out


def sim_frames(chunks: Iterable, cfg: NormaliseConfig, file: str, stats: dict) -> Iterator:
    """Check a simulator run's chunks (time order, the 100 Hz grid, ranges); yield them.

    ``chunks``: DataFrames or Arrow record batches. A plain batch (:func:`is_plain`) is yielded as
    ``(batch, columns(batch))``, any other chunk as a DataFrame. ``stats["counter"]`` (a
    :class:`~pipeline.adapters.normalise.FiniteCounter`) counts the finite values per column.
    """
    rate = cfg.target_rate_Hz
    prev_t, offset = None, 0
    for chunk in chunks:
        plain = isinstance(chunk, pa.RecordBatch) and is_plain(chunk)
        if isinstance(chunk, pa.RecordBatch) and not plain:
            chunk = chunk.to_pandas()
        cols = columns(chunk) if plain else None
        t = cols["time_s"] if plain else chunk["time_s"].to_numpy(dtype=float)
        check_time_order(t, prev_t, offset, file)
        full = t if prev_t is None else np.concatenate([[prev_t], t])
        off_grid = np.flatnonzero(np.abs(np.diff(full) * rate - 1.0) > 1e-6)
        if off_grid.size:
            raise SampleRateError(file, f"simulator run is not on the {rate:g} Hz grid (interval "
                                  f"{np.diff(full)[off_grid[0]]!r} s near data row {offset + off_grid[0] + 1})",
                                  column="time_s")
        if plain:
            check_ranges(cols, cfg, file, offset)
            count_finite(stats["counter"].counts, cols)
        else:
            normalise.check_ranges(chunk, cfg, file, offset)
            stats["counter"].add(chunk)
        prev_t, offset = float(t[-1]), offset + len(t)
        yield (chunk, cols) if plain else chunk
    stats["input_rate_Hz"] = rate
