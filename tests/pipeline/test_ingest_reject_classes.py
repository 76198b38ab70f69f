"""Rejects with documented classes (issue 13, items 4 and 11): a file changed while it is read,
a NaN time, a symlink loop, internal exceptions mapped to the classes listed in docs/ingest.md."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import base, load_channel_map
from pipeline.dataset import read_catalogue, read_rejects
from pipeline.storage import file_sha256
from test_ingest_support import REPO, logger_frame, small_config, write_logger_csv, write_map, write_sim_run

NAME = "log_2026-12-01.csv"


@pytest.fixture
def cmap(tmp_path):
    return load_channel_map(write_map(tmp_path / "map.yaml"))


@pytest.mark.parametrize("keep_mtime", [False, True])
def test_a_file_rewritten_while_it_is_read_is_rejected(tmp_path, cmap, monkeypatch, keep_mtime):
    # issue 13 item 4: the hash was taken before the read and never rechecked
    path = tmp_path / NAME
    write_logger_csv(path)
    original = ingest.open_input
    st = os.stat(path)

    def open_then_rewrite(p, *args):
        run = original(p, *args)
        write_logger_csv(path, logger_frame(duration_s=1.0))  # another writer cuts the file short
        if keep_mtime:  # even a writer that restores mtime changes ctime
            os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
        return run

    monkeypatch.setattr(ingest, "open_input", open_then_rewrite)
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert s.ingested == [] and [r["error_class"] for r in s.rejected] == ["ChangedWhileReadingError"]
    assert len(read_catalogue(tmp_path / "ds")) == 0 and not list((tmp_path / "ds").rglob("*.parquet"))
    monkeypatch.setattr(ingest, "open_input", original)
    again = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(again.ingested) == 1 and read_rejects(tmp_path / "ds") == []  # the stale reject is gone
    cat = read_catalogue(tmp_path / "ds")
    assert cat["content_sha256"].tolist() == [file_sha256(path)] and cat["n_samples"].tolist() == [100]


def test_nan_time_is_reported_as_such(tmp_path, cmap):
    df = logger_frame()
    df.loc[37, "t"] = np.nan
    path = tmp_path / NAME
    write_logger_csv(path, df)
    rec = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap).rejected[0]
    assert rec["error_class"] == "TimeOrderError" and rec["column"] == "time_s"
    assert "not a finite number (nan) at data row 38" in rec["message"] and "np.float64" not in rec["message"]


def test_a_symlink_loop_gets_a_reject_line(tmp_path, cmap, rng):
    folder = tmp_path / "in"
    folder.mkdir()
    write_sim_run(folder / "r.parquet", rng, run_id="r")
    (folder / "loop.csv").symlink_to(folder / "loop.csv")
    (folder / "dangling.csv").symlink_to(folder / "nowhere.csv")
    s = ingest.run(small_config(), [folder], tmp_path / "ds", channel_map=cmap, source=None)
    assert s.ingested == ["r"]
    recs = {Path(r["file"]).name: r for r in read_rejects(tmp_path / "ds")}
    assert sorted(recs) == ["dangling.csv", "loop.csv"]
    assert {r["error_class"] for r in recs.values()} == {"UnreadableFileError"}


@pytest.mark.parametrize("exc, cls", [
    (OverflowError("int too large to convert"), "InvalidValueError"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), "CorruptFileError"),
    (MemoryError(), "ResourceLimitError"),
    (OSError(36, "File name too long"), "UnreadableFileError"),
    (KeyError("x"), "InternalError"),
])
def test_internal_exceptions_become_documented_classes(exc, cls):
    rec = ingest.reject_record(Path("f.csv"), "abc", exc)
    assert rec["error_class"] == cls and rec["message"] and rec["file"] == "f.csv"


def test_every_reject_class_is_documented():
    doc = (REPO / "docs" / "ingest.md").read_text()
    classes = {c.__name__ for c in vars(base).values()
               if isinstance(c, type) and issubclass(c, base.IngestError) and c is not base.IngestError}
    assert len(classes) >= 15
    missing = sorted(c for c in classes if not re.search(rf"`{c}`", doc))
    assert missing == []
