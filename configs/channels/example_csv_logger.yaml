# Example channel map for a generic CSV/Parquet/MAT logger (format: table picks the reader by extension).
# Column "t" in milliseconds, speed in km/h, one bogie accelerometer in g, a yaw-rate gyro in deg/s.
format: table
vehicle: mk3-42107
section: S01
description: "example bogie logger: 500 Hz, header row, comma separated"
time: {source: t, unit: ms}
speed: {source: v_kmh, unit: km_h}
label_column: adhesion          # optional: known adhesion (dry/wet/low/very_low or 0-3); blank = unknown
date_regex: '(\d{4})-?(\d{2})-?(\d{2})'   # partition date from the file name, e.g. run_2026-12-01.csv
channels:
  - {source: acc_bogie1_y, name: bogie1_lateral_acc_m_s2, unit: g}
  - {source: gyro_bogie1_z, name: bogie1_yaw_rate_rad_s, unit: deg_s}
