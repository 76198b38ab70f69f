"""Benchmark: the strict CSV pre-pass (row widths, NUL bytes, UTF-8, line cap) against pandas' own read.

    .venv/bin/python bench/csv_check.py [--rows 400000]

Writes a synthetic logger CSV (the example map's five columns) and times, in this run,
``pipeline.adapters.csvcheck.check_rows`` (the pass ingest adds before parsing) and
``pd.read_csv`` of the same file (the parse ingest does anyway). Prints rows/s of each and
the ratio: the pre-pass's cost relative to the parse. Numbers are noisy on a shared machine.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "pipeline"))

from pipeline.adapters import load_channel_map  # noqa: E402
from pipeline.adapters.csvcheck import check_rows, read_head  # noqa: E402
from test_ingest_support import logger_frame, write_map  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=400_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        path = d / "log_2026-12-01.csv"
        logger_frame(rate_Hz=500.0, duration_s=args.rows / 500.0).to_csv(path, index=False)
        cmap = load_channel_map(write_map(d / "map.yaml"))
        t0 = time.perf_counter()
        n = check_rows(path, cmap, read_head(path, cmap))
        t_check = time.perf_counter() - t0
        t0 = time.perf_counter()
        pd.read_csv(path)
        t_pandas = time.perf_counter() - t0
        mb = path.stat().st_size / 2**20
    print(f"{n} rows, {mb:.1f} MB: strict pre-pass {n / t_check:,.0f} rows/s ({t_check:.2f} s), "
          f"pandas read_csv {n / t_pandas:,.0f} rows/s ({t_pandas:.2f} s); pre-pass / parse time = "
          f"{t_check / t_pandas:.2f}")


if __name__ == "__main__":
    main()
