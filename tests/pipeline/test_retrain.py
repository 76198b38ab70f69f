"""Retrain: promotion rule, exit codes, lock, dry run and incremental features (stand-in stages)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.locks import FileLock, LockedError
from pipeline.promotion import decide
from pipeline.stages.retrain import (EXIT_KEPT, EXIT_LOCKED, EXIT_NOTHING_NEW, EXIT_PROMOTED, RetrainConfig,
                                     RetrainPaths, Steps, load_retrain_config, run)

CFG = RetrainConfig(metric="macro_f1", margin=0.02)


@pytest.mark.parametrize("challenger, champion, promote", [
    (0.80, None, True),    # no champion yet
    (0.80, 0.80, True),    # equal
    (0.79, 0.80, True),    # worse, but within the 0.02 margin
    (0.781, 0.80, True),   # 0.019 worse: still within
    (0.77, 0.80, False),   # 0.03 worse: beyond the margin
    (0.95, 0.80, True),    # better
    (math.nan, 0.80, False),  # a broken challenger never promotes
])
def test_decide_margin_rule(challenger, champion, promote):
    d = decide({"macro_f1": challenger}, None if champion is None else {"macro_f1": champion}, "macro_f1", 0.02)
    assert d.promote is promote
    assert d.challenger == challenger or math.isnan(challenger)


class FakeSteps(Steps):
    """In-memory stages: each drop file is one run; the challenger's score is set by the test."""

    def __init__(self, cfg, challenger_score=0.9, champion_score=None):
        super().__init__(cfg)
        self.ingested_files: set[str] = set()
        self.runs: list[str] = []
        self.featurized: list[list[str]] = []
        self.challenger_score, self.champion_score = challenger_score, champion_score
        self.published: list[dict] = []
        self.promoted: list[str] = []

    def pending_files(self, drop, dataset):
        return sorted(p for p in Path(drop).iterdir() if p.is_file() and p.name not in self.ingested_files)

    def ingest(self, files, dataset):
        new = []
        for p in files:
            self.ingested_files.add(p.name)
            new.append(p.stem)
        self.runs += new
        return new

    def latest_runs(self, dataset):
        return pd.DataFrame({"run_id": self.runs, "date": "2026-11-01"})

    def featurize(self, dataset, run_ids):
        self.featurized.append(list(run_ids))
        n = 3
        table = pd.DataFrame({"run_id": np.repeat(run_ids, n), "section": "S01",
                              "window_start_s": np.tile([0.0, 5.0, 10.0], len(run_ids)),
                              "window_end_s": np.tile([5.0, 10.0, 15.0], len(run_ids)),
                              "window_start_m": 0.0, "window_end_m": 1.0, "label": np.nan,
                              "label_fraction": 0.0, "x": 1.0})
        return table, None

    def train(self, table, raw, out_dir):
        out_dir.mkdir(parents=True)
        (out_dir / "manifest.json").write_text(json.dumps({"family": "fake", "feature_columns": ["x"]}))
        return out_dir

    def evaluate(self, model_dir, table, raw):
        score = self.champion_score if "champion" in str(model_dir) else self.challenger_score
        return {"macro_f1": score, "accuracy": score, "n_windows": len(table)}

    def champion(self, work):
        return None if self.champion_score is None else (work / "champion-v1", "1")

    def publish(self, challenger_dir, table, raw, decision, challenger, champion, champion_version, context):
        self.published.append({"decision": decision, "challenger": challenger, "champion": champion,
                               "champion_version": champion_version})
        return str(len(self.published) + 1)

    def promote(self, version):
        self.promoted.append(version)


def _paths(tmp_path, **kw):
    drop = tmp_path / "drop"
    drop.mkdir(exist_ok=True)
    return RetrainPaths(drop=drop, dataset=tmp_path / "ds", features=tmp_path / "features.parquet", raw=None,
                        work=tmp_path / "work", **kw)


