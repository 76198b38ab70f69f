# Training (pipeline/stages/train.py, pipeline/training.py). The model family is named, never inferred.
random_state: 0
feature_prefixes: [sg_magnitude__, sg_phase__, sg_combined__, kbf_, creep_coeff_eff__, rms__, band_power__, rms_ratio__,
                   band_power_ratio__]
extra_features: [speed_m_s, speed_ratio_to_reference]   # known on a real train
min_label_fraction: 0.8          # train only on windows whose majority level covers >= 80 % of the window
register: true                   # create a registry version of adhesion-classifier (the champion alias moves only via `adhesion promote`)
threshold:
  feature: sg_magnitude__bogie1_lateral_acc_m_s2   # the paper's S&G channel
gradient_boosting:
  max_iter: 300
  learning_rate: 0.08
  max_leaf_nodes: 31
  l2_regularization: 1.0
  calibration: isotonic
  n_threads: 1         # OpenMP spin-waiting made fits ~15x slower on the shared 2-core machine (docs/models.md)
# Per sensor set (configs/sensor_sets.yaml), the gradient_boosting keys that differ for its model.
# bogie_acc: 150 iterations halve its fit (20 against ~45 CPU-s) for macro-F1 0.795 / 0.663 on
# repeat / unseen track against 0.800 / 0.672 with 300 (measured on the default grid, issue 10).
gradient_boosting_by_set:
  bogie_acc: {max_iter: 150}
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
