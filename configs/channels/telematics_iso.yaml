# Worked example 3 (docs/ingest.md): a generic telematics CSV with ISO 8601 timestamps
# (with or without a zone: naive ones are in `timezone`), semicolon separated, 50 Hz.
format: table
vehicle: unit-4711
csv_delimiter: ";"
path_fields:
  section: {regex: '/line-([A-Za-z0-9]+)/'}     # .../line-S12/2026-12-01.csv -> section S12
time: {source: timestamp, unit: s, format: iso, timezone: Europe/Zurich}
speed: {source: speed_kmh, unit: km_h}
channels:
  - {source: acc_lat_g, name: body_lateral_acc_m_s2, unit: g}
  - {source: yaw_rate_dps, name: body_yaw_rate_rad_s, unit: deg_s}
