# Sensor sets (issue 10 item 3): the run channels a fleet's logger records. A model is trained per set on
# the feature columns computable from its channels alone (pipeline.feature_config.column_channels), and
# `adhesion score` picks the model of the richest set (the first in this file) that the runs' channels
# cover. The feature table (configs/features.yaml) holds the union of every set's columns.
sets:
  paper_full:
    description: >-
      The channels every model used before sensor sets: the paper's S&G channels (bogie and wheelset 1),
      the body accelerometer, and the paper's full KBF measurement set (eq. 11; wheelset lateral
      displacements and yaw angles, which no fleet logger we know of records).
    channels: [speed_m_s, bogie1_lateral_acc_m_s2, bogie1_yaw_rate_rad_s, body_lateral_acc_m_s2,
               ws1_lateral_disp_m, ws1_lateral_vel_m_s, ws1_yaw_rad, ws1_yaw_rate_rad_s,
               ws2_lateral_disp_m, ws2_lateral_vel_m_s, ws2_yaw_rad, ws2_yaw_rate_rad_s,
               bogie1_lateral_disp_m, bogie1_lateral_vel_m_s, bogie1_yaw_rad,
               body_lateral_disp_m, body_lateral_vel_m_s]
    # the columns of the models before sensor sets: the body accelerometer's S&G (added for body_imu) stays
    # out, which keeps these models, their metrics and their fit time as they were
    exclude_columns: [sg_magnitude__body_, sg_phase__body_, sg_combined__body_]
  bogie_acc:
    description: >-
      Lateral accelerometers on both bogie frames plus speed: the instability-monitoring sensors of
      high-speed fleets (EN 14363 / UIC 515 bogie-frame lateral acceleration), and the paper's own S&G
      input (sec. IV-A: bogie lateral acceleration against a dry reference).
    channels: [speed_m_s, bogie1_lateral_acc_m_s2, bogie2_lateral_acc_m_s2]
  body_imu:
    description: >-
      A body-mounted IMU with GNSS speed: body lateral acceleration and yaw rate (the ETH-PBL logger
      on the ETR103, configs/channels/eth_modena.yaml; tests/data/eth-modena-imu-gnss).
    channels: [speed_m_s, body_lateral_acc_m_s2, body_yaw_rate_rad_s]
