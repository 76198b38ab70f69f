"""Nested leave-one-family-out on the training split: the tree size of configs/train.yaml's gradient boosting.

    .venv/bin/python bench/family_cv.py [--features data/features/features.parquet] [--set paper_full]
                                        [--splits configs/splits.yaml] [--train-config configs/train.yaml]

Not a speed benchmark: the selection procedure behind ``gradient_boosting.max_leaf_nodes`` and
``min_samples_leaf`` (docs/models.md "Tree size chosen by nested family folds"). It reads only the
*training* split (``configs/splits.yaml``, the runs every model is fitted on): for each damper, creep-law
and track-spectrum family it fits on the other families' training runs and scores the family's own
training runs (macro-F1 over the four levels), for every setting of a small grid, and prints each
setting's worst and mean inner fold beside the current config's, with the fit time. No test split,
validation run or fold test window is read, so choosing by it is not choosing on the test data.

The model is the pipeline's ``GradientBoostingAdhesionClassifier`` (multi-class, or ``ordinal``: one
binary booster per level threshold) with the config's iterations and learning rate, without its isotonic
calibration (three times the fits): the settings are compared with each other, side by side, not with
the pipeline's numbers.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

GRID = {"max_leaf_nodes": [7, 31], "min_samples_leaf": [20, 200], "l2_regularization": [1.0, 10.0],
        "max_features": [1.0, 0.3], "ordinal": [False, True]}


def inner_folds(table, cfg, columns, params, gb, train) -> tuple[list[float], float]:
    """Macro-F1 of each inner family fold (rows of the boolean mask ``train`` only) and the CPU seconds of
    its fits."""
    from sklearn.metrics import f1_score

    from models.classifier import GradientBoostingAdhesionClassifier
    X, y = table[columns].to_numpy(float), table["label"].to_numpy(int)
    scores, t0 = [], time.process_time()
    for axis in cfg.unseen_family.axes:
        fam = table[axis].astype(str).to_numpy()
        for value in sorted(set(fam[train])):
            fit, test = train & (fam != value), train & (fam == value)
            if not fit.any() or not test.any():
                continue
            model = GradientBoostingAdhesionClassifier(max_iter=gb.max_iter, learning_rate=gb.learning_rate,
                                                       calibration="none", n_threads=1, random_state=0, **params)
            model.fit(X[fit], y[fit])
            scores.append(float(f1_score(y[test], model.predict(X[test]), average="macro", labels=[0, 1, 2, 3])))
    return scores, time.process_time() - t0


def main(argv=None) -> int:
    import pandas as pd
    import pyarrow.parquet as pq

    from pipeline.feature_config import load_sensor_sets
    from pipeline.splits import assign_splits, load_splits
    from pipeline.training import feature_columns, load_train_config

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--features", type=Path, default=REPO / "data/features/features.parquet")
    ap.add_argument("--set", default="paper_full", help="sensor set whose columns the booster gets")
    ap.add_argument("--splits", type=Path, default=None, help="splits config (default configs/splits.yaml)")
    ap.add_argument("--train-config", type=Path, default=None, help="train config (default configs/train.yaml)")
    ap.add_argument("--only-current-and", nargs="*", metavar="KEY=VALUE",
                    help="instead of the grid, compare the current setting with this one")
    args = ap.parse_args(argv)
    table = pd.read_parquet(args.features)
    feature_config = json.loads(pq.read_schema(args.features).metadata[b"adhesion"])["config"]
    cfg = load_splits(args.splits) if args.splits else load_splits()
    tc = load_train_config(args.train_config) if args.train_config else load_train_config()
    columns = feature_columns(table, tc)
    if args.set != "paper_full":
        columns = load_sensor_sets()[args.set].columns(columns, feature_config)
    gb = tc.gradient_boosting
    current = {"max_leaf_nodes": gb.max_leaf_nodes, "min_samples_leaf": gb.min_samples_leaf,
               "l2_regularization": gb.l2_regularization, "max_features": gb.max_features, "ordinal": gb.ordinal}
    if args.only_current_and is not None:
        other = dict(current, **{k: float(v) if "." in v else int(v) for k, v in (kv.split("=") for kv in args.only_current_and)})
        settings = [current, other]
    else:
        settings = [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]
    print(f"{args.features}: {len(table)} windows, set {args.set} ({len(columns)} columns), inner folds on the "
          f"training split; config now {current}")
    rows = []
    train = (assign_splits(table, cfg) == "train").to_numpy()  # once: the same rows for every setting
    for params in settings:
        scores, cpu_s = inner_folds(table, cfg, columns, params, gb, train)
        rows.append((min(scores), float(np.mean(scores)), params))
        mark = "  <- configs/train.yaml" if params == current else ""
        print(f"  {params}: inner worst {min(scores):.3f}, mean {np.mean(scores):.3f} over {len(scores)} folds "
              f"({cpu_s:.1f} CPU-s){mark}", flush=True)
    best = max(rows, key=lambda r: r[0])
    now = next((r for r in rows if r[2] == current), None)
    print(f"best by the worst inner fold: {best[2]} ({best[0]:.3f}"
          + (f"; the config's {now[0]:.3f}, {best[0] - now[0]:+.3f})" if now else ")"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
