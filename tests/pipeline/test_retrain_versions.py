"""Retrain and run versions: a new version keeps its run_id (docs/ingest.md "Run identity").

Retrain keys its incremental feature table on (run_id, version): a changed file's new version
is re-featurised and the old version's windows leave the table.
"""

import pandas as pd

from pipeline.stages.retrain import EXIT_PROMOTED, run
from test_retrain import CFG, FakeSteps, _paths


class VersionedSteps(FakeSteps):
    """FakeSteps whose catalogue and feature table carry each run's version."""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.versions: dict[str, int] = {}

    def ingest(self, files, dataset):
        new = super().ingest(files, dataset)
        for rid in new:
            self.versions.setdefault(rid, 1)
        return new

    def latest_runs(self, dataset):
        return pd.DataFrame({"run_id": self.runs, "version": [self.versions[r] for r in self.runs],
                             "date": "2026-11-01"})

    def featurize(self, dataset, run_ids):
        table, raw = super().featurize(dataset, run_ids)
        table["version"] = table["run_id"].map(self.versions)
        return table, raw


def test_a_new_version_of_a_run_is_refeaturised(tmp_path):
    paths = _paths(tmp_path)
    steps = VersionedSteps(CFG)
    for name in ("r001", "r002"):
        (paths.drop / f"{name}.parquet").write_bytes(name.encode())
    run(CFG, paths, steps)
    steps.versions["r002"] = 2  # the drop file of r002 changed and was ingested as version 2
    assert run(CFG, paths, steps).exit_code == EXIT_PROMOTED
    assert steps.featurized[-1] == ["r002"]
    table = pd.read_parquet(paths.features)
    assert sorted(zip(table["run_id"], table["version"])) == sorted([("r001", 1)] * 3 + [("r002", 2)] * 3)
