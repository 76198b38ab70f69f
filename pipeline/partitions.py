"""Scoring's bookkeeping: partitions, the resumable work folder, and the final merge.

- :func:`plan_partitions`: runs grouped into partitions, sorted by (section, run_id);
- :func:`fingerprint` and :func:`prepare_work`: the work folder ``OUT/work`` holds one Parquet file
  per finished partition and the fingerprint of what determines the outputs, so a
  killed run restarted with the same arguments skips the finished partitions;
- :func:`finalize`: the partition files streamed into ``windows.parquet`` and the
  sections aggregated (:mod:`pipeline.sections`);
- :func:`format_summary`: the summary printed at the end.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from models.labels import LEVEL_NAMES
from pipeline.scoring import ScoreConfig
from pipeline.sections import MOSTLY_OOD, SectionAccumulator
from pipeline.storage import (atomic_path, file_sha256, read_parquet_metadata, remove_orphan_temps,
                              write_json_atomic, write_parquet_atomic)

WORK_STATE = "state.json"
#: windows folded into the section accumulator at a time: its group-bys cost ~0.2 s a call whatever the size
_ADD_ROWS = 20_000


def plan_partitions(catalogue: pd.DataFrame, runs_per_partition: int,
                    samples_per_partition: int | None = None) -> list[tuple[str, ...]]:
    """Runs grouped into partitions, sorted by (section, run_id) so a worker reuses its reference.

    A partition takes the next runs in that order, at most ``runs_per_partition`` of them and, with
    ``samples_per_partition``, no more samples (the catalogue's ``n_samples``) than that, unless a
    single run has more: short runs share the fixed cost of a partition (a model call, a file, a
    merge step), long ones are not piled onto one worker. Runs without a count count as one sample.
    """
    if catalogue.empty:
        return []
    cat = catalogue.assign(_section=catalogue.get("section", pd.Series("", index=catalogue.index))
                           .fillna("").astype(str))
    cat = cat.sort_values(["_section", "run_id"])
    ids = cat["run_id"].astype(str).tolist()
    if samples_per_partition is None:
        return [tuple(ids[i:i + runs_per_partition]) for i in range(0, len(ids), runs_per_partition)]
    counts = pd.to_numeric(cat["n_samples"], errors="coerce") if "n_samples" in cat else pd.Series(1.0, index=cat.index)
    parts: list[tuple[str, ...]] = []
    current: list[str] = []
    samples = 0.0
    for rid, n in zip(ids, counts.fillna(1.0).to_numpy(float)):
        if current and (len(current) >= runs_per_partition or samples + n > samples_per_partition):
            parts.append(tuple(current))
            current, samples = [], 0.0
        current.append(rid)
        samples += n
    return parts + [tuple(current)] if current else parts


#: settings that only the final reduction reads: changing them re-reduces the finished partitions
FINALIZE_ONLY = ("state_window_h", "state_half_life_h", "timeline_period_h")


def fingerprint(parts: Sequence[tuple[str, ...]], cfg: ScoreConfig, model_id: str, extra: Mapping | None = None) -> str:
    """Hash of what determines the partition files: partitions, config (less :data:`FINALIZE_ONLY`), model."""
    settings = {k: v for k, v in asdict(cfg).items() if k not in FINALIZE_ONLY}
    payload = json.dumps({"parts": [list(p) for p in parts], "cfg": settings, "model": model_id,
                          "extra": dict(extra or {})}, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def prepare_work(out: Path, parts: Sequence[tuple[str, ...]], fp: str, restart: bool = False) -> list[Path]:
    """The work folder of a scoring run and the file of each partition (finished ones exist).

    A work folder left by a run with another fingerprint (other data, model or config) is an
    error unless ``restart``, which discards it.
    """
    work = out / "work"
    state_path = work / WORK_STATE
    if state_path.exists():
        state = json.loads(state_path.read_text())
        if state.get("fingerprint") != fp:
            if not restart:
                raise ValueError(f"{work}: work folder of a different scoring run (other data, model or config); "
                                 f"pass --restart to discard it or choose another --out")
            shutil.rmtree(work)
    elif restart and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    remove_orphan_temps(out)  # temporaries of a killed call (the windows file being merged, a partition)
    write_json_atomic({"fingerprint": fp, "partitions": len(parts)}, state_path)
    return [work / f"part-{i:05d}.parquet" for i in range(len(parts))]


@dataclass
class ScoreResult:
    """Where a scoring run's outputs are, its summary, and the sections table."""

    windows_path: Path
    sections_path: Path
    report_path: Path
    summary: dict[str, Any] = field(default_factory=dict)
    sections: pd.DataFrame | None = None
    timeline: pd.DataFrame | None = None


def finalize(out: Path, part_paths: Sequence[Path], cfg: ScoreConfig, as_of: Any = None) -> ScoreResult:
    """Stream the partition files into windows.parquet and aggregate the sections as of ``as_of``.

    ``as_of``: the time of the current state (:mod:`pipeline.sections`; None: no ageing).
    The same as a :class:`Merger` fed every partition in order, then closed.
    """
    with Merger(out, len(part_paths), cfg, as_of=as_of) as merger:
        for i, p in enumerate(part_paths):
            merger.add(i, p)
        return merger.close()


class Merger:
    """The final merge, partition by partition, while the other partitions are still being scored.

    :meth:`add` takes finished partitions in any order and merges every one whose predecessors are
    all in (partition order = (section, run_id) order), so the outputs are those of one merge after
    the run whichever engine ran the partitions and in whatever order they finished; :meth:`close`
    writes the section and timeline tables. The merge cost ~0.5 s after the run on the default grid
    (reading and rewriting the partitions, the section group-bys): done while the workers score, the
    parent's otherwise idle time does it. ``windows.parquet`` is written under a temporary name until
    :meth:`close` (a killed run leaves only that, removed by the next run: :func:`prepare_work`).
    """

    def __init__(self, out: Path, n_parts: int, cfg: ScoreConfig, as_of: Any = None):
        self.out, self.n_parts, self.cfg = Path(out), n_parts, cfg
        self.acc = SectionAccumulator(cfg.bin_length_m, as_of=as_of, **cfg.state_keywords())
        self.totals = {"runs": 0, "windows": 0, "track_m": 0.0}
        self.no_ref: list[str] = []
        self.missing: dict[str, list[str]] = {}
        self.level_counts = np.zeros(len(LEVEL_NAMES), dtype=np.int64)
        self.ood_windows, self.mostly_ood = 0, []  # windows out of distribution; runs mostly so (sections.MOSTLY_OOD)
        self.windows_path = self.out / "windows.parquet"
        self._tmp_cm = atomic_path(self.windows_path)
        self._tmp = self._tmp_cm.__enter__()
        self._writer = None
        self._pending: list[pd.DataFrame] = []  # partitions not yet folded into the accumulator
        self._waiting: dict[int, Path] = {}      # finished partitions whose predecessors are not all in
        self._next = 0

    def __enter__(self) -> "Merger":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is not None:  # an error before close: windows.parquet stays as it was
            self.abort()

    def add(self, index: int, path: Path) -> None:
        """Partition ``index`` is finished at ``path``; merge it and every waiting successor."""
        self._waiting[index] = Path(path)
        while self._next in self._waiting:
            self._merge(self._waiting.pop(self._next))
            self._next += 1

    def _merge(self, p: Path) -> None:
        meta = read_parquet_metadata(p).get("partition", {})
        self.totals["runs"] += int(meta.get("runs", 0))
        self.totals["track_m"] += float(meta.get("track_m", 0.0))
        self.no_ref.extend(meta.get("runs_without_reference", []))
        self.missing.update(meta.get("runs_with_missing_inputs", {}))
        table = pq.read_table(p)
        table = table.replace_schema_metadata({k: v for k, v in (table.schema.metadata or {}).items()
                                               if k != b"adhesion"})
        df = table.to_pandas()
        self.totals["windows"] += len(df)
        self._pending.append(df)
        if sum(map(len, self._pending)) >= _ADD_ROWS:  # whole partitions, so a run never spans two adds
            self.acc.add(pd.concat(self._pending, ignore_index=True))
            self._pending = []
        self.level_counts += np.bincount(df["predicted_level"].to_numpy(int), minlength=len(LEVEL_NAMES))
        if "ood" in df and len(df):
            self.ood_windows += int(df["ood"].sum())
            frac = df.groupby("run_id", sort=True)["ood"].mean()
            self.mostly_ood.extend(map(str, frac.index[frac.to_numpy() > MOSTLY_OOD]))
        if self._writer is None:
            self._writer = pq.ParquetWriter(self._tmp, table.schema, compression="zstd")
        self._writer.write_table(table.cast(self._writer.schema) if table.schema != self._writer.schema else table)

    def abort(self) -> None:
        """Give up: close and remove the temporary windows file (``windows.parquet`` untouched)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._tmp_cm is not None:
            cm, self._tmp_cm = self._tmp_cm, None
            cm.__exit__(RuntimeError, RuntimeError("merge aborted"), None)

    def close(self) -> ScoreResult:
        """Every partition merged: windows.parquet renamed into place, the section and timeline tables written."""
        if self._next != self.n_parts:
            raise RuntimeError(f"merge: {self.n_parts - self._next} of {self.n_parts} partitions not merged "
                               f"(next {self._next}, waiting {sorted(self._waiting)})")
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        cm, self._tmp_cm = self._tmp_cm, None
        cm.__exit__(None, None, None)  # fsync and rename
        cfg, acc = self.cfg, self.acc
        if self._pending:
            acc.add(pd.concat(self._pending, ignore_index=True))
            self._pending = []
        sections = acc.result()
        meta = {"bin_length_m": cfg.bin_length_m, "as_of": str(acc.as_of), **cfg.state_keywords()}
        sections_path = write_parquet_atomic(sections, self.out / "sections.parquet", metadata=meta)
        timeline = acc.timeline()
        write_parquet_atomic(timeline, self.out / "timeline.parquet", metadata=meta)
        summary = {
            "as_of": "unknown" if acc.as_of is pd.NaT else acc.as_of.isoformat(),
            "runs": self.totals["runs"], "windows": self.totals["windows"], "track_km": self.totals["track_m"] / 1000.0,
            "sections": int(sections["section"].nunique()) if len(sections) else 0, "bins": int(len(sections)),
            "runs_without_reference": sorted(self.no_ref),
            "runs_with_missing_inputs": dict(sorted(self.missing.items())),
            "windows_by_level": {LEVEL_NAMES[i]: int(c) for i, c in enumerate(self.level_counts)},
            "ood_windows": self.ood_windows, "runs_mostly_ood": sorted(self.mostly_ood),
            "bins_mostly_ood": int(sections["mostly_ood"].sum()) if len(sections) else 0,
            "bins_by_worst_level": {LEVEL_NAMES[i]: int((sections["worst_level"] == i).sum())
                                    for i in range(len(LEVEL_NAMES))} if len(sections) else {},
            "stale_bins": int(sections["stale"].sum()) if len(sections) else 0,
            "state_window_h": cfg.state_window_h, "state_half_life_h": cfg.state_half_life_h,
        }
        return ScoreResult(self.windows_path, sections_path, self.out / "report.html", summary, sections, timeline)


def model_identity(model: Any) -> str:
    """What identifies a model in the fingerprint: its manifest's hash for a folder."""
    if isinstance(model, (str, Path)):
        manifest = Path(model) / "manifest.json"
        if manifest.exists():
            return f"manifest:{file_sha256(manifest)}"
        return str(model)
    return type(model).__name__ + ":" + repr(sorted(vars(model).items()) if hasattr(model, "__dict__") else "")


def file_digest(path: str | Path) -> str:
    """Short SHA-256 of a file (config identity in the work-folder fingerprint)."""
    return file_sha256(path)[:16]


def format_summary(s: Mapping[str, Any]) -> str:
    """The printed end-of-run summary."""
    lines = [
        f"scored {s['runs']} runs, {s['windows']} windows, {s['track_km']:.1f} track-km "
        f"in {s.get('elapsed_s', float('nan')):.1f} s ({s.get('track_km_per_min', float('nan')):.0f} track-km/min, "
        f"engine {s.get('engine', '?')}, {s.get('partitions_resumed', 0)}/{s.get('partitions', 0)} partitions resumed)",
        f"sections: {s['sections']} ({s['bins']} bins); worst level per bin: "
        + ", ".join(f"{k} {v}" for k, v in s.get("bins_by_worst_level", {}).items()),
        "windows by predicted level: " + ", ".join(f"{k} {v}" for k, v in s["windows_by_level"].items()),
    ]
    if "as_of" in s:
        lines.append(f"current state as of {s['as_of']} (window {s.get('state_window_h')} h, half-life "
                     f"{s.get('state_half_life_h')} h): {s.get('stale_bins', 0)} bin(s) without a recent pass")
    if s.get("ood_windows"):
        lines.append(f"out of distribution: {s['ood_windows']} of {s['windows']} windows flagged, "
                     f"{s.get('bins_mostly_ood', 0)} bin(s) mostly so")
    if s.get("runs_mostly_ood"):
        mo = s["runs_mostly_ood"]
        lines.append(f"FLAG: {len(mo)} run(s) look like nothing the model was trained on (over {MOSTLY_OOD:.0%} of "
                     f"their windows out of distribution): their levels are not to be trusted, dry included: "
                     + ", ".join(mo[:5]) + (" ..." if len(mo) > 5 else ""))
    if s["runs_without_reference"]:
        nr = s["runs_without_reference"]
        lines.append(f"FLAG: {len(nr)} run(s) scored without a dry reference (reference-free features only): "
                     + ", ".join(nr[:5]) + (" ..." if len(nr) > 5 else ""))
    gaps = s.get("runs_with_missing_inputs") or {}
    if gaps:
        cols = sorted({c for v in gaps.values() for c in v})
        lines.append(f"FLAG: {len(gaps)} run(s) lack the sensors for some model inputs (NaN in every window, the model "
                     f"scored without them): " + ", ".join(cols[:6]) + (" ..." if len(cols) > 6 else "")
                     + "; runs " + ", ".join(list(gaps)[:5]) + (" ..." if len(gaps) > 5 else ""))
    return "\n".join(lines)
