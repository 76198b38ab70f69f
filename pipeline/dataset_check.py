"""Dataset check and repair: do the catalogue and the run files agree? (``adhesion dataset``)

:func:`check` reports what disagrees; :func:`repair` rebuilds ``catalogue.parquet``
from the run files and drops unreadable lines of ``rejects.jsonl``. Every run file carries its run metadata (schema key ``adhesion``) and its
statistics (file key ``adhesion_stats``), so the catalogue can be rebuilt from
the files alone, for example after a truncated ``catalogue.parquet``. Run files
that no catalogue row names (*orphans*: an ingest killed between writing the run
and committing its row) are adopted by ``repair``; rows whose file is missing
are dropped. ``repair`` holds the dataset lock (:mod:`pipeline.locks`), so it
never races an ingest. See docs/ingest.md, "Check and repair".
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from pipeline.dataset import (
    CATALOGUE, REJECTS, RUNS, STATS_KEY, CatalogueError, catalogue_row, empty_catalogue, read_catalogue,
    read_rejects, write_catalogue, write_rejects,
)
from pipeline.locks import FileLock
from pipeline.storage import METADATA_KEY, remove_orphan_temps

DEFAULT_LOCK_TIMEOUT_S = 600.0


@dataclass
class DatasetReport:
    """What :func:`check` found (paths relative to the dataset folder)."""

    catalogue_error: str | None = None
    missing_files: list[str] = field(default_factory=list)  # catalogue rows whose file is gone
    orphans: list[str] = field(default_factory=list)  # run files no catalogue row names
    unreadable: list[str] = field(default_factory=list)  # run files without readable metadata
    mismatched: list[str] = field(default_factory=list)  # row and file metadata disagree
    duplicates: list[str] = field(default_factory=list)  # (run_id, version) given twice
    bad_latest: list[str] = field(default_factory=list)  # runs without exactly one latest version
    n_rows: int = 0
    n_files: int = 0

    @property
    def ok(self) -> bool:
        return not (self.catalogue_error or self.missing_files or self.orphans or self.unreadable
                    or self.mismatched or self.duplicates or self.bad_latest)

    def lines(self) -> list[str]:
        out = [f"{self.n_rows} catalogue row(s), {self.n_files} run file(s)"]
        if self.catalogue_error:
            out.append(f"catalogue: {self.catalogue_error}")
        for name, items in (("missing file", self.missing_files), ("orphan run file", self.orphans),
                            ("unreadable run file", self.unreadable), ("row/file mismatch", self.mismatched),
                            ("duplicate (run_id, version)", self.duplicates),
                            ("not exactly one latest version", self.bad_latest)):
            out += [f"{name}: {item}" for item in items]
        out.append("consistent" if self.ok else "INCONSISTENT (adhesion dataset repair rebuilds the catalogue)")
        return out


def run_files(dataset_dir: Path) -> list[Path]:
    """Every run file below ``DIR/runs`` (hidden temporaries excluded), sorted."""
    root = dataset_dir / RUNS
    if not root.is_dir():
        return []
    return sorted(p for p in root.rglob("*.parquet")
                  if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts))


def file_row(dataset_dir: Path, path: Path) -> dict:
    """The catalogue row of one run file, from its metadata (statistics recomputed if absent)."""
    pf = pq.ParquetFile(path)
    kv = pf.metadata.metadata or {}
    meta = json.loads(kv[METADATA_KEY]) if METADATA_KEY in kv else None
    if not meta or "run_id" not in meta:
        raise ValueError("no adhesion run metadata")
    meta.setdefault("version", 1)
    raw = kv.get(STATS_KEY.encode())
    stats = json.loads(raw) if raw else _stats_from_data(pf, meta)
    return catalogue_row(meta, stats, path.relative_to(dataset_dir).as_posix())


def _stats_from_data(pf: pq.ParquetFile, meta: dict) -> dict:
    """Statistics of a run file written before they were stored in it."""
    names = pf.schema_arrow.names
    cols = [c for c in ("time_s", "speed_m_s", "flag_gap", "flag_interpolated") if c in names]
    t = pf.read(columns=cols).to_pandas()
    speed = t["speed_m_s"].to_numpy(dtype=float) if "speed_m_s" in t else np.array([])
    return {"n_samples": pf.metadata.num_rows, "t_first": float(t["time_s"].iloc[0]),
            "t_last": float(t["time_s"].iloc[-1]), "channels": [c for c in names if c != "run_id"],
            "input_rate_Hz": meta.get("input_rate_Hz", meta.get("sample_rate_Hz")),
            "n_gap_samples": int(t["flag_gap"].sum()) if "flag_gap" in t else 0,
            "n_interpolated_samples": int(t["flag_interpolated"].sum()) if "flag_interpolated" in t else 0,
            "n_duplicate_rows_dropped": 0, "speed_sum": float(np.nansum(speed)),
            "speed_n": int(np.isfinite(speed).sum())}


def _scan(dataset_dir: Path) -> tuple[dict[str, dict], list[str]]:
    rows, unreadable = {}, []
    for path in run_files(dataset_dir):
        rel = path.relative_to(dataset_dir).as_posix()
        try:
            rows[rel] = file_row(dataset_dir, path)
        except Exception as exc:  # a truncated or foreign file: reported, never fatal
            unreadable.append(f"{rel} ({type(exc).__name__}: {exc})")
    return rows, unreadable


def check(dataset_dir: str | Path) -> DatasetReport:
    """Compare the catalogue with the run files; change nothing."""
    dataset_dir = Path(dataset_dir)
    files, unreadable = _scan(dataset_dir)
    rep = DatasetReport(unreadable=unreadable, n_files=len(files) + len(unreadable))
    try:
        cat = read_catalogue(dataset_dir)
    except CatalogueError as exc:
        rep.catalogue_error = str(exc)
        rep.orphans = sorted(files)
        return rep
    rep.n_rows = len(cat)
    named = set()
    for row in cat.to_dict("records"):
        rel = str(row["path"])
        named.add(rel)
        if not (dataset_dir / rel).is_file():
            rep.missing_files.append(f"{row['run_id']} version {row['version']}: {rel}")
        elif rel in files:
            f = files[rel]
            if (f["run_id"], int(f["version"]), f["content_sha256"]) != (
                    row["run_id"], int(row["version"]), row["content_sha256"]):
                rep.mismatched.append(f"{rel}: file says {f['run_id']} v{f['version']}, "
                                      f"catalogue says {row['run_id']} v{row['version']}")
    rep.orphans = sorted(set(files) - named)
    dup = cat[cat.duplicated(["run_id", "version"], keep=False)]
    rep.duplicates = sorted({f"{r} version {v}" for r, v in zip(dup["run_id"], dup["version"])})
    if len(cat):
        n_latest = cat.groupby("run_id")["is_latest"].apply(lambda s: int(s.fillna(True).astype(bool).sum()))
        rep.bad_latest = sorted(n_latest.index[n_latest != 1].astype(str))
    return rep


def rebuild_catalogue(dataset_dir: Path) -> pd.DataFrame:
    """The catalogue as the run files describe it (``is_latest``: the highest version of each run)."""
    files, _ = _scan(dataset_dir)
    if not files:
        return empty_catalogue()
    cat = pd.DataFrame(list(files.values()))
    cat["version"] = cat["version"].astype(int)
    cat = cat.drop_duplicates(["run_id", "version"], keep="last")  # two files claiming one version: one wins
    cat["is_latest"] = cat["version"] == cat.groupby("run_id")["version"].transform("max")
    return cat


def repair(dataset_dir: str | Path, lock_timeout_s: float = DEFAULT_LOCK_TIMEOUT_S
           ) -> tuple[DatasetReport, DatasetReport]:
    """Rebuild the catalogue from the run files under the dataset lock; return (before, after)."""
    dataset_dir = Path(dataset_dir)
    with FileLock(dataset_dir / ".lock", lock_timeout_s, what=f"repair of {dataset_dir}"):
        before = check(dataset_dir)
        remove_orphan_temps(dataset_dir)
        cat = rebuild_catalogue(dataset_dir)
        if len(cat) or (dataset_dir / CATALOGUE).exists():
            write_catalogue(dataset_dir, cat)
        if (dataset_dir / REJECTS).exists():
            write_rejects(dataset_dir, read_rejects(dataset_dir))  # unreadable lines dropped
        return before, check(dataset_dir)
