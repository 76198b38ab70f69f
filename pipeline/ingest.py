"""Ingest stage: simulator runs and vehicle logger runs into one partitioned dataset.

``adhesion ingest INPUT... --dataset DIR [--source sim|vehicle] [--channel-map FILE]
[--config configs/ingest.yaml]``

Inputs are files or folders (recursed, sorted). Each input is either ingested
(one run version: a Parquet file under ``DIR/runs/...`` plus a catalogue row)
or rejected (a line in ``DIR/rejects.jsonl``); an input whose content hash is
already in the catalogue is skipped. Raw inputs are only read. Config:
``configs/ingest.yaml`` (:class:`IngestConfig`). Layout and readers:
:mod:`pipeline.dataset`; adapters: :mod:`pipeline.adapters`; normalising:
:mod:`pipeline.normalise`.

Test hook: ``ADHESION_INGEST_SLEEP_S`` (seconds, default 0) sleeps after each
committed input, so a test can kill the process part way deterministically.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.adapters import ChannelMap, IngestError, SourceRun, load_channel_map, open_input
from pipeline.adapters.base import SampleRateError, safe_id
from pipeline.adapters.limits import check_record_gap
from pipeline.adapters.recording import group_recordings, recording_sha256
from pipeline.adapters.sim import open_parquet, sim_metadata
from pipeline.bandwidth import channel_bandwidths, encode as encode_bandwidths
from pipeline.config import CONFIG_DIR, load_config
from pipeline.dataset import (
    CATALOGUE_COLUMNS, read_catalogue, read_rejects, run_relpath, write_catalogue, write_rejects,
)
from pipeline.normalise import (
    DistanceIntegrator, FiniteCounter, NormaliseConfig, SpeedDifferentiator, StreamResampler,
    check_ranges, check_rate, check_time_order, estimate_rate_Hz,
)
from pipeline.progress import progress
from pipeline.storage import METADATA_KEY, atomic_path, code_version, file_sha256

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "ingest.yaml"
INPUT_SUFFIXES = {".parquet", ".pq", ".csv", ".mat"}  # folder scan; named files are always tried
#: the input rate is the median interval of the first RATE_ROWS samples (chunking-invariant)
RATE_ROWS = 1000
SIM_EXTRA = ("irregularity_scale", "scenario", "pass_index", "track_seed", "noise_seed")


@dataclass(frozen=True)
class IngestConfig:
    """Ingest settings (``configs/ingest.yaml``)."""

    normalise: NormaliseConfig
    chunk_rows: int = 200_000

    def __post_init__(self):
        if self.chunk_rows < 1000:
            raise ValueError(f"chunk_rows must be at least 1000, got {self.chunk_rows}")


@dataclass
class IngestSummary:
    """What one ingest call did."""

    ingested: list[str] = field(default_factory=list)
    duplicates: list[str] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # known side files of recordings (never rejected)


def load_ingest_config(path: str | Path = DEFAULT_CONFIG) -> IngestConfig:
    return load_config(IngestConfig, path)


def collect_inputs(inputs: list[str | Path]) -> list[Path]:
    """Files named, plus files with a known extension below named folders (sorted, no hidden files)."""
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            out += sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in INPUT_SUFFIXES
                          and not any(part.startswith(".") for part in f.relative_to(p).parts))
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: input not found")
    return list(dict.fromkeys(out))


def detect_source(path: Path) -> str:
    """``sim`` for a Parquet file carrying simulator run metadata, else ``vehicle``."""
    if path.suffix.lower() in (".parquet", ".pq"):
        try:
            meta = sim_metadata(open_parquet(path))
        except IngestError:
            return "vehicle"
        if meta and meta.get("source", "sim") == "sim":
            return "sim"
    return "vehicle"


# --------------------------------------------------------------------------- one run
def _writer(tmp: Path, frame: pd.DataFrame, meta: dict) -> pq.ParquetWriter:
    schema = pa.Schema.from_pandas(frame, preserve_index=False)
    # pandas 3 strings become large_string; partition keys are plain string (PARTITIONING)
    schema = pa.schema([pa.field(f.name, pa.string()) if pa.types.is_large_string(f.type) else f
                        for f in schema])
    schema = schema.with_metadata({METADATA_KEY: json.dumps(meta, sort_keys=True, default=str).encode()})
    return pq.ParquetWriter(tmp, schema, compression="zstd")


def _sim_frames(run: SourceRun, cfg: IngestConfig, file: str, stats: dict):
    rate = cfg.normalise.target_rate_Hz
    prev_t, offset = None, 0
    for chunk in run.chunks:
        t = chunk["time_s"].to_numpy(dtype=float)
        check_time_order(t, prev_t, offset, file)
        full = t if prev_t is None else np.concatenate([[prev_t], t])
        off_grid = np.flatnonzero(np.abs(np.diff(full) * rate - 1.0) > 1e-6)
        if off_grid.size:
            raise SampleRateError(file, f"simulator run is not on the {rate:g} Hz grid (interval "
                                  f"{np.diff(full)[off_grid[0]]!r} s near data row {offset + off_grid[0] + 1})",
                                  column="time_s")
        check_ranges(chunk, cfg.normalise, file, offset)
        stats["counter"].add(chunk)
        prev_t, offset = float(t[-1]), offset + len(t)
        yield chunk
    stats["input_rate_Hz"] = rate


def _vehicle_frames(run: SourceRun, cfg: IngestConfig, file: str, stats: dict):
    ncfg = cfg.normalise
    rate = ncfg.target_rate_Hz
    resampler = fast = hold = None
    prev_t, prev_row, offset = None, None, 0
    integ, diff = DistanceIntegrator(rate), SpeedDifferentiator(rate)
    slow = run.slow

    def build(out):
        t_out, Y, Yh, f_int, f_gap = out
        frame = pd.DataFrame(Y, columns=fast)
        frame.insert(0, "time_s", t_out)
        if slow is not None:
            for col in slow.columns.drop("time_s"):
                frame[col] = np.interp(t_out, slow["time_s"].to_numpy(), slow[col].to_numpy())
        if "speed_m_s" in frame and "distance_m" not in frame:
            frame["distance_m"] = integ(frame["speed_m_s"].to_numpy())
        elif "distance_m" in frame and "speed_m_s" not in frame:
            frame["speed_m_s"] = diff(frame["distance_m"].to_numpy())
        first = ["time_s", "distance_m", "speed_m_s"]
        frame = frame[first + [c for c in frame.columns if c not in first]]
        if hold:
            lab = Yh[:, 0]
            frame["adhesion_level"] = np.where(np.isfinite(lab), lab, -1).astype(np.int8)
        frame["flag_interpolated"] = f_int
        frame["flag_gap"] = f_gap
        stats["n_gap_samples"] += int(f_gap.sum())
        stats["n_interpolated_samples"] += int(f_int.sum())
        return frame

    for chunk in run.chunks:
        if chunk.empty:
            continue
        if fast is None:
            hold = ["adhesion_level"] if "adhesion_level" in chunk else []
            fast = [c for c in chunk.columns if c not in ("time_s", *hold)]
        values = chunk.to_numpy(dtype=float)
        same = np.zeros(len(chunk), dtype=bool)
        same[1:] = (values[1:] == values[:-1]).all(axis=1)
        if prev_row is not None:
            same[0] = bool((values[0] == prev_row).all())
        stats["n_duplicate_rows_dropped"] += int(same.sum())
        prev_row = values[-1]
        chunk = chunk[~same]
        t = chunk["time_s"].to_numpy(dtype=float)
        check_time_order(t, prev_t, offset, file)
        check_record_gap(t, prev_t, offset, ncfg, file)
        check_ranges(chunk, ncfg, file, offset)
        stats["counter"].add(chunk)
        if resampler is None:
            fs = run.sample_rate_Hz or estimate_rate_Hz(t[:RATE_ROWS])
            check_rate(fs, ncfg, file)
            stats["input_rate_Hz"] = fs
            if slow is not None and len(slow) > 1:
                slow_bw = ncfg.bandwidth_Hz(estimate_rate_Hz(slow["time_s"].to_numpy()))
                stats["slow_bandwidth_Hz"] = {c: slow_bw for c in slow.columns if c != "time_s"}
            resampler = StreamResampler(fs, ncfg, t_origin=float(t[0]))
        ok = np.isfinite(chunk[fast].to_numpy(dtype=float)).all(axis=1)
        stats["n_incomplete_rows_dropped"] += int((~ok).sum())
        prev_t, offset = float(t[-1]), offset + len(t)
        X = chunk[fast].to_numpy(dtype=float)[ok]
        H = chunk[hold].to_numpy(dtype=float)[ok] if hold else None
        if ok.any():
            out = resampler.push(t[ok], X, H)
            if out is not None and len(out[0]):
                yield build(out)
    if resampler is None:
        raise IngestError(file, "no data rows")
    out = resampler.finish()
    if out is not None and len(out[0]):
        yield build(out)


def write_run(run: SourceRun, path: Path, meta: dict, cfg: IngestConfig, file: str) -> dict:
    """Normalise ``run`` and write it atomically to ``path``; return its statistics."""
    stats = {"counter": FiniteCounter(), "n_samples": 0, "n_gap_samples": 0, "n_interpolated_samples": 0,
             "n_duplicate_rows_dropped": 0, "n_incomplete_rows_dropped": 0, "speed_sum": 0.0, "speed_n": 0,
             "t_first": None, "t_last": None, "channels": None}
    frames = _sim_frames(run, cfg, file, stats) if not run.resample else _vehicle_frames(run, cfg, file, stats)
    with atomic_path(path) as tmp:
        writer = None
        try:
            for frame in frames:
                frame["run_id"] = meta["run_id"]
                if writer is None:
                    writer = _writer(tmp, frame, meta)
                    stats["channels"] = [c for c in frame.columns if c != "run_id"]
                    stats["t_first"] = float(frame["time_s"].iloc[0])
                writer.write_table(pa.Table.from_pandas(frame, schema=writer.schema, preserve_index=False))
                stats["n_samples"] += len(frame)
                stats["t_last"] = float(frame["time_s"].iloc[-1])
                v = frame["speed_m_s"].to_numpy(dtype=float)
                stats["speed_sum"] += float(np.nansum(v))
                stats["speed_n"] += int(np.isfinite(v).sum())
            names = [c for c in stats["counter"].counts if c not in ("flag_interpolated", "flag_gap")]
            stats["counter"].check(file, names, meta.get("channel_sources"))
            if writer is None:
                raise IngestError(file, "no samples after normalising")
        finally:
            if writer is not None:
                writer.close()
    return stats


def ingest_file(path: Path, cfg: IngestConfig, dataset_dir: Path, source: str | None,
                cmap: ChannelMap | None, cat: pd.DataFrame, sha: str) -> dict:
    """Ingest one input; return its catalogue row (raises :class:`IngestError`)."""
    src = source or detect_source(path)
    run = open_input(path, src, cmap, cfg.chunk_rows)
    meta = dict(run.metadata)
    base = safe_id(meta["run_id"]) if src == "sim" else meta["base_run_id"]
    version = int((cat["base_run_id"] == base).sum()) + 1 if len(cat) else 1
    run_id = base if version == 1 else f"{base}-v{version}"
    rel = run_relpath(src, run_id, meta.get("vehicle"), meta.get("date"))
    meta.update({"run_id": run_id, "base_run_id": base, "version": version, "source": src,
                 "content_sha256": sha, "input_file": str(path), "input_name": path.name,
                 "sample_rate_Hz": cfg.normalise.target_rate_Hz,
                 "ingest_time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                 "code_version": code_version()})
    if src == "sim":
        meta["sim_code_version"] = run.metadata.get("code_version")
    stats = write_run(run, dataset_dir / rel, meta, cfg, str(path))
    row = {k: meta.get(k) for k in CATALOGUE_COLUMNS}
    row.update({
        "is_latest": True, "path": rel, "n_samples": stats["n_samples"],
        "duration_s": stats["t_last"] - stats["t_first"] + 1.0 / cfg.normalise.target_rate_Hz,
        "channels": stats["channels"], "input_rate_Hz": stats.get("input_rate_Hz"),
        "bandwidth_Hz": encode_bandwidths(channel_bandwidths(
            stats["channels"], cfg.normalise.bandwidth_Hz(stats["input_rate_Hz"]), stats.get("slow_bandwidth_Hz"))),
        "n_gap_samples": stats["n_gap_samples"], "n_interpolated_samples": stats["n_interpolated_samples"],
        "n_duplicate_rows_dropped": stats["n_duplicate_rows_dropped"] + int(meta.get("n_duplicate_rows_dropped", 0)),
        "vehicle": meta.get("vehicle"), "section": meta.get("section"), "date": meta.get("date"),
    })
    if src == "sim":
        row["speed_m_s"] = float(meta.get("speed_m_s", stats["speed_sum"] / max(stats["speed_n"], 1)))
        for k in SIM_EXTRA:
            row[k] = meta.get(k)
    else:
        row["speed_m_s"] = stats["speed_sum"] / max(stats["speed_n"], 1)
    return row


def reject_record(path: Path, sha: str | None, exc: Exception) -> dict:
    """The machine-readable reject line of one input."""
    if isinstance(exc, IngestError):
        return {"file": str(path), "error_class": exc.error_class, "column": exc.column,
                "message": exc.problem, "content_sha256": sha}
    return {"file": str(path), "error_class": type(exc).__name__, "column": None, "message": str(exc),
            "content_sha256": sha}


# --------------------------------------------------------------------------- the stage
def run(cfg: IngestConfig, inputs: list[str | Path], dataset_dir: str | Path, source: str | None = None,
        channel_map: ChannelMap | None = None) -> IngestSummary:
    """Ingest ``inputs`` into ``dataset_dir``; idempotent, and safe to rerun after a kill."""
    dataset_dir = Path(dataset_dir)
    dataset_dir.mkdir(parents=True, exist_ok=True)
    for orphan in dataset_dir.rglob(".*.tmp"):  # left by a killed run; never under a final name
        orphan.unlink()
    root = dataset_dir.resolve()
    files = [f for f in collect_inputs(inputs) if not f.resolve().is_relative_to(root)]  # never our own output
    side_files: list[Path] = []
    if channel_map is not None and channel_map.recording is not None:
        files, side_files = group_recordings(files, channel_map)  # one input per recording folder
    cat = read_catalogue(dataset_dir)
    rejects = {(r["file"], r.get("content_sha256")): r for r in read_rejects(dataset_dir)}
    known = set(cat["content_sha256"]) if len(cat) else set()
    summary = IngestSummary(skipped=[str(f) for f in side_files])
    sleep_s = float(os.environ.get("ADHESION_INGEST_SLEEP_S", "0") or 0)
    for path in progress(files, desc="ingest", total=len(files), unit="file"):
        sha = None
        try:
            sha = recording_sha256(path, channel_map) if path.is_dir() else file_sha256(path)
            if sha in known:
                summary.duplicates.append(str(path))
                continue
            row = ingest_file(path, cfg, dataset_dir, source, channel_map, cat, sha)
        except Exception as exc:  # every input is either ingested or rejected with a reason
            if not isinstance(exc, (IngestError, ValueError, OSError)):
                log.exception("unexpected error ingesting %s", path)
            rec = reject_record(path, sha, exc)
            rejects[(rec["file"], sha)] = rec
            summary.rejected.append(rec)
            write_rejects(dataset_dir, rejects.values())
            continue
        same = cat["base_run_id"] == row["base_run_id"] if len(cat) else None
        if same is not None and same.any():
            cat.loc[same, "is_latest"] = False
        new = pd.DataFrame([row])
        cat = new if cat.empty else pd.concat([cat, new], ignore_index=True)
        write_catalogue(dataset_dir, cat)
        known.add(sha)
        summary.ingested.append(row["run_id"])
        stale = [k for k in rejects if k[1] == sha]
        if stale:
            for k in stale:
                del rejects[k]
            write_rejects(dataset_dir, rejects.values())
        if sleep_s:
            time.sleep(sleep_s)
    return summary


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
          f"{len(summary.rejected)} rejected" + (f", {len(summary.skipped)} side file(s) skipped" if summary.skipped else ""))
    for name in summary.skipped:
        print(f"  skipped side file {name}")
    for rec in summary.rejected:
        col = f" [column {rec['column']}]" if rec.get("column") else ""
        print(f"  rejected {rec['file']}: {rec['error_class']}{col}: {rec['message']}", file=sys.stderr)
    return 1 if summary.rejected else 0
