"""Stage ``inspect``: what ingest sees in an unknown export, and a draft channel map to start from.

``adhesion inspect FILE_OR_FOLDER [--map-out FILE]`` prints, per CSV file, the encoding,
delimiter, header row, columns with their types, the time or distance axis with its rate
and jitter, and the all-NaN columns, and writes a draft channel map. The work is
:mod:`pipeline.inspection`; docs/ingest.md has worked examples.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from pipeline.inspection import draft_map, format_report, inspect_file
from pipeline.storage import write_text_atomic


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, metavar="FILE_OR_FOLDER", help="a CSV export, or a recording folder")
    p.add_argument("--map-out", type=Path, default=None,
                   help="draft channel map to write (default: ./<input name>.channel-map.yaml)")


def run_cli(args: argparse.Namespace) -> int:
    target: Path = args.input
    if not target.exists():
        raise FileNotFoundError(f"{target}: not found")
    files = sorted(p for p in target.iterdir() if p.suffix.lower() in (".csv", ".txt")) if target.is_dir() else [target]
    if not files:
        raise ValueError(f"{target}: no .csv or .txt file")
    reports = [inspect_file(f) for f in files]
    for rep in reports:
        print(format_report(rep))
    out = args.map_out or Path(f"{target.stem if target.is_file() else target.name}.channel-map.yaml")
    draft = draft_map(reports, target if target.is_dir() else None)
    header = ("# Draft channel map from `adhesion inspect`: rename each *_TODO channel to a canonical name\n"
              "# with its unit (docs/ingest.md, Channel maps), set vehicle, check time/speed, then ingest.\n")
    write_text_atomic(header + yaml.safe_dump(draft, sort_keys=False, allow_unicode=True), out)
    print(f"draft channel map -> {out}")
    return 0
