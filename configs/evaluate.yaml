# Evaluation (pipeline/stages/evaluate.py, pipeline/evaluation.py, pipeline/folds.py).
threshold_false_alarm_rate: 0.05  # the decision threshold on P(low) + P(very low): <= 5 % false alarms on the
                                  # validation dry/wet windows (issue 10 goal), fixed before any test split is scored
threshold_scope: pooled           # pooled: the bound on all validation dry/wet windows together; vehicle: on each
                                  # validation vehicle (the worst coach decides; pipeline/decision.py)
oracle_false_alarm_rate: 0.02     # the "oracle" detection: threshold picked on each split itself at <= 2 % (issue 5);
                                  # an upper bound, reported as low_adhesion_detection_oracle, never a result
sustained_windows: 3              # a step is detected at the first of this many consecutive low-adhesion windows
# model folders under --models: <family> for the paper_full set, <family>-<set> for the others (dvc.yaml train)
models: [threshold, gradient_boosting, cnn, gradient_boosting-bogie_acc, gradient_boosting-body_imu]
champion_metric: macro_f1_worst   # key of metrics/summary/<model>.json ranking the models (higher is better)
# unseen_family folds: one refit per fold and model (10 folds for the 3 + 2 + 5 families of issue 10).
# Fit times on the default grid (measured, README): quiet machine threshold 0.2 s, gradient_boosting 57 s,
# cnn 28 s (8864 windows); a fold trains on about 2/3 of them. Measured on the shared 2-core machine
# (load 4-9): 3 folds x 3 models added 418 s to evaluate (74 -> 492 s), each cnn fold also copies the raw
# windows (240 MB) to its worker. The cnn is off: 10 cnn folds would add several minutes to `dvc repro`.
fold_models: [threshold, gradient_boosting, gradient_boosting-bogie_acc]
fold_workers: 2                   # processes for the fold trainings (the machine has 2 cores)
train_config: configs/train.yaml  # the recipe the folds refit (the train stage's own)