def test_exit_codes_nothing_new_promoted_kept(tmp_path):
    paths = _paths(tmp_path)
    steps = FakeSteps(CFG, challenger_score=0.85, champion_score=None)
    assert run(CFG, paths, steps).exit_code == EXIT_NOTHING_NEW
    assert steps.published == []

    (paths.drop / "r001.parquet").write_bytes(b"a")
    out = run(CFG, paths, steps)
    assert out.exit_code == EXIT_PROMOTED and steps.promoted == ["2"]
    assert "no champion yet" in out.message

    # Same drop folder again: nothing new, nothing trained.
    assert run(CFG, paths, steps).exit_code == EXIT_NOTHING_NEW
    assert len(steps.published) == 1

    # A new run, and a champion the challenger trails by 0.05 > margin 0.02: kept, but both logged.
    (paths.drop / "r002.parquet").write_bytes(b"b")
    steps.champion_score, steps.challenger_score = 0.90, 0.85
    out = run(CFG, paths, steps)
    assert out.exit_code == EXIT_KEPT and steps.promoted == ["2"]
    logged = steps.published[-1]
    assert logged["challenger"]["macro_f1"] == 0.85 and logged["champion"]["macro_f1"] == 0.90
    assert logged["decision"].promote is False and logged["champion_version"] == "1"
    assert json.loads((paths.work / "last_retrain.json").read_text())["decision"]["promote"] is False


def test_features_are_rebuilt_incrementally(tmp_path):
    paths = _paths(tmp_path)
    steps = FakeSteps(CFG)
    for name in ("r001", "r002"):
        (paths.drop / f"{name}.parquet").write_bytes(name.encode())
    run(CFG, paths, steps)
    (paths.drop / "r003.parquet").write_bytes(b"c")
    run(CFG, paths, steps)
    assert steps.featurized == [["r001", "r002"], ["r003"]]
    table = pd.read_parquet(paths.features)
    assert sorted(table["run_id"].unique()) == ["r001", "r002", "r003"] and len(table) == 9
    # r002 superseded by a new version: its old windows leave the table, the new version is featurised.
    steps.runs[steps.runs.index("r002")] = "r002-v2"
    run(CFG, paths, steps)
    assert steps.featurized[-1] == ["r002-v2"]
    assert sorted(pd.read_parquet(paths.features)["run_id"].unique()) == ["r001", "r002-v2", "r003"]


def test_dry_run_changes_nothing(tmp_path):
    paths = _paths(tmp_path)
    steps = FakeSteps(CFG)
    assert run(CFG, paths, steps, dry_run=True).exit_code == EXIT_NOTHING_NEW
    (paths.drop / "r001.parquet").write_bytes(b"a")
    out = run(CFG, paths, steps, dry_run=True)
    assert out.exit_code == EXIT_PROMOTED and "would ingest 1 file" in out.message
    assert steps.ingested_files == set() and steps.published == [] and not paths.features.exists()
    assert not (paths.work / "retrain.lock").exists()


def test_events_label_fleet_runs_during_retrain(tmp_path):
    events = tmp_path / "events.csv"
    events.write_text("run_id,start_s,end_s,level\nr001,0,10,very_low\n")
    paths = _paths(tmp_path, events=events)
    (paths.drop / "r001.parquet").write_bytes(b"a")
    steps = FakeSteps(CFG)
    run(CFG, paths, steps)
    t = pd.read_parquet(paths.features)
    np.testing.assert_array_equal(t["label"].to_numpy(), [3.0, 3.0, np.nan])  # third window 10-15 s uncovered


_HOLDER = """
import sys, time
from pipeline.locks import FileLock
lock = FileLock(sys.argv[1]).acquire()
print("held", flush=True)
time.sleep(float(sys.argv[2]))
"""


