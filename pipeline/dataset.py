"""The ingested dataset: layout, catalogue, rejects, and the reader API.

Layout (docs/contracts.md section 2)::

    DIR/runs/source=sim/run_id=<run_id>/version=<n>/part-0.parquet
    DIR/runs/source=vehicle/vehicle=<vehicle>/date=<YYYY-MM-DD>/run_id=<run_id>/version=<n>/part-0.parquet
    DIR/catalogue.parquet     one row per run version: (run_id, version) is unique
    DIR/rejects.jsonl         one JSON object per rejected input
    DIR/.lock                 the dataset lock (pipeline.locks), held by a writing ingest

A run keeps its ``run_id`` across versions; the catalogue's ``version`` and
``is_latest`` say which one is current (:func:`latest_runs`). Datasets written
before versions had their own path level (``.../run_id=<id>-v2/part-0.parquet``)
stay readable: every reader goes through the catalogue's ``path``.

Partition keys are always strings (an explicit pyarrow partitioning schema:
pyarrow would read ``run_id=001`` as the integer 1). Readers:
:func:`read_catalogue`, :func:`latest_runs`, :func:`read_run`, :func:`iter_runs`,
:func:`open_runs`.

The feature table and its raw windows (docs/contracts.md section 3) are read and
written here too (:func:`read_feature_table`, :func:`write_feature_table`), so that
the features stage, training, evaluation and retraining share one format.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pipeline.frames import ColumnFrame
from pipeline.storage import METADATA_KEY, atomic_path, code_version, read_parquet_metadata, write_parquet_atomic

log = logging.getLogger(__name__)

CATALOGUE = "catalogue.parquet"
REJECTS = "rejects.jsonl"
RUNS = "runs"

#: explicit partitioning schemas (string keys) below DIR/runs/source=<source>
PARTITIONING = {
    "sim": pa.schema([("run_id", pa.string()), ("version", pa.string())]),
    "vehicle": pa.schema([("vehicle", pa.string()), ("date", pa.string()), ("run_id", pa.string()),
                          ("version", pa.string())]),
}

#: catalogue columns, in order (extra metadata columns follow)
CATALOGUE_COLUMNS = [
    "run_id", "base_run_id", "version", "is_latest", "source_key", "source", "vehicle", "section", "date",
    "speed_m_s", "duration_s", "n_samples", "channels", "content_sha256", "input_file", "input_name",
    "path", "ingest_time", "code_version", "input_rate_Hz", "bandwidth_Hz", "n_gap_samples", "n_interpolated_samples",
    "n_duplicate_rows_dropped", "irregularity_scale", "scenario", "pass_index", "track_seed", "noise_seed",
    "vehicle_id", "damper_model", "creep_model", "track_spectrum", "variant_seed", "vehicle_params_json",
]


class CatalogueError(ValueError):
    """The catalogue cannot be read (``adhesion dataset repair`` rebuilds it)."""


def run_relpath(source: str, run_id: str, version: int = 1, vehicle: str | None = None,
                date: str | None = None) -> str:
    """Path of one run version's file relative to the dataset folder."""
    if source == "sim":
        return f"{RUNS}/source=sim/run_id={run_id}/version={int(version)}/part-0.parquet"
    if source == "vehicle":
        return (f"{RUNS}/source=vehicle/vehicle={vehicle}/date={date}/run_id={run_id}/version={int(version)}/"
                "part-0.parquet")
    raise ValueError(f"unknown source {source!r}: expected sim or vehicle")


def latest_runs(catalogue: pd.DataFrame) -> pd.DataFrame:
    """The catalogue rows of every run's latest version (one row per ``run_id``), index reset.

    ``is_latest`` decides where it is present (a missing value counts as latest,
    as in catalogues that predate the column); otherwise the highest ``version``.
    """
    if catalogue.empty:
        return catalogue.reset_index(drop=True)
    if "is_latest" in catalogue:
        return catalogue[catalogue["is_latest"].fillna(True).astype(bool)].reset_index(drop=True)
    if "version" in catalogue:
        top = catalogue.groupby("run_id")["version"].transform("max")
        return catalogue[catalogue["version"] == top].reset_index(drop=True)
    return catalogue.reset_index(drop=True)


