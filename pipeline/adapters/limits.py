"""Caps that keep ingest memory bounded whatever the input (a clock jump of days, a binary tail).

The line-length cap of text inputs is in :mod:`pipeline.adapters.csvcheck`; this module holds
the checks on decoded samples.
"""

from __future__ import annotations

import numpy as np

from pipeline.adapters.base import TimeOrderError


def check_record_gap(t: np.ndarray, prev_t: float | None, row_offset: int, cfg,
                     file: str | None) -> None:
    """Raise :class:`TimeOrderError` at a clock jump longer than ``max_record_gap_s``.

    A jump of days would otherwise become millions of NaN rows on the output grid (and
    memory without bound); such a file is rejected naming the row and both times.
    """
    full = t if prev_t is None else np.concatenate([[prev_t], t])
    big = np.flatnonzero(np.diff(full) > cfg.max_record_gap_s)
    if big.size:
        i = big[0]
        row = row_offset + i + (0 if prev_t is None else -1) + 2
        raise TimeOrderError(file, f"time jumps {full[i + 1] - full[i]:.6g} s at data row {row} ({float(full[i])!r} s -> "
                             f"{float(full[i + 1])!r} s), over max_record_gap_s = {cfg.max_record_gap_s:g} s: split the "
                             f"recording there or raise the cap", column="time_s")
