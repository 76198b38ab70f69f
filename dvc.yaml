# The pipeline: simulate -> ingest -> features -> train (five models: three families on paper_full, gradient boosting on
# bogie_acc and body_imu) -> evaluate.
# Every stage lists the project modules it imports (tests/test_architecture.py
# checks this against the import graph) and the config keys it reads, so
# `dvc repro` reruns exactly what a change touches. MLflow stores (mlflow.db,
# mlruns/) are never outs: each train stage writes the MLflow run id and
# registry version into its model folder's mlflow.json instead.
stages:
  simulate:
    cmd: adhesion simulate --config configs/simulate.yaml --out data/sim
    deps:
      - railsim
      - pipeline/stages/simulate.py
      - pipeline/sim_pool.py
      - pipeline/engines.py
      - pipeline/dask_probe.py
      - pipeline/storage.py
      - pipeline/config.py
      - configs/vehicles/mk3.yaml
      - configs/adhesion_levels.yaml
      - configs/sensors.yaml
      - configs/track.yaml
      - configs/variants.yaml
    params:
      - configs/simulate.yaml:
      - configs/simulator.yaml:
    outs:
      - data/sim
  ingest:
    cmd: adhesion ingest data/sim --dataset data/dataset --source sim
    deps:
      - data/sim
      - pipeline/stages/ingest.py
      - pipeline/ingestion.py
      - pipeline/bandwidth.py
      - features/kbf_model.py
      - pipeline/dataset.py
      - pipeline/frames.py
      - pipeline/run_identity.py
      - pipeline/locks.py
      - pipeline/adapters
      - pipeline/storage.py
      - pipeline/config.py
      - pipeline/progress.py
      - railsim/params.py
      - configs/channels
    params:
      - configs/ingest.yaml:
    outs:
      - data/dataset
  features:
    cmd: >-
      adhesion features --dataset data/dataset --out data/features/features.parquet
      --raw-out data/features/raw_windows.npz
    deps:
      - data/dataset
      - features
      - railsim/params.py
      - railsim/contact.py
      - pipeline/stages/featurize.py
      - pipeline/feature_config.py
      - pipeline/feature_table.py
      - pipeline/kbf_features.py
      - pipeline/bandwidth.py
      - pipeline/references.py
      - pipeline/dataset.py
      - pipeline/frames.py
      - pipeline/engines.py
      - pipeline/dask_probe.py
      - pipeline/progress.py
      - pipeline/storage.py
      - pipeline/config.py
      - configs/vehicles/mk3.yaml
      - configs/sensors.yaml
    params:
      - configs/features.yaml:
    outs:
      - data/features
  # One model per family and sensor set (configs/sensor_sets.yaml), all in one stage: `adhesion train --keys`
  # fits them on a process pool, one per core, the costliest first (dvc runs stages one after the other, so
  # one single-threaded stage per model left the second core idle for the whole 3 min 15 s of training).
  # Folder names: <family> for the paper_full set, <family>-<set> for the others. A change to any key of
  # configs/train.yaml retrains all five (about 1.5 min on 2 cores), not only the model it concerns.
  train:
    cmd: >-
      adhesion train --keys threshold gradient_boosting cnn gradient_boosting-bogie_acc gradient_boosting-body_imu
      --features data/features/features.parquet --raw data/features/raw_windows.npz --out artifacts/models
    deps:
      - data/features
      - models
      - features/kbf_model.py
      - pipeline/stages/train.py
      - pipeline/training.py
      - pipeline/feature_config.py
      - pipeline/references.py
      - pipeline/splits.py
      - pipeline/model_io.py
      - pipeline/estimator_state.py
      - pipeline/cnn_io.py
      - pipeline/tracking.py
      - pipeline/engines.py
      - pipeline/dask_probe.py
      - pipeline/dataset.py
      - pipeline/frames.py
      - pipeline/storage.py
      - pipeline/config.py
      - railsim/params.py
      - features/creep_ml.py
      - features/kbf.py
      - railsim/contact.py
      - configs/sensor_sets.yaml
    params:
      - configs/splits.yaml:
      - configs/train.yaml:
    outs:
      - artifacts/models/threshold
      - artifacts/models/gradient_boosting
      - artifacts/models/cnn
      - artifacts/models/gradient_boosting-bogie_acc
      - artifacts/models/gradient_boosting-body_imu
  evaluate:
    cmd: >-
      adhesion evaluate --features data/features/features.parquet --raw data/features/raw_windows.npz
      --models artifacts/models --metrics metrics/evaluate.json --summary metrics/summary --plots plots
      --table metrics/evaluate.md
    deps:
      - data/features
      - artifacts/models/threshold
      - artifacts/models/gradient_boosting
      - artifacts/models/cnn
      - artifacts/models/gradient_boosting-bogie_acc
      - artifacts/models/gradient_boosting-body_imu
      - models
      - pipeline/stages/evaluate.py
      - pipeline/evaluation.py
      - pipeline/decision.py
      - pipeline/folds.py
      - pipeline/training.py
      - pipeline/feature_config.py
      - pipeline/references.py
      - features/kbf_model.py
      - configs/sensor_sets.yaml
      - pipeline/engines.py
      - pipeline/dask_probe.py
      - pipeline/report
      - pipeline/model_io.py
      - pipeline/cnn_io.py
      - pipeline/estimator_state.py
      - pipeline/splits.py
      - pipeline/tracking.py
      - pipeline/dataset.py
      - pipeline/frames.py
      - pipeline/storage.py
      - pipeline/config.py
      - railsim/params.py
      - features/creep_ml.py
      - features/kbf.py
      - railsim/contact.py
    params:
      - configs/splits.yaml:
      - configs/evaluate.yaml:
      # the recipe the unseen_family folds refit (configs/evaluate.yaml train_config)
      - configs/train.yaml:
    # The DVC metrics are the short summary, one file (one row of `dvc metrics show`) per
    # model with a few numbers; the detail is a plain out that DVC does not flatten.
    metrics:
      - metrics/summary/threshold.json:
          cache: false
      - metrics/summary/gradient_boosting.json:
          cache: false
      - metrics/summary/cnn.json:
          cache: false
      - metrics/summary/gradient_boosting-bogie_acc.json:
          cache: false
      - metrics/summary/gradient_boosting-body_imu.json:
          cache: false
    outs:
      - metrics/evaluate.json:
          cache: false
      - metrics/evaluate.md:
          cache: false
    plots:
      - plots/confusion_gradient_boosting.png:
          cache: false
      - plots/confusion_threshold.png:
          cache: false
      - plots/confusion_cnn.png:
          cache: false
      - plots/confusion_gradient_boosting-bogie_acc.png:
          cache: false
      - plots/confusion_gradient_boosting-body_imu.png:
          cache: false
      - plots/sg_magnitude_thresholds.png:
          cache: false
      - plots/detection_delay.png:
          cache: false
