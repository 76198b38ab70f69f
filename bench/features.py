"""Benchmarks of the features hot paths, and the KBF report against simulator truth.

    .venv/bin/python bench/features.py                 # throughput + ratios (prints both)
    .venv/bin/python bench/features.py --n 1e7 --kbf-n 2e6
    .venv/bin/python bench/features.py --report RUN.parquet [RUN.parquet ...]   # Table IV + creep coefficients

Throughput: ``features.sprague_geers.windowed`` on 10^7 samples against a direct
per-window numpy loop (measured on a slice, scaled per sample); the modal
steady-state KBF (18 states, 14 measurements) against filterpy's
``KalmanFilter`` predict/update loop on the same discrete model; the steady-state
RTS smoother against filterpy's ``batch_filter`` + ``rts_smoother``; the maximum-likelihood adhesion factor of
one run (a bank of 16 filters, :mod:`features.creep_ml`) against the same bank run with filterpy. Numbers are
wall-clock on whatever else the machine is running: report the load with them.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from features import creep_ml  # noqa: E402
from features import kbf_model as km  # noqa: E402
from features.kbf import (SteadyStateFilter, SteadyStateSmoother, discrete_steady_state_gain, discretize,  # noqa: E402
                          estimate_creep_forces)
from features.sprague_geers import sprague_geers, windowed  # noqa: E402

from pipeline.config import CONFIG_DIR  # noqa: E402
from pipeline.feature_config import load_featurize_config, with_noise_densities  # noqa: E402

_FEATURES_CFG = with_noise_densities(load_featurize_config(), CONFIG_DIR / "sensors.yaml")
#: The estimator noise the features stage uses for measured runs (configs/features.yaml: kbf_q_diag,
#: tuned on the 200 km/h runs, docs/features.md): wheelset position/velocity 1e-14/1e-8, bogie and
#: body 1e-10/1e2 (the half-vehicle model leaves out body yaw and the friction yaw damper), F and M
#: random walks 1e8 [unit^2/s].
TUNED_Q_DIAG = tuple(_FEATURES_CFG.kbf_q_diag)
#: Reduced sets: bogie and body 1e-10/1e-2 (trust the model more: fewer channels), forces leak 0.3 s / 1 s.
TUNED_REDUCED_Q_DIAG = (1e-14, 1e-8) * 4 + (1e-10, 1e-2) * 3 + (1e8,) * 4
#: The reduced set plus wheelset and bogie yaw angles (e.g. axlebox longitudinal displacement transducers).
REDUCED_PLUS_YAW = km.REDUCED_MEASUREMENTS + ("ws1_yaw_rad", "ws2_yaw_rad", "bogie1_yaw_rad")
NOISE_DENSITY = dict(_FEATURES_CFG.noise_density)  # from configs/sensors.yaml


def _best(f, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def bench_windowed(n: int, window: int = 500, step: int = 50) -> None:
    rng = np.random.default_rng(1)
    m = 5.0 + rng.standard_normal(n)
    c = 5.0 + 0.8 * rng.standard_normal(n)
    t_fast = _best(lambda: windowed(m, c, window, step))
    n_slow = min(n, 400_000)
    nw = (n_slow - window) // step + 1

    def loop():
        for i in range(nw):
            sprague_geers(m[i * step:i * step + window], c[i * step:i * step + window])

    t_slow = _best(loop, repeat=1) * (n / n_slow)
    print(f"windowed S&G, n={n:.0e}, window={window}, step={step}: {n / t_fast / 1e6:8.1f} M samples/s "
          f"({t_fast * 1e3:.0f} ms); direct per-window loop {n / t_slow / 1e6:.2f} M samples/s; "
          f"ratio {t_slow / t_fast:.0f}x")


def _kbf_model(dt_s: float = 0.01):
    """The estimator model of the nominal vehicle, discretised at ``dt_s``, with its steady gain and
    a priori covariance: (model, Ad, Qd, Rd, Kd, P)."""
    from pipeline.config import load_vehicle

    model = km.build_model(load_vehicle())
    Ad, Qd = discretize(model.A, model.Q, dt_s)
    Rd = model.R / dt_s
    Kd, P = discrete_steady_state_gain(Ad, model.C, Qd, Rd, return_covariance=True)
    return model, Ad, Qd, Rd, Kd, P


def bench_kbf(n: int, n_filterpy: int = 5000) -> None:
    from filterpy.kalman import KalmanFilter

    model, Ad, Qd, Rd, Kd, P = _kbf_model()
    f = SteadyStateFilter(Ad, model.C, Kd, state_scale=np.sqrt(np.diag(P)))
    rng = np.random.default_rng(2)
    z = rng.standard_normal((n, 14)) * np.sqrt(np.diag(Rd))
    t_all = _best(lambda: f.run(z), repeat=2)
    t_fm = _best(lambda: f.run(z, outputs=[km.F_FF, km.F_FR, km.M_FF, km.M_FR]), repeat=2)
    zl = z[:200_000]
    t_loop = _best(lambda: f._run_loop(zl, np.zeros(18)), repeat=1) * (n / zl.shape[0])
    kf = KalmanFilter(dim_x=18, dim_z=14)
    kf.F, kf.H, kf.Q, kf.R, kf.P = Ad, model.C, Qd, Rd, P.copy()
    kf.x = np.zeros(18)
    zf = z[:n_filterpy]

    def fp():
        for zk in zf:
            kf.predict()
            kf.update(zk)

    t_fp = _best(fp, repeat=1) * (n / n_filterpy)
    print(f"KBF steady state (18 states, 14 meas), n={n:.0e}: modal {n / t_all / 1e6:.2f} M samples/s "
          f"(all states), {n / t_fm / 1e6:.2f} M samples/s (F, M only); plain numpy loop "
          f"{n / t_loop / 1e6:.3f} M/s; filterpy predict/update {n / t_fp / 1e3:.1f} k samples/s; "
          f"ratio vs filterpy {t_fp / t_all:.0f}x (all) / {t_fp / t_fm:.0f}x (F, M); modal cond {f.modal_condition:.3g}")


def bench_smoother(n: int, n_filterpy: int = 3000) -> None:
    """Steady-state RTS smoother (forward filter + backward pass) against filterpy's ``rts_smoother``."""
    from filterpy.kalman import KalmanFilter

    model, Ad, Qd, Rd, Kd, P = _kbf_model()
    sm = SteadyStateSmoother(Ad, model.C, Kd, P)
    rng = np.random.default_rng(3)
    z = rng.standard_normal((n, 14)) * np.sqrt(np.diag(Rd))
    t_ours = _best(lambda: sm.run(z), repeat=2)
    t_fwd = _best(lambda: sm.filter.run(z), repeat=2)
    # filterpy 2.0.0: batch_filter (forward, covariances) then rts_smoother (backward), on the same model
    kf = KalmanFilter(dim_x=18, dim_z=14)
    kf.F, kf.H, kf.Q, kf.R, kf.P = Ad, model.C, Qd, Rd, (P - Kd @ model.C @ P)
    kf.x = np.zeros(18)
    zf = list(z[:n_filterpy])
    t0 = time.perf_counter()
    mu, cov, _, _ = kf.batch_filter(zf)
    t_fp_fwd = time.perf_counter() - t0
    t_fp_back = _best(lambda: kf.rts_smoother(mu, cov), repeat=1)
    per = n / n_filterpy
    t_fp = (t_fp_fwd + t_fp_back) * per
    print(f"RTS smoother steady state (18 states, 14 meas), n={n:.0e}: {n / t_ours / 1e6:.2f} M samples/s "
          f"(forward {n / t_fwd / 1e6:.2f} M/s, backward pass {n / max(t_ours - t_fwd, 1e-12) / 1e6:.2f} M/s); "
          f"filterpy batch_filter + rts_smoother {n / t_fp / 1e3:.1f} k samples/s "
          f"(rts_smoother alone {n / (t_fp_back * per) / 1e3:.1f} k/s); ratio vs filterpy {t_fp / t_ours:.0f}x "
          f"(backward passes alone {t_fp_back * per / max(t_ours - t_fwd, 1e-12):.0f}x); backward modal cond "
          f"{sm._back.modal_condition:.3g}")


