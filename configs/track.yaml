# Track lateral-alignment irregularity (DESIGN.md 3.6, 3.8); read into railsim.track.TrackSpec.
# Status tags: [design] value given in DESIGN.md; [assumed] our choice; [calibrated] set by the
# dynamics calibration (DESIGN 3.8), with its note.
interference: low           # [design] ERRI B176 low interference, A_a = 2.119e-7 m rad (high: 6.125e-7)
dx_m: 0.25                  # [assumed] grid step; resolves the 2 m shortest wavelength with 8 points
wavelength_min_m: 2.0       # [design] band of the realisation "about 2-150 m"
wavelength_max_m: 150.0     # [design]
amplitude_factor: 1.0       # [calibrated] the ONE factor DESIGN 3.8 allows (dry lateral creep force at
                            # irregularity scale 1.0); 1.0 = uncalibrated, the dynamics engineer sets it
degradation_fraction: 0.05  # [assumed] amplitude share of an independent realisation added between
                            # repeated passes over a section (track degradation); RMS kept constant
margin_m: 50.0              # [assumed] extra track beyond the run length and the 18.6 m wheelset offsets
