# Ingest stage settings (pipeline/ingestion.py, IngestConfig). Ranges are SI per channel kind,
# picked by the column's unit suffix (_m_s2 acceleration, _rad_s angular_rate, ...).
chunk_rows: 200000              # rows per streamed chunk (memory stays flat as files grow)
lock_timeout_s: 600.0           # a second ingest into one dataset waits this long for the lock, then exits 75
normalise:
  target_rate_Hz: 100.0         # docs/contracts.md: every run at 100 Hz
  anti_alias_cutoff_Hz: 40.0    # same 40 Hz as the simulator's sensor filter (docs/design.md 3.7)
  taps_per_rate_ratio: 8.0      # FIR length ~ 8 x (input rate / 100 Hz) taps, odd
  rate_tolerance: 0.01          # an input within 1 % of 100 Hz is interpolated without filtering
  min_input_rate_Hz: 40.0       # inputs from here up to 100 Hz are upsampled band-limited (below: SampleRateError)
  bandwidth_fraction: 0.8       # usable bandwidth = min(anti_alias_cutoff_Hz, 0.8 x input Nyquist), catalogue bandwidth_Hz
  upsample_lobes: 4             # Lanczos order of the band-limited interpolation (8 input samples per output)
  max_gap_s: 0.1                # *assumed*: gaps up to 0.1 s are interpolated (flag_interpolated), longer ones are NaN + flag_gap
  max_record_gap_s: 600.0       # a clock jump longer than this rejects the file (TimeOrderError): memory stays bounded
  ranges:                       # *assumed* physical limits, generous: a value outside means a broken sensor or a unit error
    acceleration: {min: -100.0, max: 100.0}     # m/s2 (about +-10 g; the ETH MEMS is +-2 g)
    angular_rate: {min: -10.0, max: 10.0}       # rad/s (+-573 deg/s)
    velocity: {min: -100.0, max: 100.0}         # m/s (+-360 km/h)
    angle: {min: -1.0, max: 1.0}                # rad: lateral yaw angles stay far below 1 rad
    length: {min: -1.0, max: 1.0}               # m: lateral displacements (distance_m has its own limit)
    force: {min: -1.0e6, max: 1.0e6}            # N
    moment: {min: -1.0e6, max: 1.0e6}           # N m
  column_ranges:
    distance_m: {min: -1.0e7, max: 1.0e7}       # m
    speed_m_s: {min: -1.0, max: 100.0}          # m/s: 0-360 km/h, small negative for GNSS noise at standstill
    track_alignment_m: {min: -0.1, max: 0.1}    # m
    gnss_lat_deg: {min: -90.0, max: 90.0}
    gnss_lon_deg: {min: -180.0, max: 180.0}
