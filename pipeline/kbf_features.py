"""The KBF columns of the feature table: the estimator model and filter of a config, and their window features.

Kalman-Bucy creep force and moment estimates (:mod:`features.kbf`) over a run's measured channels,
their window RMS, the effective creep coefficients (:mod:`features.windows`, :mod:`features.transfer`),
the maximum-likelihood adhesion factor of a bank of filters with the creep law inside (:mod:`features.creep_ml`)
and the filter-consistency ``ood_`` columns (:mod:`features.kbf_consistency`). The model and the
sampled filter are cached per process. Used by :mod:`pipeline.feature_table`, the scorer's worker warm-up
and the feature figures.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from features import creep_ml, kbf, kbf_consistency, kbf_model, transfer, windows
from pipeline.feature_config import FeaturizeConfig, kbf_columns
from railsim.params import VehicleParams


def kbf_estimates(run_df: pd.DataFrame, vehicle: VehicleParams, cfg: FeaturizeConfig) -> dict[str, np.ndarray] | None:
    """The steady-state KBF over a run's measured channels: F and M per wheelset, or None.

    Returns ``{"ws1_F_N": ..., "ws1_M_Nm": ..., ...}`` (:func:`features.kbf.forces_from_states`)
    for the configured sensor set, or None when the run lacks one of its measurement channels.
    ``cfg.kbf_estimator``: the causal filter, or the fixed-interval smoother over the whole run.
    """
    model = estimator_model(vehicle, cfg)
    names = list(model.measurement_names)
    if any(n not in run_df.columns for n in names):
        return None
    Y = np.column_stack([run_df[n].to_numpy(float) for n in names])
    return kbf.forces_from_states(steady_state_filter(model, 1.0 / cfg.sample_rate_Hz, cfg.kbf_estimator).run(Y))


def kbf_window_columns(run_df: pd.DataFrame, speed_m_s: float, cfg: FeaturizeConfig, vehicle: VehicleParams,
                       win: int, step: int, nw: int, skip: bool = False) -> dict[str, np.ndarray]:
    """The KBF window columns of one run (``nw`` windows of ``win`` samples every ``step``): NaN with ``skip``
    or when the run lacks a measurement channel; plus the ``ood_`` consistency columns."""
    est = None if skip else kbf_estimates(run_df, vehicle, cfg)
    cols: dict[str, np.ndarray] = {}
    if est is None:
        return {c: np.full(nw, np.nan) for k in cfg.kbf_wheelsets for c in kbf_columns(k)}
    for k in cfg.kbf_wheelsets:
        F = est[f"ws{k}_F_N"]
        M = est[f"ws{k}_M_Nm"]
        cols[f"kbf_F_rms__ws{k}_N"] = windows.window_rms(F, win, step)[:nw]
        cols[f"kbf_M_rms__ws{k}_Nm"] = windows.window_rms(M, win, step)[:nw]
        cols[f"creep_coeff_eff__ws{k}_N"] = windows.creep_coefficient(
            M, run_df[f"ws{k}_lateral_disp_m"].to_numpy(float), run_df[f"ws{k}_yaw_rate_rad_s"].to_numpy(float),
            speed_m_s, win, step, conicity=vehicle.conicity, wheel_radius_m=vehicle.wheel_radius_m,
            contact_semi_distance_m=vehicle.contact_semi_distance_m)[:nw]
        cols[f"kbf_yaw_creep_coeff__ws{k}_N"] = transfer.yaw_creep_coefficient(  # conicity- and alignment-free
            M, run_df[f"ws{k}_yaw_rate_rad_s"].to_numpy(float), speed_m_s, win, step,
            contact_semi_distance_m=vehicle.contact_semi_distance_m)[:nw]
    # the maximum-likelihood adhesion factor: the creep law inside a bank of filters (features/creep_ml.py)
    z = {k: np.column_stack([run_df[n].to_numpy(float) for n in creep_ml.measurement_names(k)]) for k in cfg.kbf_wheelsets}
    for k, (per_window, whole) in creep_ml.wheelsets_log_kappa(z, speed_m_s, vehicle, win, step, nw, cfg.sample_rate_Hz,
                                                                cfg.creep_ml).items():
        cols[f"creep_ml_log_kappa__ws{k}"] = per_window
        cols[f"creep_ml_log_kappa_run__ws{k}"] = np.full(nw, whole)
    return {**cols, **kbf_consistency.columns(estimator_model(vehicle, cfg), run_df, cfg.sample_rate_Hz, win, step, nw)}


def estimator_model(vehicle: VehicleParams, cfg: FeaturizeConfig) -> kbf_model.EstimatorModel:
    """The KBF half-vehicle model for the configured sensor set (cached per process)."""
    key = (vehicle, cfg.kbf_sensor_set, tuple(cfg.kbf_q_diag), cfg.kbf_r_source, tuple(sorted(cfg.noise_density.items())))
    model = _MODEL_CACHE.get(key)
    if model is None:
        names = kbf_model.FULL_MEASUREMENTS if cfg.kbf_sensor_set == "full" else kbf_model.REDUCED_MEASUREMENTS
        q_diag = list(cfg.kbf_q_diag) or None
        if cfg.kbf_r_source == "sensors":
            if not cfg.noise_density:
                raise ValueError("kbf_r_source 'sensors' needs the sensor noise densities (configs/sensors.yaml)")
            r_diag = kbf_model.r_diag_from_noise_density(names, cfg.noise_density)
        else:
            r_diag = None if cfg.kbf_sensor_set == "full" else kbf_model.REDUCED_R_DIAG
        model = kbf_model.build_model(vehicle, names, q_diag=q_diag, r_diag=r_diag,
                                      accelerometer_offset_m=vehicle.bogie_accelerometer_offset_m)
        _MODEL_CACHE[key] = model
    return model


_MODEL_CACHE: dict = {}
_FILTER_CACHE: dict = {}


def steady_state_filter(model: kbf_model.EstimatorModel, dt_s: float, estimator: str = "filter"
                        ) -> kbf.SteadyStateFilter | kbf.SteadyStateSmoother:
    """The sampled steady-state KBF of ``model`` (``estimator`` "filter" or "smoother"), cached.

    The estimator model does not depend on speed (creep forces are states), so the
    discretisation and the DARE (about 0.5 s) are done once per process, not per run.
    """
    key = (id(model), dt_s, estimator)
    filt = _FILTER_CACHE.get(key)
    if filt is None:
        build = kbf.sampled_smoother if estimator == "smoother" else kbf.sampled_filter
        filt = _FILTER_CACHE[key] = build(model, dt_s)
    return filt
