# Track lateral-alignment irregularity (DESIGN.md 3.6, 3.8); read into railsim.track.TrackSpec.
# Status tags: [design] value given in DESIGN.md; [assumed] our choice; [calibrated] set by the
# dynamics calibration (DESIGN 3.8), with its note.
interference: low           # [design] ERRI B176 low interference, A_a = 2.119e-7 m rad (high: 6.125e-7); must match configs/simulator.yaml
dx_m: 0.25                  # [assumed] grid step; resolves the 2 m shortest wavelength with 8 points
wavelength_min_m: 2.0       # [design] band of the realisation "about 2-150 m"
wavelength_max_m: 150.0     # [design]
# The calibrated amplitude factor lives in configs/simulator.yaml (irregularity_amplitude_factor) and
# the degradation between passes in configs/simulate.yaml (degrade_fraction): one place each.
margin_m: 50.0              # [assumed] extra track beyond the run length and the 18.6 m wheelset offsets
