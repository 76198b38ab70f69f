# The scenario grid of `adhesion simulate --config configs/simulate.yaml` (issue 2; docs/simulator.md).
# Every section gets a dry reference pass (pass_index 0) at each speed and scale, at the nominal
# speed over the section's track. Every later pass runs with a new noise seed, at a speed within
# +-speed_jitter of nominal, over the track degraded by degrade_fraction (a new degradation per pass).
# Training sections: condition runs as pass 1 and repeat passes (pass 2). Unseen sections:
# a reference pass and the condition passes (pass 1).
duration_s: 60.0
speeds_kmh: [100.0, 200.0]
irregularity_scales: [1.0, 0.5]
scenarios: [constant_dry, constant_wet, constant_low, constant_very_low, step_dry_to_very_low, varying]
step_at_s: 30.0                 # time of the dry -> very low step [s]
train_sections: [S01, S02, S03]
unseen_sections: [S04, S05]
repeat_passes: 1                # passes after pass 1 over the training sections
speed_jitter: 0.05              # passes >= 1: speed within +-5 %
degrade_fraction: 0.05          # passes >= 1: track degradation (railsim.track.degrade_alignment)
track_seed_base: 1000           # track seed of section S<k> = base + k
noise_seed_base: 50000          # noise seeds are base + a run counter
# Fleet variation (issue 10; docs/simulator.md "Fleet variation"). Every run, reference passes included,
# is driven by one vehicle drawn (fleet_seed, section) from mk3-000 (nominal) and mk3-001..036, the
# deterministic draws of configs/variants.yaml: vehicles 1-36 hold each yaw-damper x creep-law family
# combination three times (4 x 3 x 3), so a leave-one-family-out split trains on two dozen drawn
# vehicles, and unseen_vehicle holds out several vehicles, not one. The 212 runs are the same cells as
# with 9 vehicles (fewer runs per vehicle, about 5.7); docs/models.md has the numbers of 9, 27 and 36.
# A dry reference therefore mostly comes from another vehicle of the class than the runs compared with it.
fleet_size: 36                  # [assumed] 3 vehicles of every damper x creep combination, as simulate_fleet.yaml
include_nominal: true
variants: configs/variants.yaml
fleet_seed: 4242                # [assumed]
# Track spectrum of section S<k>: track_spectra[(k - 1) % 2]: S01, S03, S05 ERRI B176 low (the calibrated
# level), S02, S04 FRA class 6 (about 2x its RMS over 3-70 m): both families in training and unseen sections.
track_spectra: [b176_low, fra6]
# [issue 10] between the trained speeds and scales (the independent simulator's 160 km/h and 0.75): each
# training section once more at this cell, a dry reference pass and pass 1 of every scenario (21 runs). They
# only test (configs/splits.yaml interpolated_conditions bands), so the models train on what they did before.
interpolated_cells: [[160.0, 0.75]]