#: file-level Parquet key holding a run file's statistics (JSON; :func:`run_stats`)
STATS_KEY = "adhesion_stats"
#: fleet variation of a simulated run (issue 10, docs/contracts.md): always null for real runs
VARIANT_COLUMNS = ("vehicle_id", "damper_model", "creep_model", "track_spectrum", "variant_seed", "vehicle_params_json")
SIM_EXTRA = ("irregularity_scale", "scenario", "pass_index", "track_seed", "noise_seed", *VARIANT_COLUMNS)
_STATS = ("n_samples", "t_first", "t_last", "channels", "input_rate_Hz", "bandwidth_Hz", "n_gap_samples",
          "n_interpolated_samples", "n_duplicate_rows_dropped", "speed_sum", "speed_n")


def run_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able statistics of one written run (what :func:`catalogue_row` needs beyond the metadata)."""
    return {k: stats.get(k) for k in _STATS}


def catalogue_row(meta: dict[str, Any], stats: dict[str, Any], relpath: str) -> dict[str, Any]:
    """The catalogue row of one run version from its file metadata and :func:`run_stats`."""
    row = {k: meta.get(k) for k in CATALOGUE_COLUMNS}
    rate = float(meta.get("sample_rate_Hz") or 100.0)
    row.update({
        "is_latest": True, "path": relpath, "n_samples": stats["n_samples"],
        "duration_s": stats["t_last"] - stats["t_first"] + 1.0 / rate,
        "channels": stats["channels"], "input_rate_Hz": stats.get("input_rate_Hz"),
        "bandwidth_Hz": stats.get("bandwidth_Hz"), "n_gap_samples": stats["n_gap_samples"], "n_interpolated_samples": stats["n_interpolated_samples"],
        "n_duplicate_rows_dropped": stats["n_duplicate_rows_dropped"] + int(meta.get("n_duplicate_rows_dropped", 0)),
        "vehicle": meta.get("vehicle"), "section": meta.get("section"), "date": meta.get("date"),
    })
    mean_speed = stats["speed_sum"] / max(stats["speed_n"], 1)
    if meta.get("source") == "sim":
        row["speed_m_s"] = float(meta.get("speed_m_s", mean_speed))
        for k in SIM_EXTRA:
            row[k] = meta.get(k)
    else:
        row["speed_m_s"] = mean_speed
        row.update(dict.fromkeys(VARIANT_COLUMNS))
    return row


def empty_catalogue() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype="object") for c in CATALOGUE_COLUMNS})


def read_catalogue(dataset_dir: str | Path) -> pd.DataFrame:
    """The catalogue, one row per run version (empty frame if nothing was ingested yet)."""
    path = Path(dataset_dir) / CATALOGUE
    if not path.exists():
        return empty_catalogue()
    try:
        cat = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises ArrowInvalid / OSError for a truncated file
        raise CatalogueError(f"{path}: unreadable catalogue ({exc}); rebuild it from the run files with "
                             f"`adhesion dataset repair {Path(dataset_dir)}`") from None
    if "source_key" not in cat:  # written before runs had a source identity
        cat.insert(cat.columns.get_loc("is_latest") + 1 if "is_latest" in cat else 0, "source_key", None)
    return cat


def write_catalogue(dataset_dir: str | Path, cat: pd.DataFrame) -> Path:
    """Write the catalogue atomically, sorted by run_id for a deterministic file."""
    cat = cat.sort_values(["run_id", "version"], kind="stable").reset_index(drop=True)
    cols = CATALOGUE_COLUMNS + [c for c in cat.columns if c not in CATALOGUE_COLUMNS]
    cat = cat.reindex(columns=cols)
    for c in ("scenario", "section", "vehicle", "date", "source_key"):
        cat[c] = cat[c].astype("object").where(cat[c].notna(), None)
    return write_parquet_atomic(cat, Path(dataset_dir) / CATALOGUE)


def read_rejects(dataset_dir: str | Path) -> list[dict[str, Any]]:
    """The rejects, one dict per rejected input (file, error_class, column, message, content_sha256)."""
    path = Path(dataset_dir) / REJECTS
    if not path.exists():
        return []
    out = []
    for n, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            rec = None
            log.warning("%s: line %d is not JSON (%s); skipped (it is dropped when the file is next rewritten)",
                        path, n, exc.msg)
        if isinstance(rec, dict) and "file" in rec:
            out.append(rec)
        elif rec is not None:
            log.warning("%s: line %d is not a reject record; skipped", path, n)
    return out


def write_rejects(dataset_dir: str | Path, rejects: Iterable[dict[str, Any]]) -> Path:
    """Rewrite ``rejects.jsonl`` atomically (one sorted-key JSON object a line)."""
    path = Path(dataset_dir) / REJECTS
    with atomic_path(path) as tmp:
        tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rejects))
    return path


def _row(cat: pd.DataFrame, run_id: str, dataset_dir, version: int | None = None) -> pd.Series:
    hit = cat[cat["run_id"] == run_id]
    if hit.empty:
        raise KeyError(f"{dataset_dir}: run_id {run_id!r} not in the catalogue")
    if version is None:
        latest = latest_runs(hit)
        return (latest if len(latest) else hit.sort_values("version")).iloc[-1]
    hit = hit[hit["version"] == int(version)]
    if hit.empty:
        raise KeyError(f"{dataset_dir}: run_id {run_id!r} has no version {version} in the catalogue")
    return hit.iloc[0]


def latest_rows(catalogue: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Each run_id's latest-version catalogue row as a dict: the row :func:`read_run` reads, for every run at once.

    A reader of many runs looks them up here once (a pandas lookup per run cost ~10 ms).
    """
    if catalogue.empty:
        return {}
    records = catalogue.to_dict("records")
    ids = [str(r) for r in catalogue["run_id"]]
    if "is_latest" in catalogue:
        flag = catalogue["is_latest"].fillna(True).astype(bool).to_numpy()
    elif "version" in catalogue:
        flag = (catalogue["version"] == catalogue.groupby("run_id")["version"].transform("max")).to_numpy()
    else:
        flag = np.ones(len(catalogue), dtype=bool)
    out: dict[str, dict[str, Any]] = {}
    if "version" in catalogue:  # a run without a latest row: its highest version (as _row)
        for i in np.argsort(catalogue["version"].to_numpy(), kind="stable"):
            out[ids[i]] = records[i]
    for i in np.flatnonzero(flag):  # the last latest row of each run, in catalogue order
        out[ids[i]] = records[i]
    return out


