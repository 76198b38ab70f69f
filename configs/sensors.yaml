# Sensor noise models by kind (docs/design.md 3.7); read into railsim.sensors.SensorSuite.
# SI units throughout: noise_density [unit/sqrt(Hz)] (one-sided white), bias_std [unit] (constant
# bias per run, drawn from N(0, bias_std^2)), quantisation [unit] (0 = none).
# Source [modena]: shared/realdata/eth-modena-imu-gnss README, ST ASM330LHH MEMS IMU on an ETR103
# train at standstill, ~1776 Hz (~888 Hz bandwidth): gyro white noise ~0.2 deg/s RMS, bias 0.5-2 deg/s;
# acc noise 0.02-0.05 m/s^2 RMS. As densities: 0.2/sqrt(888) = 0.007 deg/s/sqrt(Hz), 0.03/sqrt(888) =
# 0.001 m/s^2/sqrt(Hz). After the 40 Hz anti-alias filter: ~0.045 deg/s and ~0.0064 m/s^2 RMS.
# Use floats with a dot and a signed exponent (1.0e-3): PyYAML reads "1e-3" as a string.
acc:                          # [m/s^2] bogie-frame and body lateral accelerometers
  noise_density: 1.0e-3       # [modena] 0.001 m/s^2/sqrt(Hz)
  bias_std: 2.0e-2            # [assumed] residual after a standstill zero calibration; the raw
                              # [modena] means (-0.3..0.06 m/s^2) include mounting tilt
  quantisation: 5.98e-4       # [modena] ASM330LHH at +-2 g: 0.061 mg/LSB
gyro:                         # [rad/s] bogie and wheelset yaw-rate gyros
  noise_density: 1.2217e-4    # [modena] 0.007 deg/s/sqrt(Hz)
  bias_std: 2.1817e-2         # [modena] 1.25 deg/s: |bias| averages ~1 deg/s (observed 0.5-2 deg/s)
  quantisation: 7.636e-5      # [modena] ASM330LHH at +-125 dps: 4.375 mdps/LSB
disp:                         # [m] wheelset/bogie/body lateral displacement transducers
  noise_density: 1.0e-5       # [assumed] LVDT/laser class: 0.06 mm RMS at 40 Hz
  bias_std: 2.0e-4            # [assumed] 0.2 mm zero offset
  quantisation: 0.0
vel:                          # [m/s] lateral velocity (derived/transducer)
  noise_density: 1.0e-4       # [assumed] 0.6 mm/s RMS at 40 Hz
  bias_std: 1.0e-4            # [assumed]
  quantisation: 0.0
yaw:                          # [rad] yaw angle (wheelset/bogie against the frame/track)
  noise_density: 1.0e-5       # [assumed] 0.06 mrad RMS at 40 Hz
  bias_std: 1.0e-4            # [assumed] 0.1 mrad mounting offset
  quantisation: 0.0