def bench_creep_ml(n_runs: int = 3, n_filterpy: int = 1500) -> None:
    """The maximum-likelihood adhesion factor of one 60 s run and wheelset (the whole function: noise floor, the
    bogie intensities' 2 x 13 small filters, 16 DAREs, 16 passes, window sums) against the same bank's
    log-likelihoods from filterpy's ``KalmanFilter`` (predict/update per sample, the steady covariance to start;
    the intensities given, not estimated)."""
    import dataclasses

    from filterpy.kalman import KalmanFilter

    from pipeline.config import load_vehicle

    vehicle = load_vehicle()
    settings = _FEATURES_CFG.creep_ml  # ours: the bogie intensities estimated from the record, as the stage does
    fixed = dataclasses.replace(settings, bogie_lateral_q=1.5e-3, bogie_yaw_q=4.0e-4)  # the record's, for filterpy
    rng = np.random.default_rng(5)
    A, Q, C = creep_ml.continuous_model(vehicle, 0.2, 55.6, 1, fixed)
    Ad, Qd = creep_ml.van_loan(A, Q, 0.01)
    ev, evec = np.linalg.eigh(Qd)
    Lq = evec * np.sqrt(np.clip(ev, 0.0, None))
    r = np.array([5e-11, 5e-9, 5e-11, 7.5e-9] * 2)
    x, z = np.zeros(creep_ml.N_STATES), np.empty((6000, 8))
    for k in range(6000):  # a 60 s record of the model at kappa 0.2
        z[k] = C @ x + np.sqrt(r / 0.01) * rng.standard_normal(8)
        x = Ad @ x + Lq @ rng.standard_normal(creep_ml.N_STATES)
    t_ours = _best(lambda: creep_ml.window_log_kappa(z, 55.6, vehicle, 1, 500, 50, 111, 100.0, settings), repeat=n_runs)
    t0 = time.perf_counter()
    for kappa in settings.kappas:  # filterpy on the first n_filterpy samples of every filter, the DAREs included
        Ak, Qk, Ck = creep_ml.continuous_model(vehicle, kappa, 55.6, 1, fixed)
        Adk, Qdk = creep_ml.van_loan(Ak, Qk, 0.01)
        _, P = discrete_steady_state_gain(Adk, Ck, Qdk, np.diag(r) / 0.01, return_covariance=True)
        kf = KalmanFilter(dim_x=creep_ml.N_STATES, dim_z=8)
        kf.F, kf.H, kf.Q, kf.R, kf.P, kf.x = Adk, Ck, Qdk, np.diag(r) / 0.01, P.copy(), np.zeros(creep_ml.N_STATES)
        for zk in z[:n_filterpy]:
            kf.update(zk)
            kf.predict()
    t_fp = (time.perf_counter() - t0) * (6000 / n_filterpy)
    print(f"ML adhesion factor, one 60 s run and wheelset (16 filters of 10 states, 8 channels): {t_ours * 1e3:.0f} ms "
          f"({16 * 6000 / t_ours / 1e6:.2f} M filter-samples/s); filterpy predict/update for the same bank "
          f"{t_fp:.1f} s (scaled from {n_filterpy} samples); ratio vs filterpy {t_fp / t_ours:.0f}x")


