"""Strict CSV reading (issue 13 items 5 and 6): row width, duplicate and boolean columns, caps on
line length and clock jumps, so malformed files are rejected naming file, column and row."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.adapters.base import CorruptFileError
from pipeline.adapters.tabular import open_csv
from pipeline.dataset import read_catalogue, read_rejects
from test_ingest_support import logger_frame, small_config, write_logger_csv, write_map

NAME = "log_2026-12-01"


@pytest.fixture
def cmap(tmp_path):
    return load_channel_map(write_map(tmp_path / "map.yaml"))


def _reject(tmp_path, path, cmap):
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert s.ingested == [] and len(s.rejected) == 1, s
    assert len(read_catalogue(tmp_path / "ds")) == 0
    return read_rejects(tmp_path / "ds")[0]


def _lines(path):
    return path.read_text().splitlines(keepends=True)


def test_a_row_with_an_extra_field_is_rejected_naming_the_row(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    lines = _lines(path)
    lines[8] = lines[8].rstrip("\n") + ",7\n"  # data row 8 (line 9) gets one field too many
    path.write_text("".join(lines))
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "CorruptFileError"
    assert "data row 8 (line 9) has 6 fields, the header has 5" in rec["message"]


def test_every_row_with_one_field_too_many_is_not_a_shifted_table(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    lines = _lines(path)
    path.write_text(lines[0] + "".join(ln.rstrip("\n") + ",0\n" for ln in lines[1:]))
    assert "data row 1 (line 2) has 6 fields" in _reject(tmp_path, path, cmap)["message"]


def test_a_short_row_is_rejected(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    lines = _lines(path)
    lines[100] = ",".join(lines[100].split(",")[:3]) + "\n"
    path.write_text("".join(lines))
    assert "data row 100 (line 101) has 3 fields" in _reject(tmp_path, path, cmap)["message"]


def test_duplicate_column_names_are_rejected(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    df = logger_frame()
    df.insert(3, "acc_bogie1_y_copy", df["acc_bogie1_y"] * 10)
    text = df.to_csv(index=False).replace("acc_bogie1_y_copy", "acc_bogie1_y", 1)
    path.write_text(text)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "CorruptFileError" and rec["column"] == "acc_bogie1_y"
    assert "appears twice in the header (line 1, fields 3 and 4)" in rec["message"]


def test_a_boolean_column_is_not_one_g(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    df = logger_frame()
    df["acc_bogie1_y"] = df["acc_bogie1_y"] > 0
    write_logger_csv(path, df)
    rec = _reject(tmp_path, path, cmap)
    assert rec["error_class"] == "NonNumericError" and rec["column"] == "acc_bogie1_y"
    assert "boolean values (True/False)" in rec["message"]


def test_a_long_line_and_a_nul_byte_are_rejected(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    lines = _lines(path)
    lines[50] = lines[50].rstrip("\n") + " " * 70_000 + "\n"
    path.write_text("".join(lines))
    rec = _reject(tmp_path, path, cmap)
    assert "line 51 is 70" in rec["message"] and "max_line_bytes cap of 65536" in rec["message"]
    write_logger_csv(path)
    raw = path.read_bytes()
    path.write_bytes(raw[:5000] + b"\x00" + raw[5000:])
    assert "NUL byte in line" in _reject(tmp_path / "b", path, cmap)["message"]


def test_a_1_GB_nul_tail_is_a_clean_reject_in_bounded_memory(tmp_path, cmap):
    """A sparse 1 GiB tail of NUL bytes (no disk used): rejected by the line cap, not MemoryError."""
    path = tmp_path / f"{NAME}.csv"
    write_logger_csv(path)
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size + (1 << 30))
    tracemalloc.start()
    with pytest.raises(CorruptFileError, match="longer than the max_line_bytes cap of 65536 bytes"):
        run = open_csv(path, cmap, 1000)
        for _ in run.chunks:
            pass
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 16 * 2**20  # one 1 MiB block plus a line, not the tail


def test_a_clock_jump_beyond_the_cap_is_rejected_before_the_grid_is_built(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    df = logger_frame()
    df.loc[1000:, "t"] += 2 * 86400 * 1000.0  # the clock jumps 2 days at data row 1001
    write_logger_csv(path, df)
    tracemalloc.start()
    rec = _reject(tmp_path, path, cmap)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert rec["error_class"] == "TimeOrderError" and rec["column"] == "time_s"
    assert "time jumps 172800 s at data row 1001" in rec["message"] and "max_record_gap_s = 600 s" in rec["message"]
    assert peak < 100 * 2**20  # 2 days at 100 Hz would be 17 M rows (> 1 GB)


def test_bom_quoted_header_and_nan_text_still_ingest(tmp_path, cmap):
    path = tmp_path / f"{NAME}.csv"
    df = logger_frame()
    df.loc[10:12, "acc_bogie1_y"] = np.nan
    text = df.to_csv(index=False, na_rep="NaN")
    assert ",NaN," in text
    header, rest = text.split("\n", 1)
    header = ",".join(f'"{h}"' for h in header.split(","))
    path.write_bytes(("\ufeff" + header + "\n" + rest).encode())
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    row = read_catalogue(tmp_path / "ds").iloc[0]
    assert np.isclose(row["speed_m_s"], 20.0) and row["n_interpolated_samples"] > 0  # the NaN rows: a short gap


def test_quoted_delimiters_and_blank_lines_are_not_width_errors(tmp_path, cmap):
    """The csv route (a quote in the block) and the fast route (delimiter counts) agree on good files."""
    path = tmp_path / f"{NAME}.csv"
    df = logger_frame()
    df["note"] = ""
    df.loc[1500, "note"] = "stop, then go"  # a quoted comma from row 1501 on
    text = df.to_csv(index=False)
    lines = text.splitlines(keepends=True)
    lines.insert(10, "\n")  # a blank line in the fast part
    path.write_text("".join(lines))
    s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 1, s.rejected
    lines[2000] = lines[2000].rstrip("\n") + ",9\n"  # now a width error after the quote: named by the csv route
    path.write_text("".join(lines))
    rec = _reject(tmp_path / "b", path, cmap)
    assert "data row 1999 (line 2001) has 7 fields, the header has 6" in rec["message"]
