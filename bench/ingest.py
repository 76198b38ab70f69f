"""Benchmark: ingest throughput and peak memory against plain pandas, CSV and Parquet inputs.

    .venv/bin/python bench/ingest.py [--rows 400000] [--rate-Hz 500]

For each input format it writes a synthetic logger file (the example channel
map's columns: t [ms], v_kmh, acc_bogie1_y [g], gyro_bogie1_z [deg/s], adhesion
label) at 1x and 4x ``--rows`` and runs, each in a fresh subprocess:

- ``ingest``: ``pipeline.ingestion.run`` (validate, anti-alias, resample to 100 Hz,
  flags, distance, partitioned write), streamed in ``chunk_rows`` chunks;
- ``pandas``: the obvious alternative, ``pd.read_csv(f).to_parquet(out)``
  (``pd.read_parquet(f).to_parquet(out)`` for Parquet input), which does none of that.

It prints input rows/s, the ratio ingest/pandas, and peak memory: peak RSS of
the subprocess (``resource.getrusage``) above its RSS after imports, and the
tracemalloc peak (numpy/pandas allocations; Arrow's own pool is not traced).
Flat memory means the 4x peak is close to the 1x peak. Numbers are noisy on a
shared machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

MAP = """format: table
vehicle: bench
section: B01
date: "2026-12-01"
time: {source: t, unit: ms}
speed: {source: v_kmh, unit: km_h}
label_column: adhesion
channels:
  - {source: acc_bogie1_y, name: bogie1_lateral_acc_m_s2, unit: g}
  - {source: gyro_bogie1_z, name: bogie1_yaw_rate_rad_s, unit: deg_s}
"""


def make_input(path: Path, rows: int, rate_Hz: float, fmt: str) -> None:
    """Write ``rows`` logger rows in blocks, so the generator itself stays small."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(1)
    block = 200_000
    writer = None
    for start in range(0, rows, block):
        n = min(block, rows - start)
        t = (start + np.arange(n)) / rate_Hz
        df = pd.DataFrame({
            "t": t * 1e3, "v_kmh": 160.0 + np.sin(t / 50.0),
            "acc_bogie1_y": 0.05 * np.sin(2 * np.pi * 2.0 * t) + 0.01 * rng.standard_normal(n),
            "gyro_bogie1_z": 0.3 * rng.standard_normal(n),
            "adhesion": np.where((t // 100) % 2 == 0, "dry", "low"),
        })
        if fmt == "csv":
            df.to_csv(path, mode="w" if start == 0 else "a", header=start == 0, index=False)
        else:
            table = pa.Table.from_pandas(df, preserve_index=False)
            writer = writer or pq.ParquetWriter(path, table.schema)
            writer.write_table(table)
    if writer is not None:
        writer.close()


def child(mode: str, path: str, out: str) -> None:
    """Run one measurement and print a JSON line (called in a fresh interpreter)."""
    import tracemalloc

    import pandas as pd

    from pipeline import ingestion as ingest
    from pipeline.adapters import load_channel_map

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    t0 = time.perf_counter()
    if mode == "ingest":
        map_path = Path(out).parent / "map.yaml"
        map_path.write_text(MAP)
        s = ingest.run(ingest.load_ingest_config(), [path], out, source="vehicle",
                       channel_map=load_channel_map(map_path))
        assert len(s.ingested) == 1, s.rejected
    else:
        df = pd.read_csv(path) if path.endswith(".csv") else pd.read_parquet(path)
        df.to_parquet(out)
    dt = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": dt, "tracemalloc_peak_MB": peak / 2**20, "rss_above_imports_MB": (rss1 - rss0) / 1024,
                      "peak_rss_MB": rss1 / 1024}))


def measure(mode: str, path: Path, work: Path) -> dict:
    out = work / f"out_{mode}_{path.stem}"
    out.mkdir(exist_ok=True)
    target = str(out / "ds") if mode == "ingest" else str(out / "x.parquet")
    res = subprocess.run([sys.executable, __file__, "--child", mode, str(path), target],
                         capture_output=True, text=True, check=True, cwd=REPO)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=400_000, help="rows at 1x (default 400k = 800 s at 500 Hz)")
    ap.add_argument("--rate-Hz", type=float, default=500.0)
    ap.add_argument("--child", nargs=3, metavar=("MODE", "INPUT", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    print(f"ingest benchmark, {os.cpu_count()} CPUs; rows at 1x = {args.rows}, input {args.rate_Hz:g} Hz -> 100 Hz")
    print(f"{'input':8s} {'size':>4s} {'rows':>9s} {'MB':>6s} | {'ingest rows/s':>13s} {'pandas rows/s':>13s} "
          f"{'ratio':>6s} | {'ingest RSS+':>11s} {'pandas RSS+':>11s} {'ingest tm':>9s} {'pandas tm':>9s}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for fmt in ("csv", "parquet"):
            for mult in (1, 4):
                rows = args.rows * mult
                path = work / f"bench_{fmt}_{mult}x.{fmt}"
                make_input(path, rows, args.rate_Hz, fmt)
                mb = path.stat().st_size / 2**20
                a = measure("ingest", path, work)
                b = measure("pandas", path, work)
                print(f"{fmt:8s} {mult:>3d}x {rows:>9d} {mb:6.1f} | {rows / a['seconds']:13,.0f} "
                      f"{rows / b['seconds']:13,.0f} {b['seconds'] / a['seconds']:6.2f} | "
                      f"{a['rss_above_imports_MB']:9.0f}MB {b['rss_above_imports_MB']:9.0f}MB "
                      f"{a['tracemalloc_peak_MB']:7.0f}MB {b['tracemalloc_peak_MB']:7.0f}MB", flush=True)
    print("ratio = ingest throughput / pandas throughput (pandas does no validation or resampling); "
          "RSS+ = peak RSS above the RSS after imports; tm = tracemalloc peak")


if __name__ == "__main__":
    main()
