# Training on the fleet grid (fleet/dvc.yaml): configs/train.yaml with the keys below replaced. The ordinal
# gradient boosting (Frank & Hall 2001; models/classifier.py) for the paper_full model. The fleet's own training
# split chose it before any test window was read: nested family folds (bench/family_cv.py --features
# fleet/data/features/features.parquet --splits configs/splits_fleet.yaml --train-config configs/train_fleet.yaml
# --only-current-and ordinal=0 l2_regularization=1.0) worst 0.615 against 0.611 for the multi-class booster, mean
# 0.734 against 0.716 (12 folds), and on its validation vehicles the same detection at the fixed false-alarm
# bound (0.977 against 0.974). The whole 32-setting grid there, run afterwards, does not separate settings by the
# worst fold (0.57-0.63); its best, multi-class with feature share 0.3 (0.630), detects less on the validation
# vehicles (0.971), so it does not replace this (docs/models.md). On the default grid the validation windows
# disagree (detection 0.80 against 0.89 at 4.8 % false alarms), so configs/train.yaml keeps the multi-class
# booster there (docs/models.md "Ordinal gradient boosting"). Sigmoid calibration: isotonic maps each binary
# booster's top scores to one plateau, and the validation threshold could then only sit above the tie. bogie_acc
# and body_imu keep their multi-class boosters (their inner folds preferred them).
base: train.yaml
gradient_boosting:
  l2_regularization: 10.0
  ordinal: true
  calibration: sigmoid
gradient_boosting_by_set:
  bogie_acc: {l2_regularization: 1.0, ordinal: false, calibration: isotonic}
  body_imu: {max_leaf_nodes: 31, min_samples_leaf: 20, l2_regularization: 1.0, ordinal: false, calibration: isotonic}
