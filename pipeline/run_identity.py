"""Run identity: which ``run_id`` and ``version`` an ingested input gets.

Each input has a *source identity* (``source_key``): the simulator's raw
``run_id`` for a simulator run, or the vehicle plus the resolved input path for
a logger file. Versions only ever link inputs with the same source identity: a
changed file is version 2 of its run, with the same ``run_id``. A new source
gets its sanitised name as ``run_id`` unless that is not a faithful copy of the
raw name (characters replaced, or too long) or another source already holds it;
then a short hash of the raw source identity is appended, so two sources never
share a ``run_id`` and the same source always gets the same suffix.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pandas as pd

from pipeline.adapters.base import safe_id

#: a run_id is at most this long (file names are limited to 255 bytes)
MAX_ID_CHARS = 96
HASH_CHARS = 10


def source_key(source: str, raw_id: str, path: Path, vehicle: str | None = None) -> str:
    """The source identity of one input.

    Parameters
    ----------
    source : ``sim`` or ``vehicle``
    raw_id : the simulator run id as written in the file's metadata (sim only)
    path : the input file
    vehicle : the raw vehicle name of the channel map (vehicle only)
    """
    if source == "sim":
        return f"sim:{raw_id}"
    return f"vehicle:{vehicle}:{os.path.realpath(path)}"


def _digest(key: str, n: int) -> str:
    return hashlib.sha256(key.encode("utf-8", "surrogatepass")).hexdigest()[:n]


def assign(catalogue: pd.DataFrame, key: str, raw_name: str, base: str | None = None) -> tuple[str, str, int]:
    """``(run_id, base_run_id, version)`` for an input of source identity ``key``.

    ``raw_name`` is the name before sanitising; ``base`` its sanitised form (default
    ``safe_id(raw_name)``). Rows of the catalogue without a ``source_key`` (written
    before it existed) count as the same source when their ``base_run_id`` matches.
    """
    base = safe_id(raw_name) if base is None else base
    cat = catalogue if len(catalogue) else None
    if cat is not None:
        keys = cat["source_key"] if "source_key" in cat else pd.Series([None] * len(cat), index=cat.index)
        mine = (keys == key) | (keys.isna() & (cat["base_run_id"] == base))
        if mine.any():
            rows = cat[mine].sort_values("version", kind="stable")  # legacy rows: version 1 has the plain id
            return str(rows["run_id"].iloc[0]), str(rows["base_run_id"].iloc[0]), int(rows["version"].max()) + 1
        taken = set(cat["run_id"].astype(str))
    else:
        taken = set()
    faithful = base == raw_name and len(base) <= MAX_ID_CHARS
    stem = base[:MAX_ID_CHARS].rstrip("-")
    candidates = ([base] if faithful else []) + [f"{stem}-{_digest(key, n)}" for n in range(HASH_CHARS, 65, 6)]
    for run_id in candidates:  # another source holds it: a longer hash of this source's identity
        if run_id not in taken:
            return run_id, base, 1
    raise ValueError(f"cannot find a free run_id for {raw_name!r}")
