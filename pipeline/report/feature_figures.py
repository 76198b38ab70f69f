"""Paper-style figures of the feature methods, from simulated run files.

Registered in :data:`pipeline.stages.figures.FIGURES` (``adhesion figures --figure fig5`` ...):

* ``fig4``: the estimator's linear half-vehicle model run open loop (Kalker-linear
  creep closed around it, driven by the recorded track alignment) against the
  simulator's wheelset 1 yaw, yaw rate and yaw acceleration, dry and very low,
  with the S&G metric of each (paper Fig. 4 and Table III).
* ``fig5``: the KBF estimate of the wheelset 1 creep moment against the truth,
  dry and very low (paper Fig. 5 and Table IV).
* ``fig7``: the S&G magnitude of the bogie accelerometer in 5 s moving windows
  against the dry reference pass, for the constant levels and the dry -> very low
  step, with the reference delayed by 0 s, 0.1 s and 1 s, without and with the
  per-window lag correction (paper Fig. 7).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.signal import StateSpace, lsim

from features import align, sprague_geers
from features import kbf_model as km
from pipeline.config import CONFIG_DIR, load_adhesion_levels, load_vehicle
from pipeline.feature_config import load_featurize_config, with_noise_densities
from pipeline.feature_table import remove_sensor_bias
from pipeline.kbf_features import kbf_estimates
from pipeline.report.paper_figures import find_run
from pipeline.report.plotting import pyplot, save_png
from pipeline.storage import read_parquet_metadata
from railsim.contact import contact_patch
from railsim.creep import initial_slope_N

LEVEL_SCENARIOS = ("constant_dry", "constant_wet", "constant_low", "constant_very_low")
STEP_SCENARIO = "step_dry_to_very_low"


def _run(runs_dir: Path, scenario: str, args: argparse.Namespace, pass_index: int = 1):
    path = find_run(runs_dir, scenario, speed_kmh=args.speed_kmh, scale=args.irregularity_scale,
                    section=args.section, pass_index=pass_index)
    return pd.read_parquet(path), read_parquet_metadata(path)


def fig5(runs_dir: Path, out_path: Path, args: argparse.Namespace) -> Path:
    """KBF creep moment of wheelset 1 against the simulator's truth, dry and very low (paper Fig. 5)."""
    cfg = with_noise_densities(load_featurize_config(), CONFIG_DIR / "sensors.yaml")
    vehicle = load_vehicle()
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t0, t1 = args.t_start_s, args.t_start_s + args.window_s
    for ax, scenario, title in ((axes[0], "constant_dry", "dry"), (axes[1], "constant_very_low", "very low")):
        df, _ = _run(runs_dir, scenario, args)
        est = kbf_estimates(remove_sensor_bias(df), vehicle, cfg)["ws1_M_Nm"]
        truth = df["ws1_creep_moment_Nm"].to_numpy(float)
        keep = df["time_s"].to_numpy() >= 2.0  # filter start-up
        sg = sprague_geers.sprague_geers(truth[keep], est[keep])
        sel = (df["time_s"] >= t0) & (df["time_s"] < t1)
        ax.plot(df["time_s"][sel], truth[sel], lw=1.0, label="simulator truth")
        ax.plot(df["time_s"][sel], est[sel], "--", lw=1.0, label="KBF estimate")
        ax.set_title(f"{title}: S&G gain {sg.magnitude:.2f}, phase {sg.phase:.2f}, combined {sg.combined:.2f} "
                     f"(paper: {'0.87 / 0.25 / 0.90' if title == 'dry' else '6.54 / 0.39 / 6.55'})", fontsize=9)
        ax.set_ylabel("wheelset 1 creep moment [N m]")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"KBF creep moment estimate ({cfg.kbf_estimator}), {cfg.kbf_sensor_set} sensor set, {args.speed_kmh:g} km/h "
                 "(cf. paper Fig. 5, Table IV)", fontsize=10)
    fig.tight_layout()
    return save_png(fig, out_path)


