"""Ingesting simulator runs and vehicle logger runs into one partitioned dataset.

:func:`run` is what ``adhesion ingest`` (:mod:`pipeline.stages.ingest`), scoring's
``--ingest`` and scheduled retraining call. Inputs are files or folders (recursed, sorted). Each input is either ingested
(one run version: a Parquet file under ``DIR/runs/...`` plus a catalogue row)
or rejected (a line in ``DIR/rejects.jsonl``); an input whose content hash is
already in the catalogue is skipped. Raw inputs are only read. Config:
``configs/ingest.yaml`` (:class:`IngestConfig`). Layout and readers:
:mod:`pipeline.dataset`; adapters: :mod:`pipeline.adapters`; normalising:
:mod:`pipeline.adapters.normalise`.

Test hook: ``ADHESION_INGEST_SLEEP_S`` (seconds, default 0) sleeps after each
committed input, so a test can kill the process part way deterministically.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import run_identity
from pipeline.adapters import ChannelMap, IngestError, SourceRun, arrow_chunks, open_input
from pipeline.adapters.base import ChangedWhileReadingError, as_ingest_error
from pipeline.adapters.limits import check_record_gap
from pipeline.adapters.normalise import (
    DistanceIntegrator, FiniteCounter, NormaliseConfig, SpeedDifferentiator, StreamResampler,
    check_ranges, check_rate, check_time_order, estimate_rate_Hz,
)
from pipeline.adapters.recording import group_recordings, recording_sha256
from pipeline.adapters.sim import open_parquet, sim_metadata
from pipeline.bandwidth import channel_bandwidths
from pipeline.bandwidth import encode as encode_bandwidths
from pipeline.config import CONFIG_DIR, load_config
from pipeline.dataset import (
    STATS_KEY, catalogue_row, read_catalogue, read_rejects, run_relpath, run_stats, write_catalogue, write_rejects,
)
from pipeline.locks import FileLock
from pipeline.progress import progress
from pipeline.storage import (
    METADATA_KEY, atomic_path, code_version, file_sha256, file_stamp, remove_orphan_temps,
)

log = logging.getLogger(__name__)

DEFAULT_CONFIG = CONFIG_DIR / "ingest.yaml"
INPUT_SUFFIXES = {".parquet", ".pq", ".csv", ".mat"}  # folder scan; named files are always tried
#: the input rate is the median interval of the first RATE_ROWS samples (chunking-invariant)
RATE_ROWS = 1000


@dataclass(frozen=True)
class IngestConfig:
    """Ingest settings (``configs/ingest.yaml``)."""

    normalise: NormaliseConfig
    chunk_rows: int = 200_000
    lock_timeout_s: float = 600.0  # how long a second ingest into one dataset waits, then exits 75

    def __post_init__(self):
        if self.chunk_rows < 1000:
            raise ValueError(f"chunk_rows must be at least 1000, got {self.chunk_rows}")
        if not self.lock_timeout_s >= 0:
            raise ValueError(f"lock_timeout_s must be >= 0, got {self.lock_timeout_s}")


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
            # a symlink that resolves to nothing (dangling, or a loop) is kept: it gets a reject line
            out += sorted(f for f in p.rglob("*") if (f.is_file() or (f.is_symlink() and not f.exists()))
                          and f.suffix.lower() in INPUT_SUFFIXES
                          and not any(part.startswith(".") for part in f.relative_to(p).parts))
        elif p.is_file() or p.is_symlink():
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
def _frame_schema(frame: pd.DataFrame) -> pa.Schema:
    schema = pa.Schema.from_pandas(frame, preserve_index=False)
    # pandas 3 strings become large_string; partition keys are plain string (PARTITIONING)
    return pa.schema([pa.field(f.name, pa.string()) if pa.types.is_large_string(f.type) else f for f in schema])


def _table(frame, run_id: str, schema: pa.Schema | None) -> pa.Table:
    """The Arrow table written for one normalised chunk: a DataFrame, or a plain simulator batch (batch, columns)."""
    if isinstance(frame, tuple):
        table = arrow_chunks.table_with_run_id(*frame, run_id, schema)
        if table is not None:
            return table
        frame = frame[0].to_pandas()
    frame["run_id"] = run_id
    return pa.Table.from_pandas(frame, schema=schema or _frame_schema(frame), preserve_index=False)


def _writer(tmp: Path, schema: pa.Schema, meta: dict) -> pq.ParquetWriter:
    schema = schema.with_metadata({METADATA_KEY: json.dumps(meta, sort_keys=True, default=str).encode()})
    # Dictionary encoding and min/max statistics only where they pay: on the few label/string columns and
    # time_s. Sensor floats are noise to a dictionary; skipping it made the 212-run default ingest's writes
    # ~40 % faster and the files 20 % smaller (zstd, same values). Floats are byte-stream-split, as the
    # simulator writes them (storage.write_parquet_atomic): the writes another 3x faster, files 2x smaller.
    keyed = [f.name for f in schema if not pa.types.is_floating(f.type)]
    floats = [f.name for f in schema if pa.types.is_floating(f.type)]
    return pq.ParquetWriter(tmp, schema, compression="zstd", use_dictionary=keyed,
                            write_statistics=keyed + ["time_s"], use_byte_stream_split=floats)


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


def write_run(run: SourceRun, path: Path, meta: dict, cfg: IngestConfig, file: str, verify=None) -> dict:
    """Normalise ``run`` and write it atomically to ``path``; return its statistics.

    ``verify()``, when given, runs after the last sample is read and before the
    file is renamed into place (it raises to abandon the write).
    """
    stats = {"counter": FiniteCounter(), "n_samples": 0, "n_gap_samples": 0, "n_interpolated_samples": 0,
             "n_duplicate_rows_dropped": 0, "n_incomplete_rows_dropped": 0, "speed_sum": 0.0, "speed_n": 0,
             "t_first": None, "t_last": None, "channels": None}
    frames = arrow_chunks.sim_frames(run.chunks, cfg.normalise, file, stats) if not run.resample else _vehicle_frames(run, cfg, file, stats)
    with atomic_path(path) as tmp:
        writer = None
        try:
            for frame in frames:
                table = _table(frame, meta["run_id"], writer.schema if writer is not None else None)
                time_s = table.column("time_s").to_numpy()
                if writer is None:
                    writer = _writer(tmp, table.schema, meta)
                    stats["channels"] = [c for c in table.schema.names if c != "run_id"]
                    stats["t_first"] = float(time_s[0])
                writer.write_table(table)
                stats["n_samples"] += table.num_rows
                stats["t_last"] = float(time_s[-1])
                v = np.asarray(table.column("speed_m_s").to_numpy(), dtype=float)
                stats["speed_sum"] += float(np.nansum(v))
                stats["speed_n"] += int(np.isfinite(v).sum())
            names = [c for c in stats["counter"].counts if c not in ("flag_interpolated", "flag_gap")]
            stats["counter"].check(file, names, meta.get("channel_sources"))
            if writer is None:
                raise IngestError(file, "no samples after normalising")
            if verify is not None:
                verify()
            stats["bandwidth_Hz"] = encode_bandwidths(channel_bandwidths(
                stats["channels"], cfg.normalise.bandwidth_Hz(stats["input_rate_Hz"]), stats.get("slow_bandwidth_Hz")))
            # the catalogue row can be rebuilt from the file alone (adhesion dataset repair)
            writer.add_key_value_metadata({STATS_KEY: json.dumps(run_stats(stats), sort_keys=True)})
        finally:
            if writer is not None:
                writer.close()
    return stats


def ingest_file(path: Path, cfg: IngestConfig, dataset_dir: Path, source: str | None,
                cmap: ChannelMap | None, cat: pd.DataFrame, sha: str, stamp: tuple | None = None) -> dict:
    """Ingest one input; return its catalogue row (raises :class:`IngestError`).

    ``stamp`` is :func:`~pipeline.storage.file_stamp` taken before ``sha`` was
    computed; a file whose stamp differs once it has been read is rejected.
    """
    src = source or detect_source(path)
    run = open_input(path, src, cmap, cfg.chunk_rows)
    meta = dict(run.metadata)
    if src == "sim":
        raw = str(meta["run_id"])
        key = run_identity.source_key(src, raw, path)
        run_id, base, version = run_identity.assign(cat, key, raw)
    else:
        raw = f"{cmap.vehicle}_{path.stem}" if cmap is not None else meta["base_run_id"]
        key = run_identity.source_key(src, raw, path, vehicle=cmap.vehicle if cmap is not None else meta["vehicle"])
        run_id, base, version = run_identity.assign(cat, key, raw, base=meta["base_run_id"])
    rel = run_relpath(src, run_id, version, meta.get("vehicle"), meta.get("date"))

    def unchanged():
        if stamp is not None and file_stamp(path) != stamp:
            raise ChangedWhileReadingError(path, "the file changed while it was read (size, mtime, ctime or inode "
                                           "differ from before hashing); not stored: ingest it again once complete")

    meta.update({"run_id": run_id, "base_run_id": base, "version": version, "source_key": key, "source": src,
                 "content_sha256": sha, "input_file": str(path), "input_name": path.name,
                 "sample_rate_Hz": cfg.normalise.target_rate_Hz,
                 "ingest_time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                 "code_version": code_version()})
    if src == "sim":
        meta["sim_code_version"] = run.metadata.get("code_version")
    stats = write_run(run, dataset_dir / rel, meta, cfg, str(path), verify=unchanged)
    return catalogue_row(meta, run_stats(stats), rel)


def reject_record(path: Path, sha: str | None, exc: Exception) -> dict:
    """The machine-readable reject line of one input (``error_class``: docs/ingest.md, "Rejects")."""
    err = as_ingest_error(path, exc)
    return {"file": str(path), "error_class": err.error_class, "column": err.column,
            "message": err.problem, "content_sha256": sha}


# --------------------------------------------------------------------------- many inputs
def run(cfg: IngestConfig, inputs: list[str | Path], dataset_dir: str | Path, source: str | None = None,
        channel_map: ChannelMap | None = None) -> IngestSummary:
    """Ingest ``inputs`` into ``dataset_dir``; idempotent, and safe to rerun after a kill.

    Holds the dataset lock (``DIR/.lock``) throughout: a second ingest into the same
    dataset waits up to ``cfg.lock_timeout_s``, then raises :class:`~pipeline.locks.LockedError`.
    """
    dataset_dir = Path(dataset_dir)
    dataset_dir.mkdir(parents=True, exist_ok=True)
    with FileLock(dataset_dir / ".lock", cfg.lock_timeout_s, what=f"ingest into {dataset_dir}"):
        return _run_locked(cfg, inputs, dataset_dir, source, channel_map)


#: the catalogue is rewritten at most this often during an ingest, and always at its end [s]: rewriting it
#: after every input cost 11 s of the default 212-run ingest
CATALOGUE_FLUSH_S = 5.0


def _run_locked(cfg: IngestConfig, inputs, dataset_dir: Path, source, channel_map) -> IngestSummary:
    remove_orphan_temps(dataset_dir)  # left by a killed run; never under a final name
    root = dataset_dir.resolve()
    # never our own output; realpath, unlike Path.resolve, does not raise on a symlink loop
    files = [f for f in collect_inputs(inputs) if not Path(os.path.realpath(f)).is_relative_to(root)]
    side_files: list[Path] = []
    if channel_map is not None and channel_map.recording is not None:
        files, side_files = group_recordings(files, channel_map)  # one input per recording folder
    cat = read_catalogue(dataset_dir)
    rejects = {(r["file"], r.get("content_sha256")): r for r in read_rejects(dataset_dir)}
    known = set(cat["content_sha256"]) if len(cat) else set()
    summary = IngestSummary(skipped=[str(f) for f in side_files])
    sleep_s = float(os.environ.get("ADHESION_INGEST_SLEEP_S", "0") or 0)
    pending, flushed = 0, time.monotonic()  # catalogue rows not yet on disk, and when it was last written
    try:
        for path in progress(files, desc="ingest", total=len(files), unit="file"):
            sha = None
            try:
                stamp = file_stamp(path)
                sha = recording_sha256(path, channel_map) if path.is_dir() else file_sha256(path)
                if sha in known:
                    summary.duplicates.append(str(path))
                    continue
                row = ingest_file(path, cfg, dataset_dir, source, channel_map, cat, sha, stamp)
            except Exception as exc:  # every input is either ingested or rejected with a reason
                if not isinstance(exc, (IngestError, ValueError, OSError, MemoryError)):
                    log.exception("unexpected error ingesting %s", path)
                rec = reject_record(path, sha, exc)
                rejects[(rec["file"], sha)] = rec
                summary.rejected.append(rec)
                write_rejects(dataset_dir, rejects.values())
                continue
            # older versions: same run_id, or (rows from before source_key, linked by base name) the same base
            same = None
            if len(cat):
                legacy = cat["source_key"].isna() & (cat["base_run_id"] == row["base_run_id"]) & (row["version"] > 1)
                same = (cat["run_id"] == row["run_id"]) | legacy
            if same is not None and same.any():
                cat.loc[same, "is_latest"] = False
            new = pd.DataFrame([row])
            cat = new if cat.empty else pd.concat([cat, new], ignore_index=True)
            pending += 1
            if sleep_s or time.monotonic() - flushed >= CATALOGUE_FLUSH_S:  # the test hook commits each input
                write_catalogue(dataset_dir, cat)
                pending, flushed = 0, time.monotonic()
            known.add(sha)
            summary.ingested.append(row["run_id"])
            stale = [k for k in rejects if k[1] == sha or k[0] == str(path)]
            if stale:
                for k in stale:
                    del rejects[k]
                write_rejects(dataset_dir, rejects.values())
            if sleep_s:
                time.sleep(sleep_s)
    finally:  # a rerun after a kill re-ingests (identically) only the runs of the unwritten rows
        if pending:
            write_catalogue(dataset_dir, cat)
    return summary
