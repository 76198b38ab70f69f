"""Adapter: the simulator's Parquet run files (docs/contracts.md section 1).

They are already on the 100 Hz grid in SI units; every column is kept (truth
included). Metadata comes from the schema key ``adhesion``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.adapters.base import (
    CorruptFileError, EmptyFileError, MissingColumnError, SourceRun, check_kind, register,
)
from pipeline.storage import METADATA_KEY

REQUIRED_COLUMNS = ("time_s", "distance_m", "speed_m_s")
REQUIRED_METADATA = ("run_id", "section")


def open_parquet(path: Path) -> pq.ParquetFile:
    """Open a Parquet file; truncated or corrupt files raise :class:`CorruptFileError`."""
    check_kind(path, ("parquet",), "Parquet")
    try:
        # no pre-buffering: with it, Arrow keeps whole column chunks and RSS grows with the file
        return pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
    except Exception as exc:  # pyarrow raises ArrowInvalid / OSError for truncated footers
        raise CorruptFileError(path, f"truncated or corrupt Parquet: {exc}") from None


def sim_metadata(pf: pq.ParquetFile) -> dict | None:
    """The ``adhesion`` run metadata of a Parquet file, or ``None``."""
    raw = (pf.schema_arrow.metadata or {}).get(METADATA_KEY)
    return json.loads(raw) if raw else None


@register("sim", (".parquet", ".pq"))
def open_sim(path: Path, channel_map=None, chunk_rows: int = 200_000) -> SourceRun:
    """A simulator run file as a :class:`SourceRun` (no resampling; its chunks are ``pyarrow.RecordBatch``)."""
    pf = open_parquet(path)
    meta = sim_metadata(pf)
    if meta is None:
        raise MissingColumnError(path, "no 'adhesion' run metadata in the Parquet schema: not a simulator run "
                                 "(ingest it with --source vehicle --channel-map FILE)")
    missing = [k for k in REQUIRED_METADATA if not meta.get(k)]
    if missing:
        raise MissingColumnError(path, f"run metadata lacks {', '.join(missing)}")
    names = pf.schema_arrow.names
    for col in REQUIRED_COLUMNS:
        if col not in names:
            raise MissingColumnError(path, "required column missing from the simulator run", column=col)
    if pf.metadata.num_rows == 0:
        raise EmptyFileError(path, "Parquet file has no rows")

    def chunks():
        try:
            # Arrow record batches: ingest writes them without a pandas round trip (adapters.arrow_chunks)
            yield from pf.iter_batches(batch_size=chunk_rows)
        except OSError as exc:
            raise CorruptFileError(path, f"corrupt Parquet data: {exc}") from None

    meta = {**meta, "source": "sim"}
    return SourceRun(source="sim", metadata=meta, chunks=chunks(), resample=False,
                     sample_rate_Hz=float(meta.get("sample_rate_Hz", 100.0)))
