"""The OOD flag (models/ood.py) on conditions left out of training: how often it fires, and the accuracy there.

Issue 10 goal: the flag fires on >= 90 % of the windows of a condition left out of training where
the model's accuracy is below 0.5, and on <= 5 % of in-distribution windows. Until the simulator's
model-structure families land, the left-out conditions are today's grid axes: train on one speed
(or irregularity scale) and test on the other. Gradient boosting per sensor set, with fewer
iterations than configs/train.yaml (100, to keep this quick); the detector exactly as training fits it.

    .venv/bin/python bench/ood.py --features data/features/features.parquet

Prints, per sensor set and left-out condition: accuracy and flag rate on the held-out condition,
on the in-distribution test windows (repeat and unseen track at the trained condition), and
the in-distribution validation threshold.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # the repo's packages before bench/features.py

from pipeline.dataset import read_feature_table  # noqa: E402
from pipeline.feature_config import load_sensor_sets  # noqa: E402
from pipeline.splits import assign_splits, load_splits  # noqa: E402
from pipeline.training import load_train_config, run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--features", default="data/features/features.parquet")
    ap.add_argument("--sets", nargs="+", default=["paper_full", "bogie_acc"])
    ap.add_argument("--max-iter", type=int, default=100)
    args = ap.parse_args()
    table, _, meta = read_feature_table(args.features)
    splits = load_splits()
    cfg = load_train_config()
    cfg = dataclasses.replace(cfg, register=False, gradient_boosting=dataclasses.replace(
        cfg.gradient_boosting, max_iter=args.max_iter))
    sets = load_sensor_sets()
    split = assign_splits(table, splits).to_numpy()
    kmh = np.round(table["speed_m_s"].to_numpy(float) * 3.6 / 50.0) * 50.0  # 100 or 200 (+-5 % jitter)
    scale = table["irregularity_scale"].to_numpy(float)
    cases = [("speed", "200 km/h", kmh == 200.0), ("speed", "100 km/h", kmh == 100.0),
             ("scale", "1.0", scale == 1.0), ("scale", "0.5", scale == 0.5)]
    labelled = table["label"].notna().to_numpy() & (table["misalignment_s"].to_numpy(float) == 0.0)
    print(f"{'set':11s} {'trained on':14s} {'windows':>8s} {'acc':>6s} {'flagged':>8s} | "
          f"{'in-dist acc':>11s} {'flagged':>8s} | threshold")
    for set_name in args.sets:
        for axis, trained, keep in cases:
            sub = table[keep].reset_index(drop=True)
            t0 = time.perf_counter()
            res = run("gradient_boosting", cfg, splits, sub, feature_config=meta.get("config"),
                      sensor_set=sets[set_name])
            cols = list(res.input.feature_columns)
            out = labelled & ~keep
            ind = labelled & keep & np.isin(split, ["repeat_track", "unseen_track"])
            line = [f"{set_name:11s} {axis + ' ' + trained:14s}"]
            for rows in (out, ind):
                X = table.loc[rows, cols]
                acc = float(np.mean(res.model.predict(X) == table.loc[rows, "label"].to_numpy(int)))
                flag = float(np.mean(res.ood.flag(X.to_numpy(float))[1]))
                line.append(f"{int(rows.sum()):8d} {acc:6.3f} {flag:8.3f}" if rows is out else f"{acc:11.3f} {flag:8.3f}")
            print(" | ".join(line) + f" | {res.ood.threshold:.2f}  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
