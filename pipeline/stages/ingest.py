"""Stage ``ingest``: simulator runs and vehicle logger runs into one partitioned dataset.

``adhesion ingest INPUT... --dataset DIR [--source sim|vehicle] [--channel-map FILE]
[--config configs/ingest.yaml]``

Inputs are files or folders (recursed, sorted). Each input is either ingested
(one run version plus a catalogue row) or rejected (a line in
``DIR/rejects.jsonl``, also printed); raw inputs are only read. Exit 1 when any
input was rejected. The work is :mod:`pipeline.ingestion`; the layout
:mod:`pipeline.dataset`; the formats :mod:`pipeline.adapters`.
"""

from __future__ import annotations

import argparse
import sys

from pipeline.adapters import load_channel_map
from pipeline.ingestion import DEFAULT_CONFIG, load_ingest_config, run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders (recursed)")
    parser.add_argument("--dataset", required=True, metavar="DIR", help="dataset folder (created if absent)")
    parser.add_argument("--source", choices=("sim", "vehicle"), default=None,
                        help="input kind (default: sim for Parquet files with simulator metadata, else vehicle)")
    parser.add_argument("--channel-map", metavar="FILE", default=None,
                        help="YAML channel map for vehicle inputs (configs/channels/*.yaml)")
    parser.add_argument("--config", metavar="FILE", default=str(DEFAULT_CONFIG), help="ingest settings YAML")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_ingest_config(args.config)
    cmap = load_channel_map(args.channel_map) if args.channel_map else None
    summary = run(cfg, args.inputs, args.dataset, source=args.source, channel_map=cmap)
    print(f"{len(summary.ingested)} ingested, {len(summary.duplicates)} skipped as duplicates, "
          f"{len(summary.rejected)} rejected")
    for rec in summary.rejected:
        col = f" [column {rec['column']}]" if rec.get("column") else ""
        print(f"  rejected {rec['file']}: {rec['error_class']}{col}: {rec['message']}", file=sys.stderr)
    return 1 if summary.rejected else 0
