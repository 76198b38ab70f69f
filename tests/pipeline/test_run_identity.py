"""Run identity (issue 13, items 1 and 2): a new version never overwrites another run, and
inputs that sanitise to one name stay separate runs."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.config import CONFIG_DIR, load_config
from pipeline.dataset import empty_catalogue, latest_runs, read_catalogue, read_run
from pipeline.run_identity import MAX_ID_CHARS, assign, source_key
from pipeline.stages.simulate import GridConfig, grid_specs
from test_ingest_support import logger_frame, small_config, write_logger_csv, write_map, write_sim_run


def _acc(ds, run_id, version=None):
    df, _ = read_run(ds, run_id, version=version)
    return df["bogie1_lateral_acc_m_s2"].to_numpy()


def _assert_catalogue_agrees_with_files(ds):
    cat = read_catalogue(ds)
    assert not cat.duplicated(["run_id", "version"]).any()
    assert cat["path"].is_unique
    assert (latest_runs(cat).groupby("run_id").size() == 1).all()
    for rel in cat["path"]:
        assert (ds / rel).is_file(), rel


def test_new_version_of_r7_does_not_overwrite_run_r7_v2(tmp_path):
    # issue 13 item 1: version 2 of R7 used to be named R7-v2 and overwrote the real run R7-v2
    ds = tmp_path / "ds"
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    write_sim_run(a, np.random.default_rng(1), run_id="R7")
    df_b = write_sim_run(b, np.random.default_rng(2), run_id="R7-v2")
    ingest.run(small_config(), [a, b], ds)
    df_a2 = write_sim_run(a, np.random.default_rng(3), run_id="R7")  # changed content, same source
    s = ingest.run(small_config(), [a], ds)
    assert s.ingested == ["R7"] and not s.rejected
    cat = read_catalogue(ds)
    assert sorted(zip(cat["run_id"], cat["version"])) == [("R7", 1), ("R7", 2), ("R7-v2", 1)]
    np.testing.assert_array_equal(_acc(ds, "R7-v2"), df_b["bogie1_lateral_acc_m_s2"])
    np.testing.assert_array_equal(_acc(ds, "R7"), df_a2["bogie1_lateral_acc_m_s2"])
    _assert_catalogue_agrees_with_files(ds)


def test_changed_log_does_not_overwrite_a_file_named_like_its_next_version(tmp_path):
    ds, cmap = tmp_path / "ds", load_channel_map(write_map(tmp_path / "map.yaml"))
    first, second = tmp_path / "log_2026-12-01.csv", tmp_path / "log_2026-12-01-v2.csv"
    write_logger_csv(first)
    write_logger_csv(second, logger_frame(rng=np.random.default_rng(4)))
    ingest.run(small_config(), [first, second], ds, channel_map=cmap)
    before = _acc(ds, "mk3-42107_log_2026-12-01-v2")
    write_logger_csv(first, logger_frame(rng=np.random.default_rng(5)))
    s = ingest.run(small_config(), [first, second], ds, channel_map=cmap)
    assert s.ingested == ["mk3-42107_log_2026-12-01"] and s.duplicates == [str(second)]
    cat = read_catalogue(ds)
    assert sorted(zip(cat["run_id"], cat["version"])) == [
        ("mk3-42107_log_2026-12-01", 1), ("mk3-42107_log_2026-12-01", 2), ("mk3-42107_log_2026-12-01-v2", 1)]
    np.testing.assert_array_equal(_acc(ds, "mk3-42107_log_2026-12-01-v2"), before)
    _assert_catalogue_agrees_with_files(ds)


def test_sim_ids_that_sanitise_alike_are_separate_runs(tmp_path):
    # issue 13 item 2: "a b" and "a\0b" both sanitise to "a-b"; neither may hide the other
    ds = tmp_path / "ds"
    for i, rid in enumerate(("a b", "a\0b", "a-b")):
        write_sim_run(tmp_path / f"in{i}.parquet", np.random.default_rng(i), run_id=rid)
    s = ingest.run(small_config(), sorted(tmp_path.glob("in*.parquet")), ds)
    assert len(s.ingested) == 3 and len(set(s.ingested)) == 3, s
    cat = read_catalogue(ds)
    assert (cat["version"] == 1).all() and cat["is_latest"].all()
    assert "a-b" in set(cat["run_id"])  # the faithful id keeps its plain name, whatever the order
    assert cat["source_key"].is_unique
    _assert_catalogue_agrees_with_files(ds)


def test_vehicle_files_that_sanitise_alike_or_share_a_name_are_separate_runs(tmp_path):
    ds = tmp_path / "ds"
    cmap = load_channel_map(write_map(tmp_path / "map.yaml", date="2026-12-01"))
    files = [tmp_path / "run 1_2026-12-01.csv", tmp_path / "run-1_2026-12-01.csv"]
    # the real-data trial: three recordings all named Accelerometer.csv in their own folders
    files += [tmp_path / f"rec{i}" / "Accelerometer.csv" for i in range(3)]
    for i, f in enumerate(files):
        f.parent.mkdir(exist_ok=True)
        write_logger_csv(f, logger_frame(rng=np.random.default_rng(10 + i)))
    s = ingest.run(small_config(), files, ds, channel_map=cmap)
    assert not s.rejected and len(set(s.ingested)) == 5
    cat = latest_runs(read_catalogue(ds))
    assert len(cat) == 5 and (cat["version"] == 1).all()
    assert "mk3-42107_run-1_2026-12-01" in set(cat["run_id"])
    _assert_catalogue_agrees_with_files(ds)
    # each run holds its own file's samples
    accs = [tuple(np.round(_acc(ds, rid)[:50], 9)) for rid in cat["run_id"]]
    assert len(set(accs)) == 5


def test_a_300_character_id_is_shortened_not_an_os_error(tmp_path):
    ds = tmp_path / "ds"
    write_sim_run(tmp_path / "long.parquet", np.random.default_rng(0), run_id="x" * 300)
    s = ingest.run(small_config(), [tmp_path / "long.parquet"], ds)
    assert not s.rejected and len(s.ingested[0]) <= MAX_ID_CHARS + 11
    _assert_catalogue_agrees_with_files(ds)


def test_default_grid_run_ids_are_kept_exactly():
    # features, splits and metrics key on these ids: ingest must not rename any of them
    specs = grid_specs(load_config(GridConfig, CONFIG_DIR / "simulate.yaml"))
    empty = empty_catalogue()
    assert len(specs) > 10
    for spec in specs:
        assert assign(empty, source_key("sim", spec.run_id, None), spec.run_id) == (spec.run_id, spec.run_id, 1)


def test_assign_is_stable_and_versions_link_one_source_only():
    empty = empty_catalogue()
    k1, k2 = source_key("sim", "a b", None), source_key("sim", "a\0b", None)
    # the disambiguator is a function of the raw source identity only
    assert assign(empty, k1, "a b")[0] == assign(empty, k1, "a b")[0] != assign(empty, k2, "a\0b")[0]
    cat = pd.DataFrame({"run_id": ["a-b"], "base_run_id": ["a-b"], "version": [1], "source_key": ["sim:a-b"]})
    assert assign(cat, "sim:a-b", "a-b") == ("a-b", "a-b", 2)  # same source: next version, same run_id
    run_id, base, version = assign(cat, k1, "a b")
    assert run_id.startswith("a-b-") and run_id != "a-b" and version == 1