def read_run(dataset_dir: str | Path, run_id: str, columns: list[str] | None = None,
             version: int | None = None, catalogue: pd.DataFrame | None = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """One run version's samples and metadata (file metadata merged with its catalogue row).

    Parameters
    ----------
    dataset_dir : the dataset folder given to ``adhesion ingest --dataset``
    run_id : the run
    columns : optional subset of columns to read
    version : which version (default: the latest)
    catalogue : the dataset's catalogue when the caller holds it already (a reader of many runs),
        instead of reading it again for every run
    """
    dataset_dir = Path(dataset_dir)
    cat = read_catalogue(dataset_dir) if catalogue is None else catalogue
    return read_run_row(dataset_dir, _row(cat, run_id, dataset_dir, version), columns=columns)


def read_run_row(dataset_dir: str | Path, row: Any, columns: list[str] | None = None, light: bool = False
                 ) -> tuple[pd.DataFrame | ColumnFrame, dict[str, Any]]:
    """:func:`read_run` of the run version whose catalogue row (a Series or a dict) is ``row``.

    ``light``: the columns as a :class:`pipeline.frames.ColumnFrame` (numpy, no pandas), for a reader
    that only cuts them into windows.
    """
    path = Path(dataset_dir) / row["path"]
    # one file holds one run version (run_relpath): opened once for its metadata and its columns (no row
    # filter, which would make pyarrow build a dataset over the file and double the read time)
    with pq.ParquetFile(path) as f:
        raw = (f.schema_arrow.metadata or {}).get(METADATA_KEY)
        table = f.read(columns=columns)
    meta = json.loads(raw) if raw else {}
    meta.update({k: _plain(v) for k, v in row.items() if k not in meta or k in
                 ("duration_s", "n_samples", "version", "is_latest", "path", "channels")})
    return (ColumnFrame.from_arrow(table) if light else table.to_pandas()), meta


def _plain(v):
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, float) and v != v:
        return None
    return v


