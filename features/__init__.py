"""Pure feature numerics on arrays (no file I/O).

Window convention everywhere: window ``i`` covers samples ``[i*step, i*step + window)``.

- :mod:`features.sprague_geers` - S&G magnitude/phase/combined, one window or O(N) moving windows;
- :mod:`features.align` - distance alignment, cross-correlation lags, S&G at the best lag;
- :mod:`features.kbf_model` - the paper's 18-state half-vehicle estimator model (eqs. 11-15);
- :mod:`features.kbf` - Riccati gains, exact discretisation, time-varying and fast steady-state filters;
- :mod:`features.windows` - RMS, band power, zero-phase low-pass, labels, effective creep coefficient;
- :mod:`features.transfer` - features meant to transfer across vehicles (conicity-free yaw creep coefficient).
- :mod:`features.creep_ml` - maximum-likelihood adhesion factor: a bank of Kalman filters with the creep law inside.
"""
