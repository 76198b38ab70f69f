# Training (pipeline/stages/train.py, pipeline/training.py). The model family is named, never inferred.
random_state: 0
feature_prefixes: [sg_magnitude__, sg_phase__, sg_combined__, kbf_, creep_coeff_eff__, creep_ml_, rms__, band_power__,
                   rms_ratio__, band_power_ratio__]
extra_features: [speed_m_s, speed_ratio_to_reference]   # known on a real train
min_label_fraction: 0.8          # train only on windows whose majority level covers >= 80 % of the window
register: true                   # create a registry version of adhesion-classifier (the champion alias moves only via `adhesion promote`)
threshold:
  feature: sg_magnitude__bogie1_lateral_acc_m_s2   # the paper's S&G channel
gradient_boosting:
  # 150, not 300: on the default grid the bogie_acc model scored 0.795 / 0.663 (repeat / unseen track) with
  # 150 against 0.800 / 0.672 with 300 at half the fit time; every model and every unseen_family fold refit
  # pays it (issue 10's 5-minute budget)
  max_iter: 150
  learning_rate: 0.08
  # Chosen on the training split alone (bench/family_cv.py, docs/models.md "Tree size chosen by nested
  # family folds"): leave each damper, creep-law and spectrum family out of the TRAINING runs, fit on the
  # rest, score the left-out family's training runs; the worst of the 9 inner folds decides. Of 16 settings
  # (leaves 7/31, min_samples_leaf 20/200, l2 1/10, feature share 1/0.3) small trees with big leaves
  # transferred best: inner worst 0.425 against 0.353 for the 31 leaves / 20 samples used before.
  max_leaf_nodes: 7
  min_samples_leaf: 200
  l2_regularization: 1.0
  # ordinal: true (Frank & Hall 2001: one booster per level threshold, P(level > k); models/classifier.py)
  # won every one of the 16 pairs of the same inner folds (best 0.537 with l2 10 against 0.425 here), but on
  # the held-out splits the champion rule (worst split) rejects it: 0.437 against 0.450, with the pre-fixed
  # threshold's detection 0.35-0.62 against 0.59-0.77 (folds 0.569-0.722 against 0.521-0.660; docs/models.md
  # "Ordinal gradient boosting"). Off; `-S gradient_boosting.ordinal=true` (with calibration sigmoid) tries it.
  ordinal: false
  calibration: isotonic
  cv: 3                # calibration folds: three boosters, each calibrated (isotonic) on its held-out third of the
                       # runs, averaged. 1 (one booster on 2/3, calibrated on 1/3) costs a third of the fit (3.8 ->
                       # 1.5 CPU-s a fit) but measured worse on 2026-12-22: worst split 0.382 -> 0.311 (paper_full),
                       # 0.163 -> 0.086 (bogie_acc), 0.118 -> 0.102 (body_imu). Fine for a quick `dvc exp run -S`.
  n_threads: 1         # OpenMP spin-waiting made fits ~15x slower on the shared 2-core machine (docs/models.md)
# Per sensor set (configs/sensor_sets.yaml), the gradient_boosting keys that differ for its model. The same
# inner folds on each set's own columns: bogie_acc 0.128 -> 0.167 with the small trees (kept), body_imu
# 0.146 -> 0.135 (so it keeps the trees of before). Their inner folds do not take the ordinal model either:
# bogie_acc 0.110 with it (l2 10) against 0.167, body_imu 0.128 against 0.146 (`bench/family_cv.py --set S
# --only-current-and ...`).
gradient_boosting_by_set:
  body_imu: {max_leaf_nodes: 31, min_samples_leaf: 20}
cnn:
  max_epochs: 25
  batch_size: 128
  lr: 0.002
  patience: 4
  validation_fraction: 0.15
  n_threads: 1         # 2 torch threads ran at 0.29x the speed of 1 under load (docs/models.md)
# The out-of-distribution detector fitted beside every model (models/ood.py, docs/models.md).
ood:
  quantile: 0.99             # flag above the 99th percentile of held-out in-distribution windows (issue 10's example)
  validation_fraction: 0.2   # share of the training runs held out, whole, to set that threshold [assumed]
  holdout_by: run            # run: a held-out run is a training vehicle on another pass, the goal's "in
                             # distribution". vehicle was measured (bench/ood.py, docs/models.md): with 5-6
                             # training coaches a new coach of known families lies as far out as an unseen
                             # family, so its threshold flags neither
  consistency: true          # also flag KBF model mismatch (innovation statistics, features/kbf_consistency.py)
                             # where the set records the KBF channels
  cross_fit: true            # threshold: quantile of every held-out run's distances (group K-fold, k = 1 /
                             # validation_fraction = 5), not of one draw of 20 % of the runs
  aggregate: run             # the KBF part flags whole runs (a run is one vehicle on one pass): every window of a
                             # run whose windows' median distance exceeds the quantile of the held-out training
                             # runs' medians. window: each window against the window threshold. bench/ood.py
                             # (docs/models.md): friction fold 0.90 -> 1.00, hydraulic 0.19 -> 0.65 flagged; in
                             # distribution 0.01-0.02 -> 0.05-0.06 on those folds. median: [assumed]
  feature_aggregate: window  # the feature-space part per window. run was measured: unseen_vehicle 0.21 -> 0.48
                             # flagged, but in distribution up to 0.17 on the polach fold with both parts per run