def iter_runs(dataset_dir: str | Path, run_ids: Iterable[str] | None = None, latest_only: bool = True
              ) -> Iterator[tuple[str, pd.DataFrame, dict[str, Any]]]:
    """Yield ``(run_id, samples, metadata)`` for the given runs (default: every latest version).

    With ``latest_only=False`` every version is yielded (``metadata["version"]`` tells them apart).
    """
    cat = read_catalogue(dataset_dir)
    rows = latest_runs(cat) if latest_only else cat
    if run_ids is not None:
        order = {rid: i for i, rid in enumerate(dict.fromkeys(run_ids))}
        rows = rows[rows["run_id"].isin(list(order))]
        rows = rows.iloc[sorted(range(len(rows)), key=lambda i: order[rows["run_id"].iloc[i]])]
    for run_id, version in zip(rows["run_id"], rows["version"]):
        df, meta = read_run(dataset_dir, run_id, version=int(version))
        yield run_id, df, meta


def open_runs(dataset_dir: str | Path, source: str) -> ds.Dataset:
    """A ``pyarrow.dataset`` over one source's partitions, with string partition keys."""
    root = Path(dataset_dir) / RUNS / f"source={source}"
    part = ds.partitioning(PARTITIONING[source], flavor="hive")
    return ds.dataset(root, format="parquet", partitioning=part, exclude_invalid_files=False,
                      ignore_prefixes=[".", "_"])


# --------------------------------------------------------------------------- the feature table
def write_feature_table(table: pd.DataFrame, path: str | Path, raw: np.ndarray | None = None,
                        raw_path: str | Path | None = None, raw_channels: list[str] | None = None,
                        metadata: dict[str, Any] | None = None) -> None:
    """Write the feature table (Parquet) and, with ``raw_path``, its row-aligned raw windows (``.npz``).

    The npz holds ``raw`` (windows x channels x samples, float32), ``run_id`` per row and, when
    given, ``channels`` (each raw channel, then ``ref:`` its aligned reference). No pickles.
    """
    write_parquet_atomic(table, path, metadata={"stage": "features", "code_version": code_version(),
                                                **(metadata or {})})
    if raw_path is not None and raw is not None:
        arrays = {"raw": raw, "run_id": table["run_id"].to_numpy(str).astype("U")}
        if raw_channels is not None:
            arrays["channels"] = np.array([f"{p}{c}" for c in raw_channels for p in ("", "ref:")])
        with atomic_path(raw_path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def load_raw_windows(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(raw windows, run_id per window) from a raw-window ``.npz``; never unpickles."""
    with np.load(path, allow_pickle=False) as data:
        return data["raw"], data["run_id"]


def read_feature_table(features: str | Path, raw: str | Path | None = None
                       ) -> tuple[pd.DataFrame, np.ndarray | None, dict[str, Any]]:
    """(feature table, raw windows or None, the table's metadata: the features config that built it).

    Raises ValueError naming both files when the raw windows do not match the table's rows.
    """
    table = pd.read_parquet(features)
    raw_arr = None
    if raw is not None:
        raw_arr, run_ids = load_raw_windows(raw)
        if len(run_ids) != len(table) or not np.array_equal(run_ids, table["run_id"].to_numpy(str)):
            raise ValueError(f"{raw}: raw windows do not match the rows of {features} (rebuild features)")
    return table, raw_arr, read_parquet_metadata(features)
