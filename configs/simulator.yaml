# Simulator numerics and sensor placement (railsim.simulator.SimulatorSettings).
step_s: 0.001                 # RK4 step [s]: 1 kHz, primary bush modes near 28 Hz (DESIGN 3.7)
output_rate_Hz: 100.0         # run-file sample rate [Hz] (paper: 100 Hz sensors)
cutoff_Hz: 40.0               # anti-alias low-pass corner before decimation [Hz] (DESIGN 3.7)
# [calibrated] the ONE amplitude factor DESIGN 3.8 allows: multiplies the ERRI B176
# low-interference alignment (2-150 m) at irregularity scale 1.0 so that the dry
# leading-wheelset lateral creep force RMS at 200 km/h matches the paper's 1340 N.
# The other five paper numbers (very low force, both moments, gravitational force) are the check.
irregularity_amplitude_factor: 1.028  # dry ws1 Fc RMS 1303.5 N at factor 1.0 (S01-S04, 60 s, 200 km/h) -> 1340 N
interference: low             # ERRI B176 spectrum (DESIGN 3.6)
damper_exponent: 4.0          # [assumed] Bouc-Wen smoothness of the elasto-plastic friction yaw damper (DESIGN 3.5)
accelerometer_offset_m: 1.0   # [assumed] bogie accelerometer 1.0 m ahead of the bogie centre (towards its leading wheelset)
settle_s: 2.0                 # simulated before t = 0 and discarded (start transient) [s]
start_distance_m: 150.0       # wheelset 1 position along the section at t = 0 [m]
max_wheelset_lateral_m: 0.02  # |y_w - y_t| beyond this counts as unstable (flange contact) [m]
batch_size: 256               # runs integrated together in one pass: the default grid (212 runs) is one batch (~0.3 GB)
chunk_steps: 1000             # steps whose inputs (and 1 kHz record) are held at once
