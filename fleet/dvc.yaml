# The fleet grid experiment (issue 10; docs/models.md "The fleet grid experiment"): the default pipeline's
# commands (../dvc.yaml) on configs/simulate_fleet.yaml (2,025 runs of 60 s, 27 vehicles + nominal, continuous
# speeds and irregularity scales) with configs/splits_fleet.yaml. Run from this folder, venv active:
#     cd fleet && dvc repro
# A separate pipeline, so the root `dvc repro` (defaults to ../dvc.yaml) never runs it. Paths are relative to
# this folder (DVC runs each stage here); config files named inside configs resolve from the repository root.
# Outs are not cached (cache: false): the grid is 4.4 GB of runs, 4.4 GB of dataset and 2.3 GB of features,
# all regenerable, that a cache copy would double. The configs are file deps, not params, so that the root
# `dvc params diff` / `dvc exp show` gain no fleet columns. The deps mirror ../dvc.yaml's (the stage imports,
# tests/test_architecture.py checks both files).
# Measured 2026-12-22 on the shared 2-core machine: 14 min 18 s wall, 1,149 CPU-s, load 1.7-4.4 (24 vehicles);
# 18 min 37 s, 1,520 CPU-s, load 0.1-3.4 with 27 vehicles and three creep laws; 19 min 15 s, 1,457 CPU-s,
# load 1.9-2.9 with 36 vehicles and four dampers (docs/models.md).
stages:
  simulate:
    cmd: adhesion simulate --config ../configs/simulate_fleet.yaml --out data/sim --unstable set-aside
    deps:
      - ../railsim
      - ../pipeline/stages/simulate.py
      - ../pipeline/sim_pool.py
      - ../pipeline/engines.py
      - ../pipeline/dask_probe.py
      - ../pipeline/storage.py
      - ../pipeline/config.py
      - ../configs/vehicles/mk3.yaml
      - ../configs/adhesion_levels.yaml
      - ../configs/sensors.yaml
      - ../configs/track.yaml
      - ../configs/variants.yaml
      - ../configs/simulate_fleet.yaml
      - ../configs/simulator.yaml
    outs:
      - data/sim:
          cache: false
  ingest:
    cmd: adhesion ingest data/sim --dataset data/dataset --source sim
    deps:
      - data/sim
      - ../pipeline/stages/ingest.py
      - ../pipeline/ingestion.py
      - ../pipeline/bandwidth.py
      - ../features/kbf_model.py
      - ../pipeline/dataset.py
      - ../pipeline/frames.py
      - ../pipeline/run_identity.py
      - ../pipeline/locks.py
      - ../pipeline/adapters
      - ../pipeline/storage.py
      - ../pipeline/config.py
      - ../pipeline/progress.py
      - ../railsim/params.py
      - ../configs/channels
      - ../configs/ingest.yaml
    outs:
      - data/dataset:
          cache: false
  features:
    cmd: >-
      adhesion features --dataset data/dataset --out data/features/features.parquet
      --raw-out data/features/raw_windows.npz
    deps:
      - data/dataset
      - ../features
      - ../railsim/params.py
      - ../railsim/contact.py
      - ../pipeline/stages/featurize.py
      - ../pipeline/feature_config.py
      - ../pipeline/feature_table.py
      - ../pipeline/kbf_features.py
      - ../pipeline/bandwidth.py
      - ../pipeline/references.py
      - ../pipeline/dataset.py
      - ../pipeline/frames.py
      - ../pipeline/engines.py
      - ../pipeline/dask_probe.py
      - ../pipeline/progress.py
      - ../pipeline/storage.py
      - ../pipeline/config.py
      - ../configs/vehicles/mk3.yaml
      - ../configs/sensors.yaml
      - ../configs/features.yaml
    outs:
      - data/features:
          cache: false
  train:
    cmd: >-
      adhesion train --keys threshold gradient_boosting cnn gradient_boosting-bogie_acc gradient_boosting-body_imu
      --features data/features/features.parquet --raw data/features/raw_windows.npz --out artifacts/models
      --splits ../configs/splits_fleet.yaml --config ../configs/train_fleet.yaml --no-mlflow
    deps:
      - data/features
      - ../models
      - ../features/kbf_model.py
      - ../pipeline/stages/train.py
      - ../pipeline/training.py
      - ../pipeline/feature_config.py
      - ../pipeline/references.py
      - ../pipeline/splits.py
      - ../pipeline/model_io.py
      - ../pipeline/estimator_state.py
      - ../pipeline/cnn_io.py
      - ../pipeline/tracking.py
      - ../pipeline/engines.py
      - ../pipeline/dask_probe.py
      - ../pipeline/dataset.py
      - ../pipeline/frames.py
      - ../pipeline/storage.py
      - ../pipeline/config.py
      - ../railsim/params.py
      - ../features/creep_ml.py
      - ../features/kbf.py
      - ../railsim/contact.py
      - ../configs/sensor_sets.yaml
      - ../configs/splits_fleet.yaml
      - ../configs/train.yaml
      - ../configs/train_fleet.yaml
    outs:
      - artifacts/models/threshold:
          cache: false
      - artifacts/models/gradient_boosting:
          cache: false
      - artifacts/models/cnn:
          cache: false
      - artifacts/models/gradient_boosting-bogie_acc:
          cache: false
      - artifacts/models/gradient_boosting-body_imu:
          cache: false
  evaluate:
    # --threshold-scope vehicle: validation here is whole vehicles (splits_fleet.yaml), so the threshold keeps
    # the false-alarm bound on each of them; pooled gave the unseen vehicles 17 % false alarms (docs/models.md)
    cmd: >-
      adhesion evaluate --features data/features/features.parquet --raw data/features/raw_windows.npz
      --models artifacts/models --metrics metrics/evaluate.json --summary metrics/summary --plots plots
      --table metrics/evaluate.md --config ../configs/evaluate.yaml --splits ../configs/splits_fleet.yaml
      --threshold-scope vehicle --train-config ../configs/train_fleet.yaml --no-mlflow
    deps:
      - data/features
      - artifacts/models/threshold
      - artifacts/models/gradient_boosting
      - artifacts/models/cnn
      - artifacts/models/gradient_boosting-bogie_acc
      - artifacts/models/gradient_boosting-body_imu
      - ../models
      - ../pipeline/stages/evaluate.py
      - ../pipeline/evaluation.py
      - ../pipeline/decision.py
      - ../pipeline/folds.py
      - ../pipeline/training.py
      - ../pipeline/feature_config.py
      - ../pipeline/references.py
      - ../features/kbf_model.py
      - ../configs/sensor_sets.yaml
      - ../pipeline/engines.py
      - ../pipeline/dask_probe.py
      - ../pipeline/report
      - ../pipeline/model_io.py
      - ../pipeline/cnn_io.py
      - ../pipeline/estimator_state.py
      - ../pipeline/splits.py
      - ../pipeline/tracking.py
      - ../pipeline/dataset.py
      - ../pipeline/frames.py
      - ../pipeline/storage.py
      - ../pipeline/config.py
      - ../railsim/params.py
      - ../features/creep_ml.py
      - ../features/kbf.py
      - ../railsim/contact.py
      - ../configs/splits_fleet.yaml
      - ../configs/evaluate.yaml
      - ../configs/train.yaml
      - ../configs/train_fleet.yaml
    # plain outs, not DVC metrics or plots: the root `dvc metrics show` stays the default grid's five rows
    # (`dvc metrics show fleet/metrics/summary/*.json` or metrics/evaluate.md here show these)
    outs:
      - metrics/evaluate.json:
          cache: false
      - metrics/evaluate.md:
          cache: false
      - metrics/summary:
          cache: false
      - plots:
          cache: false