def fig7(runs_dir: Path, out_path: Path, args: argparse.Namespace) -> Path:
    """S&G magnitude in moving windows against the dry reference, 0 / 0.1 / 1 s delay (paper Fig. 7)."""
    cfg = load_featurize_config()
    ch = "bogie1_lateral_acc_m_s2"
    fs, win, step = cfg.sample_rate_Hz, cfg.window_samples, cfg.step_samples
    ref, _ = _run(runs_dir, "constant_dry", args, pass_index=0)
    ref = remove_sensor_bias(ref)
    runs = {}
    for scenario in LEVEL_SCENARIOS + (STEP_SCENARIO,):
        try:
            df, _ = _run(runs_dir, scenario, args)
        except FileNotFoundError:
            continue
        runs[scenario] = remove_sensor_bias(df)
    plt = pyplot()
    delays = (0.0, 0.1, 1.0)
    fig, axes = plt.subplots(len(delays), 2, figsize=(11, 8.5), sharex=True, sharey=True)
    colours = dict(zip(LEVEL_SCENARIOS, ("C0", "C1", "C2", "C3")))
    speed = args.speed_kmh / 3.6
    for i, delay in enumerate(delays):
        for j, corrected in enumerate((False, True)):
            ax = axes[i, j]
            for scenario, df in runs.items():
                d = df["distance_m"].to_numpy(float)
                m = align.align_by_distance(ref["distance_m"].to_numpy(float), ref[ch].to_numpy(float),
                                            d - speed * delay)
                c = df[ch].to_numpy(float)
                if corrected:
                    res, _ = align.windowed_aligned(m, c, win, step, cfg.max_lag_samples)
                else:
                    res = sprague_geers.windowed(m, c, win, step)
                mid = (np.arange(len(res.magnitude)) * step + win / 2) / fs
                style = (dict(color=colours[scenario], lw=1.2) if scenario in colours
                         else dict(color="k", lw=1.8, ls="--"))
                ax.plot(mid, res.magnitude, label=scenario.replace("constant_", ""), **style)
            ax.axhline(0, color="0.6", lw=0.6)
            ax.grid(alpha=0.3)
            ax.set_title(f"reference delayed {delay:g} s, {'with' if corrected else 'without'} lag correction",
                         fontsize=9)
            if j == 0:
                ax.set_ylabel("S&G magnitude M [-]")
    for ax in axes[-1]:
        ax.set_xlabel("window centre [s]")
    axes[0, 0].legend(fontsize=7, ncol=3, loc="lower left")
    fig.suptitle(f"Bogie 1 lateral acceleration against the dry reference pass, {args.speed_kmh:g} km/h, "
                 f"scale {args.irregularity_scale:g}, {cfg.window_s:g} s windows (cf. paper Fig. 7)", fontsize=10)
    fig.tight_layout()
    return save_png(fig, out_path)


