"""Stage ``dataset``: check a dataset's catalogue against its run files, or rebuild it.

``adhesion dataset check DIR``   reports what disagrees (exit 0 when nothing, 1 otherwise)
``adhesion dataset repair DIR``  rebuilds ``catalogue.parquet`` from the run files and drops
                                 unreadable lines of ``rejects.jsonl`` (exit 0 when the result agrees;
                                 75 when an ingest holds the dataset lock longer than ``--lock-timeout-s``)

The work is :mod:`pipeline.dataset_check`; docs/ingest.md, "Check and repair".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.dataset_check import DEFAULT_LOCK_TIMEOUT_S, check, repair
from pipeline.locks import EXIT_LOCKED, LockedError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("check", "repair"), help="check: report; repair: rebuild the catalogue")
    parser.add_argument("dataset", metavar="DIR", help="dataset folder (adhesion ingest --dataset)")
    parser.add_argument("--lock-timeout-s", type=float, default=DEFAULT_LOCK_TIMEOUT_S, metavar="S",
                        help="repair: wait this long for a running ingest, then exit 75 (default: %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    dataset_dir = Path(args.dataset)
    if not dataset_dir.is_dir():
        raise FileNotFoundError(f"{dataset_dir}: no such dataset folder")
    if args.action == "check":
        rep = check(dataset_dir)
        print("\n".join(rep.lines()))
        return 0 if rep.ok else 1
    try:
        before, after = repair(dataset_dir, args.lock_timeout_s)
    except LockedError as exc:
        print(f"adhesion dataset: {exc}", file=sys.stderr)
        return EXIT_LOCKED
    print("before repair:\n  " + "\n  ".join(before.lines()))
    print("after repair:\n  " + "\n  ".join(after.lines()))
    return 0 if after.ok else 1
