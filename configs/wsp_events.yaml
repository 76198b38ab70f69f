# Labels from the fleet's wheel-slide-protection (WSP) braking telemetry (pipeline/wsp_events.py,
# `adhesion wsp-events`, docs/scoring.md). During WSP activity the wheel slides: the braking demand
# exceeds the available adhesion, so the highest adhesion an axle used during the episode is an
# estimate of what the rail offered (a lower bound: the demand may have been lower still).
#
# Bands of that utilised adhesion [-] -> level. [assumed] Band edges in the spirit of the RHAM/RSSB
# categories (>= 0.15 excellent ... < 0.03 extreme), folded to our four levels; GB braking is
# designed around ~0.09, hence the wet/low edge. Consistency check against configs/adhesion_levels.yaml:
# the low level's mu0 0.072 lies in [0.05, 0.09) and very low's 0.038 below 0.05. Replace with the
# railway's own bands where it has them.
bands:                 # lower edge of each level's band, best first; below the last edge: very_low
  dry: 0.15
  wet: 0.09
  low: 0.05
episode_gap_s: 2.0     # WSP-inactive time that ends an episode
min_event_length_m: 200.0  # an episode shorter than this along the track is widened to it, centred
