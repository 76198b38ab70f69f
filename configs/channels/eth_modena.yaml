# ETH-PBL / SADEL IMU + RTK-GNSS logger on the Trenitalia ETR103 (tests/data/eth-modena-imu-gnss).
# Sources are the decoded raw fields of pipeline/adapters/eth_logger.py (int16 counts, little-endian).
# Node SN1 sits on the cab floor on the train centre line, so its lateral accelerometer (Y) and
# yaw-rate gyro (Z) are body channels. The other axes are kept under descriptive names.
format: eth_imu_gnss
vehicle: ETR103
section: Modena-Formigine
description: "ETH-PBL Railway-Precise-Localization IMU (ST ASM330LHH) + u-blox ZED-F9P, about 1.8 kHz / 1 Hz"
time: {source: timestamp, unit: s}                    # RTC seconds since power-up (drifts ~1 % against GNSS)
speed: {source: gnss_ground_speed, unit: mm_s}        # NAV-PVT gSpeed [mm/s], 1 Hz, interpolated to 100 Hz
channels:
  - {source: acc_y, name: body_lateral_acc_m_s2, unit: mg, scale: 0.061}       # 0.061 mg/LSB at +-2 g (datasheet)
  - {source: gyro_z, name: body_yaw_rate_rad_s, unit: mdps, scale: 4.375}      # 4.375 mdps/LSB at +-125 dps
  - {source: acc_x, name: body_longitudinal_acc_m_s2, unit: mg, scale: 0.061}
  - {source: acc_z, name: body_vertical_acc_m_s2, unit: mg, scale: 0.061}
  - {source: gyro_x, name: body_roll_rate_rad_s, unit: mdps, scale: 4.375}
  - {source: gyro_y, name: body_pitch_rate_rad_s, unit: mdps, scale: 4.375}
