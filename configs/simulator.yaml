# Simulator numerics and sensor placement (railsim.simulator.SimulatorSettings).
dt_s: 0.001                   # RK4 step [s]: 1 kHz, primary bush modes near 28 Hz (docs/simulator.md)
output_rate_Hz: 100.0         # run-file sample rate [Hz] (paper: 100 Hz sensors)
cutoff_Hz: 40.0               # anti-alias low-pass corner before decimation [Hz] (docs/simulator.md)
# The track spectrum level and the calibrated irregularity amplitude factor live in configs/track.yaml.
damper_exponent: 4.0          # [assumed] Bouc-Wen smoothness of the elasto-plastic friction yaw damper (Wen 1976)
# The bogie accelerometer's position is a vehicle parameter (configs/vehicles/mk3.yaml,
# bogie_accelerometer_offset_m); each run's metadata carries it (accelerometer_offset_m).
settle_s: 2.0                 # simulated before t = 0 and discarded (start transient) [s]
start_distance_m: 150.0       # wheelset 1 position along the section at t = 0 [m]
max_wheelset_lateral_m: 0.02  # |y_w - y_t| beyond this counts as unstable (flange contact) [m]
batch_size: 256               # runs integrated together in one pass: the default grid (212 runs) is one batch (~0.3 GB)
chunk_steps: 1000             # steps whose inputs (and 1 kHz record) are held at once
engine: numba                 # numba: compiled kernel (railsim/kernel.py); numpy: the vectorised reference path
