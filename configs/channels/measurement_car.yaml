# Worked example 1 (docs/ingest.md): a track-measurement car's running-dynamics CSV export.
# Two preamble lines before the header, a UTF-8 BOM, quoted headers, one row every 0.25 m
# (no time column: time comes from the speed profile), chainage as km+m text, latitude as
# "60.97612362° N" text, a stray ';' after some values, missing values as the text NaN.
format: table
vehicle: measurement-car            # overridden by the preamble's "Vehicle" field when present
skip_rows: 2                        # or header_regex: '^"Chainage"'
preamble:
  date: {regex: '"Running Date","([^"]+)"', format: "%d/%m/%Y %I:%M:%S %p"}   # "24/10/2022 1:35:38 PM"
  section: {regex: '"Line","([^"]+)"'}
  vehicle: {regex: '"Vehicle","([^"]+)"'}
distance: {source: Chainage, unit: m, format: chainage}   # 130+0663.25 -> 130663.25 m
speed: {source: "Speed [km/h]", unit: km_h}
value_strip: ";"
channels:
  - {source: "Lateral acc [m/s2]", name: body_lateral_acc_m_s2, unit: m_s2}
  - {source: "Vertical acc [m/s2]", name: body_vertical_acc_m_s2, unit: m_s2}
  - {source: Latitude, name: gnss_lat_deg, unit: deg, format: coordinate}
  - {source: Longitude, name: gnss_lon_deg, unit: deg, format: coordinate}
