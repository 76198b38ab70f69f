"""Storage helpers: atomic writes of Parquet, JSON and text, and content hashes.

Every writer goes to a temporary file in the destination folder and renames it
into place (``os.replace`` is atomic on POSIX), so a killed process never leaves
a half-written file under the final name.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
import subprocess
import tempfile
import threading
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:  # pandas only in annotations: the simulator writes Arrow tables without it (~0.3 s)
    import pandas as pd

METADATA_KEY = b"adhesion"
#: temporary files are ``.<name>.<pid>.<random><suffix>``: the pid says whose they are
_TMP_PID = re.compile(r"^\..+\.(\d+)\.[^.]+\.[^.]+$")
_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask (read by setting and restoring it, under a lock)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched.
    The file gets the mode a plain ``open`` would give it (0666 less the umask;
    ``mkstemp`` alone makes it 0600), and its name carries this process's pid,
    so :func:`remove_orphan_temps` never removes another live process's file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=suffix, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
    finally:
        os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def pid_alive(pid: int) -> bool:
    """True if a process ``pid`` exists (signal 0 probes without signalling)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_orphan_temps(folder: str | Path, suffix: str = ".tmp") -> list[Path]:
    """Remove temporary files below ``folder`` left by processes that are gone; return them.

    Only names written by :func:`atomic_path` whose pid is no longer alive are
    removed; a temporary file of a live process (or one without a pid) is kept.
    """
    removed = []
    for p in Path(folder).rglob(f".*{suffix}"):
        m = _TMP_PID.match(p.name)
        if m and int(m.group(1)) != os.getpid() and not pid_alive(int(m.group(1))):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def table_with_metadata(df: pd.DataFrame, metadata: Mapping[str, Any] | None = None) -> pa.Table:
    """Arrow table of ``df`` (index dropped) with ``metadata`` as JSON under the ``adhesion`` key."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    if metadata:
        existing = dict(table.schema.metadata or {})
        existing[METADATA_KEY] = json.dumps(metadata, sort_keys=True, default=str).encode()
        table = table.replace_schema_metadata(existing)
    return table


def write_parquet_atomic(df: pd.DataFrame | pa.Table, path: str | Path,
                         metadata: Mapping[str, Any] | None = None, float_split: bool = False) -> Path:
    """Write ``df`` to ``path`` atomically, with our metadata in the schema.

    ``float_split``: float columns byte-stream-split encoded without a dictionary (the other
    columns keep theirs), for tables of measured signals, where a dictionary of 6000 distinct
    floats only costs time: a simulator run file (76 columns x 6000 rows) writes in 19 ms instead
    of 69 ms and is 21 % smaller (``bench/simulate.py``, issue 11). The values read back are the
    same either way.
    """
    table = df if isinstance(df, pa.Table) else table_with_metadata(df, metadata)
    if isinstance(df, pa.Table) and metadata:
        existing = dict(table.schema.metadata or {})
        existing[METADATA_KEY] = json.dumps(metadata, sort_keys=True, default=str).encode()
        table = table.replace_schema_metadata(existing)
    options: dict[str, Any] = {}
    if float_split:
        floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
        options = {"use_byte_stream_split": floats,
                   "use_dictionary": [name for name in table.schema.names if name not in set(floats)]}
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", **options)
    return Path(path)


def read_parquet_metadata(path: str | Path) -> dict[str, Any]:
    """Our metadata dict from a Parquet file's schema (empty if absent)."""
    schema = pq.read_schema(path)
    raw = (schema.metadata or {}).get(METADATA_KEY)
    return json.loads(raw) if raw else {}


def read_json(path: str | Path) -> Any:
    """A JSON file's content; ValueError naming the file when it is not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def write_json_atomic(obj: Any, path: str | Path) -> Path:
    """Write ``obj`` as indented, key-sorted JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")
    return Path(path)


def write_text_atomic(text: str, path: str | Path) -> Path:
    """Write ``text`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _json_default(obj: Any):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def file_sha256(path: str | Path, chunk_bytes: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(chunk_bytes), b""):
            h.update(chunk)
    return h.hexdigest()


def file_stamp(path: str | Path) -> tuple[int, int, int, int]:
    """``(size [B], mtime [ns], ctime [ns], inode)`` of a file: any write or replace changes it.

    ``ctime`` cannot be set back by the writer (unlike ``mtime``), so equal stamps
    before hashing and after reading mean the bytes read are the bytes hashed.
    """
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino


@functools.lru_cache(maxsize=None)
def code_version() -> str:
    """Package version plus git revision when available (``0.1.0+g1a2b3c4``), once per process.

    (A ``git rev-parse`` per call was 213 subprocesses, ~1 s, in the default 212-run ingest.) A
    long-lived process (a Dask worker) keeps the revision it started with: restart it after a checkout.
    """
    try:
        base = version("adhesion-detection")
    except PackageNotFoundError:
        base = "0+unknown"
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        return f"{base}+g{rev}" if rev else base
    except Exception:
        return base
