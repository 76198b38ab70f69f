# The large fleet grid (issue 10): `adhesion simulate --config configs/simulate_fleet.yaml --out data/sim_fleet`
# (or `dvc exp run -S` onto a copy of the simulate stage). Same keys and pass semantics as
# configs/simulate.yaml (pass 0 dry reference, 1 condition, 2.. repeat passes on later days), but
# 36 mk3 vehicles (every damper x creep combination three times), every track spectrum family, and
# continuous speeds and irregularity scales instead of two values of each.
# Runs: 15 sections x 9 cells x (1 reference + 6 scenarios) + 10 training sections x 2 repeats x 9 cells x 6
# = 945 + 1,080 = 2,025 runs of 60 s.
duration_s: 60.0
speeds_kmh: [100.0, 200.0]      # unused with speed_range_kmh (kept for the schema)
irregularity_scales: [1.0]      # unused with scale_range
scenarios: [constant_dry, constant_wet, constant_low, constant_very_low, step_dry_to_very_low, varying]
step_at_s: 30.0
train_sections: [S01, S02, S03, S04, S05, S09, S10, S11, S12, S13]
unseen_sections: [S06, S07, S08, S14, S15]
repeat_passes: 2
speed_jitter: 0.05
degrade_fraction: 0.05
track_seed_base: 1000
noise_seed_base: 50000
fleet_size: 36                  # [assumed] a small fleet: 3 vehicles of each of the 12 damper x creep combinations
include_nominal: true
variants: configs/variants.yaml
fleet_seed: 4243
# S<k> takes track_spectra[(k - 1) % 5]: every family on both training and unseen sections
track_spectra: [b176_low, b176_high, fra4, fra5, fra6]
speed_range_kmh: [60.0, 220.0]  # [issue] continuous speed
scale_range: [0.3, 1.3]         # [issue] continuous irregularity scale
cells_per_section: 9            # (speed, scale) cells drawn per section: 2,025 runs in all
# Per-spectrum limits of the continuous cells, [max speed km/h, max irregularity scale]:
# speed: the FRA passenger-train limit of the track class (49 CFR 213.9: class 4 80 mph, class 5 90 mph,
# class 6 110 mph); scale: where the plan-view model (no flange contact) keeps the wheelset within 16 mm of
# the track (its abort limit is 20 mm), measured 2026-12-22 over this grid's 2,025 runs with the limit
# lifted: the largest peak |y_w1 - y_t| per unit scale was fra4 46 mm, fra5 20, fra6 18.5, b176_high 16,
# b176_low 9.4 (low-conicity fleet vehicles lag the long alignment waves most); the earlier fra4 cap of
# 0.9 (checked on the nominal coach) let fra4 runs reach 35.5 mm (fra5 8 runs and fra6 1 over 20 mm at
# their old caps of 1.3), and the whole grid abort at the first.
spectrum_limits:
  fra4: [129.0, 0.34]
  fra5: [145.0, 0.8]
  fra6: [177.0, 0.86]