def report(paths) -> None:
    import pandas as pd

    from features.windows import creep_coefficient
    from pipeline.config import load_adhesion_levels, load_vehicle
    from railsim.contact import contact_patch
    from railsim.creep import initial_slope_N
    from railsim.params import AdhesionLevel

    vehicle = load_vehicle()
    levels = load_adhesion_levels()
    sets = {
        "paper Q,R / full": km.build_model(vehicle),
        "tuned / full": km.build_model(vehicle, km.FULL_MEASUREMENTS, q_diag=TUNED_Q_DIAG,
                                       r_diag=km.r_diag_from_noise_density(km.FULL_MEASUREMENTS, NOISE_DENSITY)),
        "tuned / reduced": km.build_model(
            vehicle, km.REDUCED_MEASUREMENTS, q_diag=TUNED_REDUCED_Q_DIAG,
            r_diag=km.r_diag_from_noise_density(km.REDUCED_MEASUREMENTS, NOISE_DENSITY),
            accelerometer_offset_m=1.0, force_time_constant_s=0.3),
        "tuned / reduced + yaw angles": km.build_model(
            vehicle, REDUCED_PLUS_YAW, q_diag=TUNED_REDUCED_Q_DIAG,
            r_diag=km.r_diag_from_noise_density(REDUCED_PLUS_YAW, NOISE_DENSITY),
            accelerometer_offset_m=1.0, force_time_constant_s=1.0),
    }
    print("| run | level | estimator | pass | sensors | M_FF gain | phase | combined | F_FF combined | f11_eff median [MN] | f11_eff, no track alignment [MN] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        df = pd.read_parquet(path)
        level = AdhesionLevel(int(np.bincount(df["adhesion_level"].to_numpy()).argmax()))
        skip = 200  # 2 s start transient of the filter
        M_true = df["ws1_creep_moment_Nm"].to_numpy()
        F_true = (df["ws1_lateral_creep_force_N"] + df["ws1_gravitational_force_N"]).to_numpy()
        for (label, model), prefix, smooth in itertools.product(sets.items(), ("", "true_"), (False, True)):
            z = np.column_stack([df[prefix + n].to_numpy() for n in model.measurement_names])
            z = z - z.mean(axis=0)  # constant sensor biases (straight track: zero-mean signals)
            est = estimate_creep_forces(model, z, 1.0 / 100.0, smooth=smooth)
            rM = sprague_geers(M_true[skip:], est["ws1_M_Nm"][skip:])
            rF = sprague_geers(F_true[skip:], est["ws1_F_N"][skip:])
            f11 = creep_coefficient(est["ws1_M_Nm"], df[prefix + "ws1_lateral_disp_m"].to_numpy(),
                                    df[prefix + "ws1_yaw_rate_rad_s"].to_numpy(), df["speed_m_s"].to_numpy(), 500, 500,
                                    conicity=vehicle.conicity, wheel_radius_m=vehicle.wheel_radius_m,
                                    contact_semi_distance_m=vehicle.contact_semi_distance_m,
                                    track_alignment_m=df["track_alignment_m"].to_numpy())
            f11_na = creep_coefficient(est["ws1_M_Nm"], df[prefix + "ws1_lateral_disp_m"].to_numpy(),
                                       df[prefix + "ws1_yaw_rate_rad_s"].to_numpy(), df["speed_m_s"].to_numpy(),
                                       500, 500, conicity=vehicle.conicity, wheel_radius_m=vehicle.wheel_radius_m,
                                       contact_semi_distance_m=vehicle.contact_semi_distance_m)
            print(f"| {os.path.basename(path)[:28]} | {level.label} | {label} | {'smoother' if smooth else 'filter'} "
                  f"| {'noise-free' if prefix else 'measured'} "
                  f"| {rM.magnitude:+.3f} | {rM.phase:.3f} | {rM.combined:.3f} | {rF.combined:.3f} "
                  f"| {np.nanmedian(f11[1:]) / 1e6:.3f} | {np.nanmedian(f11_na[1:]) / 1e6:.3f} |")
        # the reference-free creep coefficient from the TRUE moment: what the regression can give at best
        f11_true = creep_coefficient(M_true, df["true_ws1_lateral_disp_m"].to_numpy(),
                                     df["true_ws1_yaw_rate_rad_s"].to_numpy(), df["speed_m_s"].to_numpy(), 500, 500,
                                     conicity=vehicle.conicity, wheel_radius_m=vehicle.wheel_radius_m,
                                     contact_semi_distance_m=vehicle.contact_semi_distance_m,
                                     track_alignment_m=df["track_alignment_m"].to_numpy())
        p = levels[level]
        slope = initial_slope_N(contact_patch(vehicle), p.kA, p.kS, "x")
        print(f"|   | {level.label} | true moment, true states | - | | | | | {np.nanmedian(f11_true) / 1e6:.3f} "
              f"(configured initial slope {float(slope) / 1e6:.3f}) | |")
        # the maximum-likelihood adhesion factor (features/creep_ml.py, measured sensors, no track alignment):
        # f11 = kappa f11_Kalker against the configured initial slope
        f11_kalker = contact_patch(vehicle).f11_N
        for k in (1, 2):
            z = df[list(creep_ml.measurement_names(k))].to_numpy()
            _, whole = creep_ml.window_log_kappa(z, float(df["speed_m_s"].median()), vehicle, k, 500, 500, 1, 100.0,
                                                 _FEATURES_CFG.creep_ml)
            f11_ml = float(np.exp(whole)) * f11_kalker
            print(f"|   | {level.label} | ML adhesion factor, ws{k} | - | measured | | | | | "
                  f"{f11_ml / 1e6:.3f} ({f11_ml / float(slope) - 1:+.0%} against {float(slope) / 1e6:.3f}) | |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=float, default=1e7, help="samples for the windowed S&G benchmark")
    ap.add_argument("--kbf-n", type=float, default=1e6, help="samples for the KBF benchmark")
    ap.add_argument("--report", nargs="+", metavar="RUN", help="simulated run files: print the Table IV report")
    args = ap.parse_args(argv)
    if args.report:
        report(args.report)
        return 0
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (numbers are noisy under contention)")
    bench_windowed(int(args.n))
    bench_kbf(int(args.kbf_n))
    bench_smoother(int(args.kbf_n))
    bench_creep_ml()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
