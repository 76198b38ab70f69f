"""Dataset reader API and layout (docs/contracts.md section 2)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import (
    PARTITIONING, iter_runs, open_runs, read_catalogue, read_rejects, read_run, run_relpath,
)
from test_ingest_support import small_config, write_logger_csv, write_map, write_sim_run


def test_empty_dataset_reads_as_empty(tmp_path):
    assert read_catalogue(tmp_path).empty and read_rejects(tmp_path) == []
    assert list(iter_runs(tmp_path)) == []
    with pytest.raises(KeyError, match="run_id 'nope' not in the catalogue"):
        read_run(tmp_path, "nope")


def test_layout_paths():
    assert run_relpath("sim", "r1") == "runs/source=sim/run_id=r1/version=1/part-0.parquet"
    assert run_relpath("sim", "r1", 3) == "runs/source=sim/run_id=r1/version=3/part-0.parquet"
    assert run_relpath("vehicle", "x", 2, "v1", "2026-01-02") == \
        "runs/source=vehicle/vehicle=v1/date=2026-01-02/run_id=x/version=2/part-0.parquet"
    with pytest.raises(ValueError, match="unknown source 'lab'"):
        run_relpath("lab", "r1")
    assert all(f.type == "string" for schema in PARTITIONING.values() for f in schema)


@pytest.fixture
def mixed(tmp_path, rng):
    write_sim_run(tmp_path / "in" / "007.parquet", rng, run_id="007")
    write_sim_run(tmp_path / "in" / "008.parquet", rng, run_id="008")
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    write_logger_csv(tmp_path / "in" / "log_2026-12-01.csv")
    write_logger_csv(tmp_path / "in" / "log_2026-12-02.csv", rate_Hz=250.0)
    s = ingest.run(small_config(), [tmp_path / "in"], tmp_path / "ds", channel_map=cmap)
    assert len(s.ingested) == 4, s.rejected
    return tmp_path / "ds"


def test_iter_runs_and_read_run_agree(mixed):
    got = {rid: (df, meta) for rid, df, meta in iter_runs(mixed)}
    assert set(got) == {"007", "008", "mk3-42107_log_2026-12-01", "mk3-42107_log_2026-12-02"}
    for rid, (df, meta) in got.items():
        df2, meta2 = read_run(mixed, rid)
        assert df.equals(df2) and meta == meta2
        assert (df["run_id"] == rid).all() and meta["run_id"] == rid
    sub = [rid for rid, _, _ in iter_runs(mixed, run_ids=["008"])]
    assert sub == ["008"]


def test_partitioned_readers_keep_string_keys(mixed):
    sim = open_runs(mixed, "sim").to_table(columns=["run_id", "time_s"]).to_pandas()
    assert sorted(sim["run_id"].unique()) == ["007", "008"]  # not 7 and 8
    veh = open_runs(mixed, "vehicle").to_table(columns=["run_id", "vehicle", "date"]).to_pandas()
    assert sorted(veh["date"].unique()) == ["2026-12-01", "2026-12-02"]
    assert set(veh["vehicle"]) == {"mk3-42107"}
    # same rows through the catalogue route and the dataset route
    cat = read_catalogue(mixed)
    assert len(sim) + len(veh) == cat["n_samples"].sum()


def test_catalogue_row_per_run(mixed):
    cat = read_catalogue(mixed).set_index("run_id")
    assert cat.index.is_unique and len(cat) == 4
    for col in ("source", "vehicle", "section", "speed_m_s", "duration_s", "channels", "content_sha256",
                "ingest_time", "code_version"):
        assert cat[col].notna().all(), col
    assert cat.loc["007", "source"] == "sim" and cat.loc["mk3-42107_log_2026-12-01", "source"] == "vehicle"
    np.testing.assert_allclose(cat.loc["mk3-42107_log_2026-12-02", "speed_m_s"], 20.0, rtol=1e-12)
    assert cat.loc["mk3-42107_log_2026-12-02", "input_rate_Hz"] == pytest.approx(250.0)
    assert cat["content_sha256"].str.len().eq(64).all()


def test_catalogue_carries_fleet_variation_for_sim_runs_only():
    """Issue 10 metadata contract: sim runs carry the vehicle draw and families, real runs leave them null."""
    from pipeline.dataset import CATALOGUE_COLUMNS, SIM_EXTRA, catalogue_row

    names = ("vehicle_id", "damper_model", "creep_model", "track_spectrum", "variant_seed", "vehicle_params_json")
    assert set(names) <= set(CATALOGUE_COLUMNS) and set(names) <= set(SIM_EXTRA)
    stats = {"n_samples": 100, "t_first": 0.0, "t_last": 0.99, "channels": "a", "n_gap_samples": 0,
             "n_interpolated_samples": 0, "n_duplicate_rows_dropped": 0, "speed_sum": 100.0, "speed_n": 100}
    variant = {"vehicle_id": "mk3-003", "damper_model": "hydraulic", "creep_model": "polach",
               "track_spectrum": "fra6", "variant_seed": 7003, "vehicle_params_json": '{"conicity": 0.2}'}
    sim = catalogue_row({"source": "sim", "run_id": "r", "speed_m_s": 1.0, **variant}, stats, "p")
    assert {k: sim[k] for k in names} == variant
    real = catalogue_row({"source": "vehicle", "run_id": "x", **variant}, stats, "p")
    assert all(real[k] is None for k in names)


def test_latest_rows_are_the_rows_read_run_reads(mixed):
    """latest_rows (looked up once for every run) and read_run_row give what read_run gives, run by run."""
    from pipeline.dataset import latest_rows, read_run_row

    cat = read_catalogue(mixed)
    rows = latest_rows(cat)
    assert set(rows) == set(cat["run_id"])
    for rid, row in rows.items():
        df, meta = read_run(mixed, rid)
        df2, meta2 = read_run_row(mixed, row)
        assert df.equals(df2) and meta == meta2
        assert {k: type(v) for k, v in meta.items()} == {k: type(v) for k, v in meta2.items()}
        df3, _ = read_run_row(mixed, row, columns=["time_s", "distance_m"])
        assert df3.equals(df[["time_s", "distance_m"]])


def test_latest_rows_choose_as_read_run_does_with_versions():
    """Versions: the latest flag decides (a missing flag counts as latest), a run without a latest row takes
    its highest version, a catalogue without the flag the highest version; the same rows as read_run's lookup."""
    import pandas as pd

    from pipeline.dataset import _row, latest_rows

    cat = pd.DataFrame({"run_id": ["a", "a", "b", "b", "c", "c", "d"], "version": [1, 2, 2, 1, 1, 2, 1],
                        "is_latest": [False, True, None, False, False, False, True],
                        "path": [f"p{i}" for i in range(7)]})
    for table in (cat, cat.drop(columns="is_latest")):
        rows = latest_rows(table)
        for rid in "abcd":
            want = _row(table, rid, "ds").to_dict()
            assert rows[rid] == want, (rid, rows[rid], want)
    assert latest_rows(cat)["c"]["path"] == "p5" and latest_rows(cat)["b"]["path"] == "p2"