def open_loop_model(vehicle, speed_m_s: float, f11_N: float, f22_N: float):
    """The estimator's 14-state half-vehicle model with Kalker-linear creep closed around it.

    Returns ``(A, B)`` for ``x' = A x + B [y_t1, y_t2]``: the force states of the
    estimator model (eq. 12) are replaced by eqs. (3)-(4) plus the gravitational
    stiffness, ``F = -2 f22 (y'/V - psi) - K_gy (y - y_t)``, ``M = -2 f11 l (lambda (y - y_t)/r0
    + l psi'/V)``, with the track alignment ``y_t`` under each wheelset as the input.
    """
    A18 = km.state_matrix(vehicle)
    n = 14
    A = A18[:n, :n].copy()
    B = np.zeros((n, 2))
    lam, r0, l, kgy, V = (vehicle.conicity, vehicle.wheel_radius_m, vehicle.contact_semi_distance_m,
                          vehicle.gravitational_stiffness_N_m, speed_m_s)
    for w, (y, dy, psi, dpsi, Fi, Mi) in enumerate(((km.Y_FF, km.DY_FF, km.PSI_FF, km.DPSI_FF, km.F_FF, km.M_FF),
                                                     (km.Y_FR, km.DY_FR, km.PSI_FR, km.DPSI_FR, km.F_FR, km.M_FR))):
        # F row: dF = -2 f22/V dy + 2 f22 psi - K_gy y + K_gy y_t
        F = np.zeros(n)
        F[dy], F[psi], F[y] = -2 * f22_N / V, 2 * f22_N, -kgy
        M = np.zeros(n)
        M[y], M[dpsi] = -2 * f11_N * l * lam / r0, -2 * f11_N * l * l / V
        A += np.outer(A18[:n, Fi], F) + np.outer(A18[:n, Mi], M)
        B[:, w] = A18[:n, Fi] * kgy + A18[:n, Mi] * (2 * f11_N * l * lam / r0)
    return A, B


def fig4(runs_dir: Path, out_path: Path, args: argparse.Namespace) -> Path:
    """Open-loop linear estimator model against the simulator, wheelset 1 yaw (paper Fig. 4, Table III)."""
    vehicle = load_vehicle()
    levels = load_adhesion_levels()
    patch = contact_patch(vehicle)
    plt = pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    t0, t1 = args.t_start_s, args.t_start_s + args.window_s
    for j, (scenario, level) in enumerate((("constant_dry", "dry"), ("constant_very_low", "very_low"))):
        df, _ = _run(runs_dir, scenario, args)
        p = levels[level]
        f11 = initial_slope_N(patch, p.kA, p.kS, direction="x")
        f22 = initial_slope_N(patch, p.kA, p.kS, direction="y")
        V = args.speed_kmh / 3.6
        A, B = open_loop_model(vehicle, V, f11, f22)
        t = df["time_s"].to_numpy(float)
        yt1 = df["track_alignment_m"].to_numpy(float)
        yt2 = np.interp(t - 2 * vehicle.bogie_semi_wheelbase_m / V, t, yt1)  # wheelset 2 sees it 2a later
        C = np.eye(A.shape[0])
        _, y_ol, _ = lsim(StateSpace(A, B, C, np.zeros((A.shape[0], 2))), np.column_stack([yt1, yt2]), t)
        psi_ol, dpsi_ol = y_ol[:, km.PSI_FF], y_ol[:, km.DPSI_FF]
        ddpsi_ol = np.gradient(dpsi_ol, t)
        psi = df["true_ws1_yaw_rad"].to_numpy(float)
        dpsi = df["true_ws1_yaw_rate_rad_s"].to_numpy(float)
        ddpsi = np.gradient(dpsi, t)
        keep = t >= 2.0
        sel = (t >= t0) & (t < t1)
        for i, (sim, ol, name) in enumerate(((psi, psi_ol, "yaw [rad]"), (dpsi, dpsi_ol, "yaw rate [rad/s]"),
                                             (ddpsi, ddpsi_ol, "yaw acc. [rad/s$^2$]"))):
            sg = sprague_geers.sprague_geers(sim[keep], ol[keep])
            ax = axes[i, j]
            ax.plot(t[sel], sim[sel], lw=1.0, label="simulator")
            ax.plot(t[sel], ol[sel], "--", lw=1.0, label="open-loop linear model")
            ax.set_title(f"{level.replace('_', ' ')}, ws1 {name}: S&G gain {sg.magnitude:.2f}, "
                         f"phase {sg.phase:.2f}", fontsize=8)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Open-loop half-vehicle estimator model (Kalker-linear creep) against the simulator, "
                 f"{args.speed_kmh:g} km/h (cf. paper Fig. 4, Table III)", fontsize=10)
    fig.tight_layout()
    return save_png(fig, out_path)
