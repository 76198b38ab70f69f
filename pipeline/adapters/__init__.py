"""Input adapters: one module per raw format, registered by name.

``sim`` (simulator Parquet runs), ``csv`` and ``parquet`` (channel-mapped logger
tables), ``mat`` (MATLAB v5 / v7.3), ``eth_imu_gnss`` (ETH-PBL IMU + GNSS logger),
``recording`` (a folder of per-sensor CSV files, e.g. a phone sensor-logger export).
A channel map with ``format: table`` picks ``csv``/``parquet``/``mat`` by the
file's extension. To add a logger: write ``pipeline/adapters/<name>.py`` with a
function decorated by ``@register("<name>", (".ext",))`` and import it below.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.adapters.base import (  # noqa: F401
    ADAPTERS, ChannelMap, ChannelMapError, EmptyFileError, FormatMismatchError, IngestError, SourceRun, load_channel_map,
    register,
)
from pipeline.adapters import sim, tabular, matlab, eth_logger, recording  # noqa: F401,E402  (registration)

TABLE_FORMAT = "table"
ADAPTERS_BY_SUFFIX = {".csv": "csv", ".txt": "csv", ".parquet": "parquet", ".pq": "parquet", ".mat": "mat"}


def adapter_name(path: Path, source: str, cmap: ChannelMap | None) -> str:
    """Which adapter reads ``path`` (``source`` is ``sim`` or ``vehicle``)."""
    if source == "sim":
        return "sim"
    if cmap is None:
        if path.suffix.lower() in (".parquet", ".pq"):
            sim.open_parquet(path)  # empty / corrupt files say so first
        elif path.stat().st_size == 0:
            raise EmptyFileError(path, "file is empty (0 bytes)")
        raise IngestError(path, "not a simulator run, and a vehicle input needs a channel map (--channel-map FILE)")
    if cmap.format == TABLE_FORMAT:
        name = ADAPTERS_BY_SUFFIX.get(path.suffix.lower())
        if name is None:
            raise FormatMismatchError(path, f"unsupported file extension {path.suffix!r}; "
                                      f"known: {', '.join(sorted(ADAPTERS_BY_SUFFIX))}")
        return name
    return cmap.format


def open_input(path: Path, source: str, cmap: ChannelMap | None, chunk_rows: int) -> SourceRun:
    """Open ``path`` with its adapter (errors are :class:`IngestError`)."""
    fn, _ = ADAPTERS[adapter_name(path, source, cmap)]
    return fn(path, cmap, chunk_rows)
