"""Adapter: MATLAB ``.mat`` files (v5 via :func:`scipy.io.loadmat`, v7.3/HDF5 via h5py).

Each source name of the channel map is a variable holding a vector (row or
column); all vectors must have the same length. The file is read whole (MAT
files are not streamable), then handed on as one chunk.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import scipy.io

from pipeline.adapters.base import (
    ChannelMap, CorruptFileError, EmptyFileError, IngestError, MissingVariableError, SourceRun, check_kind, register,
    sniff,
)
from pipeline.adapters.tabular import map_chunk, metadata_fields, vehicle_metadata


def _read_v5(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    try:
        data = scipy.io.loadmat(path, variable_names=names, squeeze_me=True)
    except Exception as exc:
        raise CorruptFileError(path, f"cannot read MAT v5 file: {exc}") from None
    return {k: v for k, v in data.items() if not k.startswith("__")}


def _read_v73(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    try:
        with h5py.File(path, "r") as f:
            return {k: np.asarray(f[k]).squeeze() for k in names if k in f and isinstance(f[k], h5py.Dataset)}
    except OSError as exc:
        raise CorruptFileError(path, f"cannot read MAT v7.3 (HDF5) file: {exc}") from None


@register("mat", (".mat",))
def open_mat(path: Path, cmap: ChannelMap, chunk_rows: int = 200_000) -> SourceRun:
    """A channel-mapped MATLAB file as one chunk."""
    check_kind(path, ("mat5", "mat73"), "MATLAB .mat")
    names = cmap.source_columns()
    data = _read_v73(path, names) if sniff(path) == "mat73" else _read_v5(path, names)
    missing = [n for n in names if n not in data]
    if missing:
        raise MissingVariableError(path, f"variable(s) {', '.join(map(repr, missing))} named by the channel map "
                                   f"{cmap.source_path} not in the .mat file (it has: {', '.join(sorted(data))})",
                                   column=missing[0])
    lengths = {}
    for n in names:
        v = np.asarray(data[n])
        if v.ndim > 1:
            raise IngestError(path, f"variable is {v.ndim}-D {v.shape}, expected a vector", column=n)
        data[n] = np.atleast_1d(v)
        lengths[n] = data[n].size
    if len(set(lengths.values())) > 1:
        raise IngestError(path, f"variables have different lengths: {lengths}", column=max(lengths, key=lengths.get))
    raw = pd.DataFrame({n: data[n] for n in names})
    if len(raw) == 0:
        raise EmptyFileError(path, "the .mat variables are empty")
    chunk = map_chunk(raw, cmap, cmap.factors(), path, 0)
    meta = vehicle_metadata(path, cmap, fields=metadata_fields(path, cmap))
    return SourceRun(source="vehicle", metadata=meta, chunks=iter([chunk]), sample_rate_Hz=cmap.sample_rate_Hz)
