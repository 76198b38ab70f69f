"""Hypothesis fuzzing of the CSV reader (issue 13): random truncation, extra fields and bad bytes.

Every outcome is either an ingested run equal to the clean file's (a truncated file: equal on the
samples its shorter input still determines) or a reject with a documented error class.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import read_rejects, read_run
from test_ingest_support import logger_frame, small_config, write_map

#: docs/ingest.md, "Rejects"
DOCUMENTED = {"EmptyFileError", "CorruptFileError", "FormatMismatchError", "MissingColumnError", "NonNumericError",
              "AllNaNChannelError", "TimeOrderError", "SampleRateError", "RangeError", "SpeedDistanceError",
              "IngestError"}
#: bytes that can never turn one valid number into another (no digits, sign, point, exponent, delimiter)
BAD = [b"\x00", b"\xff", b"x", b'"', b"\r", b"#", b"\xc3", b"\x1b"]
NAME = "log_2026-12-01.csv"


def _clean() -> bytes:
    df = logger_frame(rate_Hz=500.0, duration_s=1.2, rng=np.random.default_rng(5))
    return df.to_csv(index=False).encode()


CLEAN = _clean()
_REF: dict = {}


def _ingest(data: bytes):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        (d / NAME).write_bytes(data)
        cmap = load_channel_map(write_map(d / "map.yaml"))
        s = ingest.run(small_config(), [d / NAME], d / "ds", channel_map=cmap)
        if s.ingested:
            return read_run(d / "ds", s.ingested[0])[0].drop(columns="run_id"), None
        (rec,) = read_rejects(d / "ds")
        return None, rec


def _reference():
    if "df" not in _REF:
        _REF["df"], rec = _ingest(CLEAN)
        assert rec is None
    return _REF["df"]


def _check(data: bytes, may_be_prefix: bool = False) -> None:
    df, rec = _ingest(data)
    if df is None:
        assert rec["error_class"] in DOCUMENTED, rec
        assert rec["message"] and rec["file"].endswith(NAME)
        return
    ref = _reference()
    if not may_be_prefix:
        assert df.equals(ref)
        return
    # a shorter input changes only the samples within the filter's reach of its new end
    keep = df["time_s"] < df["time_s"].iloc[-1] - 0.1
    n = int(keep.sum())
    assert n == 0 or df[keep].reset_index(drop=True).equals(ref.iloc[:n].reset_index(drop=True))


SETTINGS = settings(max_examples=15, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.integers(min_value=0, max_value=len(CLEAN)))
def test_random_truncation(cut):
    _check(CLEAN[:cut], may_be_prefix=True)


@SETTINGS
@given(st.integers(min_value=1, max_value=600), st.sampled_from([b",1", b",", b",,7.5"]), st.booleans())
def test_extra_fields(row, extra, at_end):
    lines = CLEAN.split(b"\n")
    line = lines[row]
    lines[row] = line + extra if at_end else line[: len(line) // 2] + extra + line[len(line) // 2:]
    _check(b"\n".join(lines))


@SETTINGS
@given(st.lists(st.tuples(st.integers(min_value=0, max_value=len(CLEAN) - 1), st.sampled_from(BAD)),
                min_size=1, max_size=4))
def test_bad_bytes(edits):
    data = bytearray(CLEAN)
    for pos, byte in edits:
        data[pos:pos + 1] = byte
    _check(bytes(data))
