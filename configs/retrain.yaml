# Scheduled retraining (pipeline/stages/retrain.py, `adhesion retrain`). docs/scoring.md.
model: cnn                      # challenger family: threshold | gradient_boosting | cnn (cnn: best on the default grid, README)
benchmark_split: repeat_track   # the split of a per-split metric (e.g. metric: macro_f1); unused by macro_f1_worst
metric: macro_f1_worst          # the worst split's macro-F1 over every split of the same table (issue 10); or a per-split
                                # key of evaluate.json (macro_f1, accuracy) on benchmark_split. Higher is better
margin: 0.01                    # promote unless challenger < champion - margin (operator policy, not physics)
train_config: configs/train.yaml
splits_config: configs/splits.yaml
evaluate_config: configs/evaluate.yaml
features_config: configs/features.yaml
vehicle_config: configs/vehicles/mk3.yaml
sensors_config: configs/sensors.yaml
ingest_config: configs/ingest.yaml
