# Batch scoring (pipeline/stages/score.py, `adhesion score`). docs/scoring.md.
# Operator settings, not physics: none of these is *assumed* from the paper.
bin_length_m: 200.0          # length of a distance bin of sections.parquet along each section
runs_per_partition: 4        # runs per work unit; peak memory ~ one partition per worker
engine: local                # local (process pool on this machine) | dask
n_workers: 2                 # local processes, or LocalCluster workers for --engine dask
scheduler_timeout_s: 10.0    # give up on an unreachable --scheduler after this long
features_config: configs/features.yaml      # relative to the repository root
vehicle_config: configs/vehicles/mk3.yaml   # relative to the repository root
sensors_config: configs/sensors.yaml        # sensor noise densities for the KBF's R (as `adhesion features --sensors`)
