"""Stage ``ingest``: simulator runs and vehicle logger runs into one partitioned dataset.

``adhesion ingest INPUT... --dataset DIR [--source sim|vehicle] [--channel-map FILE]
[--config configs/ingest.yaml]``

Inputs are files or folders (recursed, sorted). Each input is either ingested
(one run version plus a catalogue row) or rejected (a line in
``DIR/rejects.jsonl``, also printed); raw inputs are only read. Exit 1 when any
input was rejected; exit 75 when another ingest into the dataset holds its lock
longer than ``--lock-timeout-s``. The work is :mod:`pipeline.ingestion`; the layout
:mod:`pipeline.dataset`; the formats :mod:`pipeline.adapters`.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from pipeline.adapters import load_channel_map
from pipeline.ingestion import DEFAULT_CONFIG, load_ingest_config, run
from pipeline.locks import EXIT_LOCKED, LockedError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders (recursed)")
    parser.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (created if absent)")
    parser.add_argument("--source", choices=("sim", "vehicle"), default=None,
                        help="input kind (default: sim for Parquet files with simulator metadata, else vehicle)")
    parser.add_argument("--channel-map", metavar="FILE", default=None,
                        help="YAML channel map for vehicle inputs (configs/channels/*.yaml)")
    parser.add_argument("--config", metavar="FILE", default=str(DEFAULT_CONFIG), help="ingest settings YAML")
    parser.add_argument("--lock-timeout-s", type=float, default=None, metavar="S",
                        help="wait this long for another ingest into the dataset, then exit 75 "
                             "(default: lock_timeout_s of the config)")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_ingest_config(args.config)
    if args.lock_timeout_s is not None:
        cfg = replace(cfg, lock_timeout_s=args.lock_timeout_s)
    cmap = load_channel_map(args.channel_map) if args.channel_map else None
    try:
        summary = run(cfg, args.inputs, args.dataset, source=args.source, channel_map=cmap)
    except LockedError as exc:
        print(f"adhesion ingest: {exc}", file=sys.stderr)
        return EXIT_LOCKED
    print(f"{len(summary.ingested)} ingested, {len(summary.duplicates)} skipped as duplicates, "
          f"{len(summary.rejected)} rejected"
          + (f", {len(summary.skipped)} side file(s) skipped" if summary.skipped else ""))
    for name in summary.skipped:
        print(f"  skipped side file {name}")
    for rec in summary.rejected:
        col = f" [column {rec['column']}]" if rec.get("column") else ""
        print(f"  rejected {rec['file']}: {rec['error_class']}{col}: {rec['message']}", file=sys.stderr)
    return 1 if summary.rejected else 0
