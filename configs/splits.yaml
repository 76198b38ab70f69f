# Leak-free evaluation splits (issues 5 and 10), by track section, pass, vehicle, conditions and model family
# (configs/simulate.yaml makes the sections and passes). pipeline/splits.py gives every run at most one split,
# from its own metadata only, with this precedence: misaligned > unseen_vehicle > unseen_track >
# interpolated_conditions > repeat_track > validation > train.
# train: the training passes over the training sections.
# validation: a hashed subset of the training runs (or vehicles), never trained on: the decision threshold is
#   fixed there before any test split is scored.
# repeat_track: later passes over the same sections (new sensor noise, speed within +-5 %, degraded track).
# unseen_track: sections never seen in training (their own dry reference pass is used as reference).
# unseen_vehicle: every run of a held-out vehicle (vehicle_id; runs without one, e.g. real logs, stay in).
# interpolated_conditions: training-section runs at a speed or irregularity scale strictly between the
#   trained values (open bands below); such runs never train.
# misaligned_<d>s: repeat passes featurised again with the reference delayed by d seconds.
# unseen_family:<axis>=<value>: a model refitted without that family (every value present on each axis),
#   tested on the family's windows of the test splits below (configs/evaluate.yaml says for which models).
train_sections: [S01, S02, S03]
train_passes: [0, 1]
repeat_passes: [2]
unseen_sections: [S04, S05]
validation:
  by: run            # run: hash of run_id. A fleet grid should use `vehicle` (a threshold fixed on vehicles
                     # the model never saw transfers to new vehicles); runs without vehicle_id fall back to run
  fraction: 0.15     # [assumed] about 15 % of the training runs
  seed: 13           # the draw must leave every unseen_family fold validation windows of every level (a fold
                     # fixes its threshold on the validation runs of the OTHER families). Chosen by that
                     # criterion alone, before any model was scored with it: the smallest seed whose draw on
                     # the default grid (69 training runs) holds at most 1.3 x 15 % of them and gives every
                     # fold >= 40 windows of each level. Seed 0 drew 5 runs, all on b176_low (that fold had no
                     # threshold; the hydraulic fold no wet window); seed 13 draws 11 runs (1,221 windows), both
                     # spectra, the three creep laws and three dampers (no viscous run: that fold fixes its threshold
                     # on the other families' anyway), the worst fold (friction) 47 / 102 / 275 / 131 windows by level.
                     # docs/models.md "The validation draw"
unseen_vehicle:
  vehicles: []       # named held-out vehicles (vehicle_id), in addition to the hashed fraction
  fraction: 0.2      # [assumed] about one vehicle in five of a fleet, drawn by hash of vehicle_id
  seed: 0
  never: [mk3-000]   # the nominal vehicle (the contract's nominal vehicle_id) always trains
interpolated_conditions:
  speed_bands_kmh: [[130, 180]]   # [assumed] between the default grid's 100 and 200 km/h; holds the issue's 160 km/h
  scale_bands: [[0.6, 0.9]]       # [assumed] between the default grid's 0.5 and 1.0; holds the issue's 0.75
unseen_family:
  axes: [damper_model, creep_model, track_spectrum]   # the model-structure families of configs/variants.yaml (issue 10)
  test_splits: [repeat_track, unseen_track, unseen_vehicle, interpolated_conditions]
