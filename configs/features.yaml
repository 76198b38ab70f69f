# Window feature table (pipeline/stages/featurize.py, `adhesion features`). docs/design.md 4.
window_s: 5.0            # the paper's 5 s moving window (sec. IV-A)
step_s: 0.5              # window stride: 0.5 s halves the time resolution of step detection (median delay 3.0 -> 2.5 s)
sample_rate_Hz: 100.0    # run files are 100 Hz (docs/design.md 3.7)
shared_lag: true         # one lag per window, found on the first sg channel, for every channel (the misalignment is the run's)
max_lag_s: 1.2           # cross-correlation search for the residual lag per window (covers the paper's 1 s delay, Fig. 7)
# S&G channels against the section's dry reference; each also low-passed at every lowpass_Hz
# (docs/design.md 4 "What to expect": below ~2 Hz the levels stay ordered).
# The table holds the union of every sensor set's columns (configs/sensor_sets.yaml); a run computes
# the columns its channels allow (NaN otherwise) and each set's model reads its own subset.
sg_channels:
  - bogie1_lateral_acc_m_s2      # the paper's S&G channel
  - bogie1_yaw_rate_rad_s
  - ws1_yaw_rate_rad_s
  - ws1_lateral_disp_m
  - bogie2_lateral_acc_m_s2      # bogie_acc: the rear bogie frame's accelerometer (instability monitoring)
  - body_lateral_acc_m_s2        # body_imu: a body-mounted IMU (the ETH logger, configs/channels/eth_modena.yaml)
  - body_yaw_rate_rad_s          # body_imu: its yaw-rate gyro
lowpass_Hz: [2.0]
# signal statistics (no reference needed)
stat_channels:
  - bogie1_lateral_acc_m_s2
  - bogie1_yaw_rate_rad_s
  - ws1_yaw_rate_rad_s
  - body_lateral_acc_m_s2
  - bogie2_lateral_acc_m_s2
  - body_yaw_rate_rad_s
# window RMS and band-power ratios [a, b] = a / b (both among stat_channels): a common gain of the vehicle,
# sensor or track cancels [assumed: our choice, not from the paper]
ratio_pairs:
  - [bogie1_lateral_acc_m_s2, bogie2_lateral_acc_m_s2]
band_halfwidth_Hz: 1.0   # band power around the bogie kinematic frequency V / Klingel wavelength
kbf_sensor_set: full     # full (paper eq. 11) | reduced (features/kbf_model.py REDUCED_MEASUREMENTS)
# filter (causal, the paper's real-time KBF) | smoother (fixed-interval RTS over the whole run: features are
# built offline). Same Q and R. Smoother on the S11 200 km/h runs (docs/features.md Table IV): M_FF S&G
# combined 0.093 dry / 3.14 very low against 0.116 / 4.13 with the filter.
kbf_estimator: smoother
# Process noise Q of the estimator, diagonal (18: y, dy, psi, dpsi of FF and FR; y, dy, psi, dpsi of the
# bogie; y, dy of the body; F_FF, F_FR, M_FF, M_FR) [state unit^2/s]. Empty = the paper's eq. 14.
# [assumed] tuned on measured (noisy) 200 km/h runs (docs/features.md): M_FF S&G combined 0.13 dry /
# 4.4 very low against 0.37 / 12.0 with the paper's Q and R on the same runs.
kbf_q_diag: [1.0e-14, 1.0e-8, 1.0e-14, 1.0e-8, 1.0e-14, 1.0e-8, 1.0e-14, 1.0e-8,
             1.0e-10, 1.0e+2, 1.0e-10, 1.0e+2, 1.0e-10, 1.0e+2,
             1.0e+8, 1.0e+8, 1.0e+8, 1.0e+8]
kbf_r_source: sensors    # paper (eq. 15) | sensors (R = N^2/2 from the noise densities of configs/sensors.yaml)
kbf_wheelsets: [1, 2]    # FF and FR of the front bogie (half-vehicle estimator)
# Per KBF wheelset the table holds kbf_F_rms, kbf_M_rms, creep_coeff_eff (eq. 4 on the full creepage, the nominal
# vehicle's conicity) and kbf_yaw_creep_coeff (eq. 4 on the yaw-rate creepage l dpsi / V alone: no conicity, no
# track alignment; features/transfer.py, docs/features.md "Features that transfer"). No setting: always built.
# The maximum-likelihood adhesion factor (features/creep_ml.py; docs/features.md "Maximum-likelihood adhesion
# factor"): per KBF wheelset a bank of steady-state Kalman filters of the wheelset + bogie + track model with
# the linear creep law at kappa x Kalker's coefficients, one filter per kappa of a log grid; the window's and the
# whole run's most likely kappa are the columns creep_ml_log_kappa__ws{k} and creep_ml_log_kappa_run__ws{k}.
creep_ml:
  kappa_min: 0.01          # [assumed] grid: Polach's (kA + kS)/2 is 0.04-0.70 over the four levels
  kappa_max: 3.0
  n_kappa: 16
  # white lateral / yaw acceleration intensity of the bogie [m^2/s^3], [rad^2/s^3]: null = the maximum-likelihood
  # value of each run's own bogie records on a log grid q_min..q_max (they range 1e-4..4e-3 over the default grid)
  bogie_lateral_q: null
  bogie_yaw_q: null
  q_min: 1.0e-7
  q_max: 1.0e-1
  n_q: 13
  track_scale: 0.7         # [assumed] alignment amplitude over ERRI B176 low interference: the ML value on the S11 runs
  noise_band_Hz: [30.0, 38.0]  # [assumed] the run's own noise floor: above the vehicle's motion, below the 40 Hz anti-alias cut
  skip_s: 1.0              # filter start transient left out [s]
# raw window channels for the CNN (current run, and the aligned reference beside each)
raw_channels:
  - bogie1_lateral_acc_m_s2
  - bogie1_yaw_rate_rad_s
  - ws1_yaw_rate_rad_s
raw_decimate: 2          # raw windows at 50 Hz: the bogie/wheelset modes of interest are below 10 Hz
remove_run_mean: true    # subtract each sensor channel's run mean first: gyro bias (~1 deg/s, configs/sensors.yaml) dwarfs wheelset yaw rates
# the paper's Fig. 7 check: features of the repeat passes again with the reference delayed by these times
misalignments_s: [0.1, 1.0]
misalign_passes: [2]
reference:
  max_speed_difference: 0.10   # relative; a dry reference must be within +-10 % of the run's speed
  same_irregularity_scale: true
