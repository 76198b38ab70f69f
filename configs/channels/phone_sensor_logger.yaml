# Worked example 2 (docs/ingest.md): a passenger phone's Sensor Logger recording folder
# (one folder per recording; Accelerometer.csv, Gyroscope.csv, Location.csv, ... each with
# `time` in epoch ns, `seconds_elapsed` and columns z, y, x; Location.csv at ~1 Hz, speed < 0
# = invalid). The phone lies in a bag: its axes are rotated into vehicle axes automatically.
format: recording
vehicle: phone-01
path_fields:
  date: {regex: '/(\d{4}-\d{2}-\d{2})_\d{2}-\d{2}-\d{2}$'}   # the folder name 2026-12-01_08-00-00 (local date)
orientation: {auto: true}          # gravity from the mean, longitudinal from traction and braking
recording:
  files:                           # the first fast file is the run's clock: list the fastest first
    - file: Gyroscope.csv
      time: {source: time, unit: ns, epoch: true}
      channels:
        - {source: x, name: sensor_gyro_x_rad_s, unit: rad_s}
        - {source: y, name: sensor_gyro_y_rad_s, unit: rad_s}
        - {source: z, name: sensor_gyro_z_rad_s, unit: rad_s}
    - file: TotalAcceleration.csv  # with gravity (auto orientation needs it); Accelerometer.csv has none
      time: {source: time, unit: ns, epoch: true}
      channels:
        - {source: x, name: sensor_acc_x_m_s2, unit: m_s2}
        - {source: y, name: sensor_acc_y_m_s2, unit: m_s2}
        - {source: z, name: sensor_acc_z_m_s2, unit: m_s2}
    - file: Location.csv
      slow: true
      time: {source: time, unit: ns, epoch: true}
      speed: {source: speed, unit: m_s}
      channels:
        - {source: latitude, name: gnss_lat_deg, unit: deg}
        - {source: longitude, name: gnss_lon_deg, unit: deg}
  ignore: [Metadata.csv, Annotation.csv, Accelerometer.csv, Gravity.csv, "*.json"]