def test_lock_held_by_live_process_gives_exit_75(tmp_path):
    lock_path = tmp_path / "work" / "retrain.lock"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(lock_path), "30"], stdout=subprocess.PIPE, env=env)
    try:
        assert holder.stdout.readline().strip() == b"held"
        with pytest.raises(LockedError, match=rf"pid {holder.pid}"):
            FileLock(lock_path).acquire()
        paths = _paths(tmp_path)
        out = run(CFG, paths, FakeSteps(CFG))
        assert out.exit_code == EXIT_LOCKED and "another retrain holds the lock" in out.message
    finally:
        holder.kill()
        holder.wait()
    # The holder died without releasing: its file is stale and is taken over.
    lock = FileLock(lock_path).acquire()
    assert lock.stale_holder["pid"] == holder.pid
    lock.release()
    with FileLock(lock_path) as again:  # a clean release leaves nothing stale
        assert again.stale_holder is None


def test_retrain_config_loads_and_rejects_unknown_keys(tmp_path):
    cfg = load_retrain_config()
    assert cfg.margin >= 0 and cfg.benchmark_split
    bad = tmp_path / "retrain.yaml"
    bad.write_text("margn: 0.1\n")
    with pytest.raises(ValueError, match=r"retrain\.yaml.*margn"):
        load_retrain_config(bad)


def test_cli_prints_exit_code(tmp_path, capsys):
    from pipeline.cli import main

    drop = tmp_path / "drop"
    drop.mkdir()
    rc = main(["retrain", "--drop", str(drop), "--dataset", str(tmp_path / "ds"), "--features",
               str(tmp_path / "f.parquet"), "--work", str(tmp_path / "w"), "--dry-run"])
    assert rc == EXIT_NOTHING_NEW
    assert "nothing new" in capsys.readouterr().out
    rc = main(["retrain", "--drop", str(tmp_path / "missing"), "--dataset", str(tmp_path / "ds"), "--features",
               str(tmp_path / "f.parquet"), "--work", str(tmp_path / "w"), "--dry-run"])
    assert rc == 1 and "drop folder" in capsys.readouterr().err


class Killed(BaseException):
    """Stands in for SIGKILL at a step: nothing after it runs, no except clause catches it."""


class KillingSteps(FakeSteps):
    """FakeSteps that die once at ``step`` (after the feature table was written, for train and later)."""

    def __init__(self, cfg, step):
        super().__init__(cfg)
        self.kill_at = step

    def _maybe_die(self, step):
        if self.kill_at == step:
            self.kill_at = None
            raise Killed(step)

    def train(self, table, raw, out_dir):
        self._maybe_die("train")
        return super().train(table, raw, out_dir)

    def evaluate(self, model_dir, table, raw):
        self._maybe_die("evaluate")
        return super().evaluate(model_dir, table, raw)

    def publish(self, *args):
        self._maybe_die("publish")
        return super().publish(*args)

    def promote(self, version):
        self._maybe_die("promote")
        return super().promote(version)


@pytest.mark.parametrize("step", ["train", "evaluate", "publish", "promote"])
def test_a_retrain_killed_at_any_step_is_finished_by_the_next_call(tmp_path, step):
    paths = _paths(tmp_path)
    steps = KillingSteps(CFG, step)
    for name in ("r001", "r002"):
        (paths.drop / f"{name}.parquet").write_bytes(name.encode())
    with pytest.raises(Killed):
        run(CFG, paths, steps)
    assert (paths.work / "journal.json").exists()
    assert pd.read_parquet(paths.features)["run_id"].nunique() == 2  # the new runs are in the table already
    out = run(CFG, paths, steps)  # the rerun used to say "nothing new" (exit 4)
    assert out.exit_code == EXIT_PROMOTED, out.message
    assert out.details["new_runs"] == ["r001", "r002"]
    assert steps.featurized == [["r001", "r002"]]  # featurised once, not again on resume
    assert len(steps.published) == 1  # registered once, whichever step died
    assert steps.promoted == ["2"]
    assert not (paths.work / "journal.json").exists() and (paths.work / "journal-done.json").exists()
    assert run(CFG, paths, steps).exit_code == EXIT_NOTHING_NEW  # and then there is nothing new
