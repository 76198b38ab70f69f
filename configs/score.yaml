# Batch scoring (pipeline/stages/score.py, `adhesion score`). docs/scoring.md.
# Operator settings, not physics: none of these is *assumed* from the paper.
bin_length_m: 200.0          # length of a distance bin of sections.parquet along each section
# The current state of a bin (sections.parquet, docs/scoring.md): passes at most state_window_h
# old at --as-of (default: the latest dated run) count, each weighted 2**(-age_h / state_half_life_h);
# null for both gives the plain mean over every pass. timeline.parquet: one row per bin and period.
state_window_h: 6.0          # adhesion changes within hours (leaf fall, dew): the last 6 h are "now"
state_half_life_h: 2.0       # a pass 2 h old counts half as much as one just now
timeline_period_h: 24.0      # the per-day view (periods aligned to UTC midnight)
runs_per_partition: 8        # runs per work unit at most; peak memory ~ one partition per worker
samples_per_partition: 48000  # and run samples at most (8 min at 100 Hz; a longer run is a partition alone); null: no cap
engine: local                # local (process pool on this machine) | dask
n_workers: 2                 # local processes, or LocalCluster workers for --engine dask
scheduler_timeout_s: 10.0    # give up on an unreachable --scheduler after this long
features_config: configs/features.yaml      # relative to the repository root
vehicle_config: configs/vehicles/mk3.yaml   # relative to the repository root
sensors_config: configs/sensors.yaml        # sensor noise densities for the KBF's R (as `adhesion features --sensors`)
sections_table: null         # configs/sections.yaml: map-match runs with GNSS fixes and no section id (docs/scoring.md)
