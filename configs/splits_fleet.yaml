# Leak-free evaluation splits for the fleet grid (configs/simulate_fleet.yaml; issue 10). Same keys and
# precedence as configs/splits.yaml (pipeline/splits.py): misaligned > unseen_vehicle > unseen_track >
# interpolated_conditions > repeat_track > validation > train. Pass it with --splits to `adhesion train` and
# `adhesion evaluate` (docs/models.md, "The fleet grid experiment"; fleet/dvc.yaml).
# Runs per split of the 2,025 (the grid's specs, 36 drawn vehicles + nominal): train 258, validation 96,
# repeat_track 601, interpolated_conditions 334, unseen_track 232, unseen_vehicle 504; 20 vehicles train,
# 8 validate, 9 are unseen (27 drawn vehicles, before the blowoff damper: 264 / 78 / 606 / 340 / 224 / 513
# runs; 16, 5 and 7 vehicles).
train_sections: [S01, S02, S03, S04, S05, S09, S10, S11, S12, S13]   # simulate_fleet.yaml train_sections
train_passes: [0, 1]                 # 0: the dry reference pass, 1: the condition pass
repeat_passes: [2, 3]                # simulate_fleet.yaml repeat_passes: 2 -> passes 2 and 3 (later days)
unseen_sections: [S06, S07, S08, S14, S15]                           # simulate_fleet.yaml unseen_sections
validation:
  by: vehicle        # whole vehicles (splits.yaml's advice for a fleet): the decision threshold is fixed on
                     # coaches the model never saw, as it will be on a new one
  fraction: 0.15     # [assumed] draws 8 of the 36 + nominal (mk3-010, -011, -015, -020, -025, -030, -031, -032):
                     # every damper and every creep law, so each unseen_family fold keeps validation vehicles of
                     # the other families
  seed: 0
unseen_vehicle:
  vehicles: []
  fraction: 0.2      # [assumed] draws 9 vehicles (mk3-006, -009, -013, -016, -017, -019, -024, -028, -033):
                     # 4 friction, 3 blowoff, 1 hydraulic, 1 viscous damper; 3 of each creep law
  seed: 0
  never: [mk3-000]   # the nominal vehicle always trains
interpolated_conditions:
  # The fleet's speeds and scales are continuous (60-220 km/h, 0.3-1.3, capped per spectrum by
  # simulate_fleet.yaml spectrum_limits), so a held-out band is interpolation wherever trained runs lie on
  # both sides of it. Bands are open intervals; runs in them never train (passes 0-3 of the training sections).
  speed_bands_kmh: [[140, 170]]   # [assumed] the middle of 60-220 km/h, 30 km/h wide (the default grid's gap is
                                  # 100 km/h): inside the speed caps of fra6 (177), b176_low and b176_high (220);
                                  # fra4 (cap 129) has no run there, fra5 (cap 145) only its top 5 km/h
  scale_bands: [[0.6, 0.7]]       # [assumed] trained scales on both sides for fra5 (cap 0.8), fra6 (0.86) and the
                                  # b176 spectra (1.3); fra4 (cap 0.34) has none. 0.6-0.75 would hold out 133 of the
                                  # 630 training-pass runs against 105, and leave 249 training runs against 264
# The speed breakdowns round to the nearest 50 km/h, the scale ones to 0.25 (pipeline/splits.py): on this grid
# repeat passes of 220 km/h cells jittered to 225-231 km/h made @250kmh breakdowns of 1-2 runs (111-222
# windows) that decided every model's worst split (bogie_acc 0.000 on one run). The smallest real breakdown
# holds 7 runs (unseen_family:track_spectrum=b176_low@scale0.25); the default grid's smallest 13.
breakdown_min_runs: 5   # [assumed] fewer runs is an anecdote, not a split (their windows stay in the split)
unseen_family:
  axes: [damper_model, creep_model, track_spectrum]   # the model-structure families of configs/variants.yaml
  test_splits: [repeat_track, unseen_track, unseen_vehicle, interpolated_conditions]
