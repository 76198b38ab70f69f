"""The Arrow path of simulator runs (pipeline.adapters.arrow_chunks) against the pandas route it replaces.

Two routes to one answer: every function is compared with what the pandas route computes from
``batch.to_pandas()`` (the tables written, the range errors, the finite counts), and a whole ingest
through the Arrow path with one forced through pandas.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_ingest_support import small_config, write_sim_run

from pipeline import ingestion
from pipeline.adapters import arrow_chunks
from pipeline.adapters.base import RangeError
from pipeline.adapters.normalise import FiniteCounter, check_ranges
from pipeline.dataset import read_catalogue


def _batch(rng: np.random.Generator, n: int = 500) -> pa.RecordBatch:
    x = rng.standard_normal(n)
    x[rng.integers(0, n, 7)] = np.nan
    y = rng.standard_normal(n).astype(np.float32)
    y[3] = np.nan
    nulls = pa.array(40.0 + rng.standard_normal(n), mask=rng.random(n) < 0.05)  # Arrow nulls in a float column
    return pa.RecordBatch.from_arrays(
        [pa.array(np.arange(n) / 100.0), pa.array(x), pa.array(y), nulls,
         pa.array(rng.integers(0, 4, n).astype(np.int8)), pa.array(rng.integers(-5, 5, n)),
         pa.array(rng.random(n) < 0.5), pa.array(rng.integers(0, 9, n).astype(np.uint16))],
        names=["time_s", "ws1_yaw_rate_rad_s", "bogie1_lateral_acc_m_s2", "speed_m_s", "adhesion_level",
               "pass_count", "flag_x", "code_u16"])


def test_a_plain_batch_is_written_as_the_pandas_route_writes_it(rng):
    batch = _batch(rng)
    assert arrow_chunks.is_plain(batch)
    cols = arrow_chunks.columns(batch)
    fast = ingestion._table((batch, cols), "r001", None)
    ref = ingestion._table(batch.to_pandas(), "r001", None)
    assert fast.schema.equals(ref.schema, check_metadata=False)
    assert fast.equals(ref)  # nulls where pandas had NaN, types, run_id a string column
    for name in ("ws1_yaw_rate_rad_s", "bogie1_lateral_acc_m_s2", "speed_m_s"):  # NaN and nulls, as nulls
        assert fast.column(name).null_count == int(np.isnan(cols[name]).sum()) > 0
    # a second batch against the first one's schema (as the writer holds it, with metadata)
    schema = ref.schema.with_metadata({b"k": b"v"})
    again = ingestion._table((batch, cols), "r001", schema)
    assert again.equals(ingestion._table(batch.to_pandas(), "r001", schema))
    assert again.schema.metadata == schema.metadata


def test_columns_are_what_to_pandas_gives(rng):
    batch = _batch(rng)
    df = batch.to_pandas()
    for name, v in arrow_chunks.columns(batch).items():
        np.testing.assert_array_equal(v, df[name].to_numpy(dtype=float))


@pytest.mark.parametrize("case", ["int_null", "string", "run_id", "float16"])
def test_batches_the_arrow_path_cannot_reproduce_go_through_pandas(rng, case):
    n = 50
    t = pa.array(np.arange(n) / 100.0)
    extra = {"int_null": pa.array([1] * (n - 1) + [None], pa.int64()), "string": pa.array(["a"] * n),
             "run_id": pa.array(["x"] * n), "float16": pa.array(np.ones(n, np.float16))}[case]
    batch = pa.RecordBatch.from_arrays([t, extra], names=["time_s", "run_id" if case == "run_id" else "c"])
    assert not arrow_chunks.is_plain(batch)


def test_a_batch_whose_types_differ_from_the_files_schema_takes_the_pandas_route(rng):
    batch = _batch(rng)
    first = ingestion._table(batch.to_pandas(), "r001", None)
    other = pa.RecordBatch.from_arrays(
        [c.cast(pa.float64()) if f.name == "pass_count" else c for f, c in zip(batch.schema, batch.columns)],
        schema=pa.schema([pa.field(f.name, pa.float64() if f.name == "pass_count" else f.type)
                          for f in batch.schema]))
    assert arrow_chunks.table_with_run_id(other, arrow_chunks.columns(other), "r001", first.schema) is None
    # the pandas route casts it to the file's schema, as before
    assert ingestion._table((other, arrow_chunks.columns(other)), "r001", first.schema).schema.equals(first.schema)


def test_range_checks_and_finite_counts_match_the_dataframe_versions(rng):
    cfg = small_config().normalise
    for trial in range(30):
        batch = _batch(rng)
        df = batch.to_pandas()
        if trial % 3:  # out-of-range values in one or two columns
            for col in rng.choice(["ws1_yaw_rate_rad_s", "bogie1_lateral_acc_m_s2", "speed_m_s"],
                                  size=1 + trial % 2, replace=False):
                rows = rng.integers(0, len(df), 3)
                df.loc[rows, col] = 1e4 * rng.choice([-1.0, 1.0])
            batch = pa.RecordBatch.from_pandas(df, preserve_index=False)
            df = batch.to_pandas()
        errors = []
        for check in (lambda: check_ranges(df, cfg, "f.parquet", 1000),
                      lambda: arrow_chunks.check_ranges(arrow_chunks.columns(batch), cfg, "f.parquet", 1000)):
            try:
                check()
                errors.append(None)
            except RangeError as exc:
                errors.append((str(exc), exc.column))
        assert errors[0] == errors[1]
        assert (errors[0] is None) == (trial % 3 == 0)
        counter, counts = FiniteCounter(), {}
        counter.add(df)
        arrow_chunks.count_finite(counts, arrow_chunks.columns(batch))
        assert counts == counter.counts


def test_an_ingest_through_arrow_equals_one_forced_through_pandas(tmp_path, rng, monkeypatch):
    for i in range(3):
        write_sim_run(tmp_path / "raw" / f"r{i:03d}.parquet", rng, run_id=f"r{i:03d}", duration_s=4.0 + i)
    fast = ingestion.run(small_config(1000), [tmp_path / "raw"], tmp_path / "a")
    monkeypatch.setattr(arrow_chunks, "is_plain", lambda batch: False)
    slow = ingestion.run(small_config(1000), [tmp_path / "raw"], tmp_path / "b")
    assert fast.ingested == slow.ingested == ["r000", "r001", "r002"]
    ca, cb = read_catalogue(tmp_path / "a"), read_catalogue(tmp_path / "b")
    drop = ["ingest_time", "code_version"]
    pd.testing.assert_frame_equal(ca.drop(columns=drop), cb.drop(columns=drop), check_exact=True)
    for rel in ca["path"]:
        ta, tb = pq.read_table(tmp_path / "a" / rel), pq.read_table(tmp_path / "b" / rel)
        assert ta.equals(tb)
        assert pq.read_metadata(tmp_path / "a" / rel).metadata[b"adhesion_stats"] == \
            pq.read_metadata(tmp_path / "b" / rel).metadata[b"adhesion_stats"]


def test_a_stored_pandas_index_takes_the_pandas_route_and_is_not_a_channel(tmp_path, rng):
    """A run file written by plain ``df.to_parquet()`` from a filtered frame keeps its index as a column
    (``__index_level_0__``): ``to_pandas`` makes it the index again and the pandas route drops it, so the
    Arrow path must not take that batch; a RangeIndex (metadata only) still may."""
    from test_ingest_support import sim_frame, sim_metadata

    from pipeline.storage import METADATA_KEY

    df = sim_frame(rng, duration_s=4.0)
    meta = {METADATA_KEY: json.dumps(sim_metadata("r010", duration_s=4.0), default=str).encode()}
    stored = pa.Table.from_pandas(df.set_axis(np.arange(len(df)) * 2), preserve_index=True)
    stored = stored.replace_schema_metadata({**stored.schema.metadata, **meta})
    assert "__index_level_0__" in stored.schema.names
    (tmp_path / "raw").mkdir()
    pq.write_table(stored, tmp_path / "raw" / "r010.parquet")
    batch = next(pq.ParquetFile(tmp_path / "raw" / "r010.parquet").iter_batches())
    assert not arrow_chunks.is_plain(batch)
    ranged = pa.Table.from_pandas(df, preserve_index=None)  # a RangeIndex: metadata, no column
    assert arrow_chunks.is_plain(ranged.to_batches()[0])
    summary = ingestion.run(small_config(1000), [tmp_path / "raw"], tmp_path / "ds")
    assert summary.ingested == ["r010"]
    rel = read_catalogue(tmp_path / "ds")["path"].iloc[0]
    assert "__index_level_0__" not in pq.read_table(tmp_path / "ds" / rel).schema.names
