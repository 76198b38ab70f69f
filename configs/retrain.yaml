# Scheduled retraining (pipeline/stages/retrain.py, `adhesion retrain`). docs/scoring.md.
model: cnn                      # challenger family: threshold | gradient_boosting | cnn (cnn: best on the default grid, README)
benchmark_split: repeat_track   # the fixed benchmark split of configs/splits.yaml both models are scored on
metric: macro_f1                # higher is better
margin: 0.01                    # promote unless challenger < champion - margin (operator policy, not physics)
train_config: configs/train.yaml
splits_config: configs/splits.yaml
evaluate_config: configs/evaluate.yaml
features_config: configs/features.yaml
vehicle_config: configs/vehicles/mk3.yaml
sensors_config: configs/sensors.yaml
ingest_config: configs/ingest.yaml
