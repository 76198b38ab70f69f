# Section table for map-matching GNSS runs (pipeline/positions.py, docs/scoring.md).
# An example network with made-up coordinates: replace with the railway's own
# (a line is a polyline of [lat, lon] vertices in degrees, WGS84; a section is a
# chainage range of a line, in metres from the line's chainage_start_m at its first vertex).
lines:
  - line: ML
    chainage_start_m: 0.0
    polyline_lat_lon_deg: [[52.0000, -1.0000], [52.0000, -0.9853], [52.0040, -0.9700], [52.0130, -0.9600]]
  - line: BR
    chainage_start_m: 2000.0      # leaves ML at its chainage 2000 m
    polyline_lat_lon_deg: [[52.0000, -0.9706], [51.9990, -0.9600], [51.9970, -0.9450]]
sections:
  - {section: S01, line: ML, chainage_from_m: 0.0, chainage_to_m: 2000.0}
  - {section: S02, line: ML, chainage_from_m: 2000.0, chainage_to_m: 4500.0}
  - {section: B01, line: BR, chainage_from_m: 2000.0, chainage_to_m: 5000.0}
max_offset_m: 30.0     # a fix farther than this from every line is unmatched
noise_m: 5.0           # GNSS error (1 sigma of a fix's distance from its line) for the line choice
switch_nats: 20.0      # cost of a change of line: about 6 sigma of evidence needed to switch
max_jump_m: 50.0       # a change of line only where the two chainages agree this closely (a junction)
smooth_s: 5.0          # half-width of the local linear fit of chainage in time
