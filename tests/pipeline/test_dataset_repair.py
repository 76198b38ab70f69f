"""``adhesion dataset check / repair`` (issue 13, items 3 and 11): the catalogue rebuilt from the
run files equals the one ingest wrote; orphans are reported and adopted; a truncated catalogue
names the repair command; a broken rejects.jsonl line does not block ingest."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pipeline import dataset_check as dataset_cli
from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.dataset import CATALOGUE, REJECTS, CatalogueError, read_catalogue, read_rejects, write_catalogue
from test_ingest_support import REPO, small_config, write_logger_csv, write_map, write_sim_run


@pytest.fixture
def ds(tmp_path):
    """A dataset with sim runs (one in two versions) and a logger run."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(3):
        write_sim_run(inputs / f"r{i}.parquet", np.random.default_rng(i), run_id=f"r{i}")
    write_logger_csv(inputs / "log_2026-12-01.csv")
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    out = tmp_path / "ds"
    ingest.run(small_config(), [inputs], out, channel_map=cmap)
    write_sim_run(inputs / "r0.parquet", np.random.default_rng(9), run_id="r0")  # version 2 of r0
    ingest.run(small_config(), [inputs], out, channel_map=cmap)
    return out


def _sorted(cat):
    return cat.sort_values(["run_id", "version"]).reset_index(drop=True)


def test_rebuilt_catalogue_equals_the_ingested_one(ds):
    cat = read_catalogue(ds)
    assert len(cat) == 5 and sorted(cat.loc[cat["run_id"] == "r0", "version"]) == [1, 2]
    assert dataset_cli.check(ds).ok
    rebuilt = dataset_cli.rebuild_catalogue(ds)
    pd.testing.assert_frame_equal(_sorted(rebuilt)[cat.columns], _sorted(cat), check_dtype=False)


def test_truncated_catalogue_names_repair_and_repair_restores_it(ds):
    cat = read_catalogue(ds)
    raw = (ds / CATALOGUE).read_bytes()
    (ds / CATALOGUE).write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CatalogueError, match="adhesion dataset repair"):
        read_catalogue(ds)
    assert not dataset_cli.check(ds).ok
    before, after = dataset_cli.repair(ds)
    assert before.catalogue_error and after.ok
    pd.testing.assert_frame_equal(_sorted(read_catalogue(ds))[cat.columns], _sorted(cat), check_dtype=False)


def test_orphan_run_file_is_reported_then_adopted(ds):
    cat = read_catalogue(ds)
    keep = cat[cat["run_id"] != "r1"]
    write_catalogue(ds, keep)  # as if the ingest of r1 was killed after its run file was renamed into place
    rep = dataset_cli.check(ds)
    assert rep.orphans == ["runs/source=sim/run_id=r1/version=1/part-0.parquet"] and not rep.ok
    _, after = dataset_cli.repair(ds)
    assert after.ok and sorted(read_catalogue(ds)["run_id"].unique()) == sorted(cat["run_id"].unique())


def test_missing_file_and_duplicate_rows_are_reported(ds):
    cat = read_catalogue(ds)
    write_catalogue(ds, pd.concat([cat, cat.iloc[[0]]], ignore_index=True))
    (ds / cat.iloc[1]["path"]).unlink()
    rep = dataset_cli.check(ds)
    assert rep.duplicates == [f"{cat.iloc[0]['run_id']} version {cat.iloc[0]['version']}"]
    assert len(rep.missing_files) == 1
    _, after = dataset_cli.repair(ds)
    assert after.ok and len(read_catalogue(ds)) == len(cat) - 1


def test_cli_check_exit_codes(ds):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "pipeline", "dataset", *args, str(ds)], cwd=REPO,
                              capture_output=True, text=True, timeout=120)

    ok = cli("check")
    assert ok.returncode == 0 and "consistent" in ok.stdout, ok.stderr
    (ds / CATALOGUE).write_bytes(b"PAR1 truncated")
    bad = cli("check")
    assert bad.returncode == 1 and "unreadable catalogue" in bad.stdout
    fixed = cli("repair")
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert cli("check").returncode == 0


def test_a_broken_rejects_line_does_not_block_ingest(tmp_path, caplog):
    out = tmp_path / "ds"
    (tmp_path / "empty.csv").write_bytes(b"")
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    ingest.run(small_config(), [tmp_path / "empty.csv"], out, channel_map=cmap)
    with open(out / REJECTS, "a") as fh:
        fh.write('{"file": "x", "error_cl\n')  # cut short by a full disk
    write_sim_run(tmp_path / "r.parquet", np.random.default_rng(0), run_id="r")
    s = ingest.run(small_config(), [tmp_path / "r.parquet"], out)
    assert s.ingested == ["r"]
    assert f"{out / REJECTS}: line 2 is not JSON" in caplog.text
    assert [r["file"] for r in read_rejects(out)] == [str(tmp_path / "empty.csv")]
