# Track lateral-alignment irregularity (ERRI B176, 1993); read into railsim.track.TrackSpec. The one
# owner of the spectrum level and the amplitude factor. Status tags: [design] the project's design
# value (docs/simulator.md); [assumed] our choice; [calibrated] set by the dynamics calibration.
interference: low           # [design] ERRI B176 low interference, A_a = 2.119e-7 m rad (high: 6.125e-7)
dx_m: 0.25                  # [assumed] grid step; resolves the 2 m shortest wavelength with 8 points
wavelength_min_m: 2.0       # [design] band of the realisation "about 2-150 m"
wavelength_max_m: 150.0     # [design]
# [calibrated] the ONE amplitude factor: multiplies the ERRI B176 low-interference alignment
# (2-150 m) at irregularity scale 1.0 so that the dry leading-wheelset lateral creep force RMS at
# 200 km/h matches the paper's 1340 N (sec. II-C). The other five paper numbers (very low force,
# both moments, gravitational force) are the check (docs/simulator.md, RMS table).
amplitude_factor: 1.028     # dry ws1 Fc RMS 1303.5 N at factor 1.0 (S01-S04, 60 s, 200 km/h) -> 1340 N
# The degradation between passes is in configs/simulate.yaml (degrade_fraction).
margin_m: 50.0              # [assumed] extra track beyond the run length and the 18.6 m wheelset offsets
