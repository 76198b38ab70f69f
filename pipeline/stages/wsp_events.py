"""Stage ``wsp-events``: WSP braking telemetry -> an events file for ``adhesion retrain --events``.

Inputs: ``--telemetry FILE`` (CSV or Parquet, :mod:`pipeline.wsp_events`), the section
table (``--sections``, default ``configs/sections.yaml``) and ``configs/wsp_events.yaml``
(adhesion bands and episode settings). Output: ``--out FILE`` (CSV, the events format of
:mod:`pipeline.events`), written atomically; the counts are printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.events import validate_events
from pipeline.positions import DEFAULT_SECTIONS, load_section_table
from pipeline.storage import write_text_atomic
from pipeline.wsp_events import DEFAULT_CONFIG, load_wsp_config, read_telemetry, to_events


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--telemetry", required=True, type=Path, help="WSP telemetry (.csv or .parquet)")
    p.add_argument("--out", required=True, type=Path, help="events CSV to write")
    p.add_argument("--sections", type=Path, default=DEFAULT_SECTIONS, help="section table (default: %(default)s)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="bands and episodes (default: %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    cfg = load_wsp_config(args.config)
    table = load_section_table(args.sections)
    events, counts = to_events(read_telemetry(args.telemetry), table, cfg)
    validate_events(events, source=str(args.out))  # what retrain will read back
    write_text_atomic(events.to_csv(index=False), args.out)
    by_level = events["level"].value_counts().to_dict() if len(events) else {}
    print(f"wsp-events: {counts['episodes']} episode(s) -> {counts['events']} event(s) "
          f"({', '.join(f'{k} {v}' for k, v in sorted(by_level.items())) or 'none'}); "
          f"{counts['off_line']} off every line, {counts['outside_sections']} outside every section -> {args.out}")
    return 0
