"""Settings of the feature layer (``configs/features.yaml``): windows, channels, KBF, references.

One frozen dataclass, :class:`FeaturizeConfig`, read by the features stage, by
scoring (which must build the same features a model was trained on) and by
retraining. The noise densities of ``configs/sensors.yaml`` fill in the KBF's
measurement noise when ``kbf_r_source`` is ``sensors`` (:func:`with_noise_densities`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from features.creep_ml import CreepMLSettings
from features.creep_ml import measurement_names as creep_measurement_names
from features.kbf_model import FULL_MEASUREMENTS, REDUCED_MEASUREMENTS
from pipeline.config import CONFIG_DIR, ConfigError, load_config, read_yaml
from pipeline.references import ReferencePolicy

DEFAULT_CONFIG = CONFIG_DIR / "features.yaml"
DEFAULT_SENSOR_SETS = CONFIG_DIR / "sensor_sets.yaml"
DEFAULT_SET = "paper_full"  #: the set of the models before sensor sets (and of `adhesion retrain`)


@dataclass(frozen=True)
class FeaturizeConfig:
    """Settings of the features stage (``configs/features.yaml``)."""

    window_s: float = 5.0
    step_s: float = 1.0
    sample_rate_Hz: float = 100.0
    max_lag_s: float = 0.5
    sg_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    lowpass_Hz: list[float] = field(default_factory=lambda: [2.0])
    stat_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    band_halfwidth_Hz: float = 1.0
    kbf_sensor_set: str = "full"
    kbf_estimator: str = "smoother"
    kbf_wheelsets: list[int] = field(default_factory=lambda: [1, 2])
    raw_channels: list[str] = field(default_factory=lambda: ["bogie1_lateral_acc_m_s2"])
    raw_decimate: int = 2
    ratio_pairs: list[list[str]] = field(default_factory=list)  #: [a, b]: window RMS and band power of a over b
    kbf_q_diag: list[float] = field(default_factory=list)
    kbf_r_source: str = "paper"
    noise_density: dict[str, float] = field(default_factory=dict)
    remove_run_mean: bool = True
    shared_lag: bool = True
    misalignments_s: list[float] = field(default_factory=list)
    misalign_passes: list[int] = field(default_factory=lambda: [2])
    reference: ReferencePolicy = field(default_factory=ReferencePolicy)
    creep_ml: CreepMLSettings = field(default_factory=CreepMLSettings)  #: features.creep_ml, the KBF's channels

    def __post_init__(self) -> None:
        if self.window_s <= 0 or self.step_s <= 0 or self.sample_rate_Hz <= 0:
            raise ValueError("window_s, step_s and sample_rate_Hz must be positive")
        if self.step_s > self.window_s:
            raise ValueError(f"step_s ({self.step_s}) larger than window_s ({self.window_s}) leaves gaps")
        if self.kbf_sensor_set not in ("full", "reduced"):
            raise ValueError(f"kbf_sensor_set must be 'full' or 'reduced', got {self.kbf_sensor_set!r}")
        if self.kbf_estimator not in ("filter", "smoother"):
            raise ValueError(f"kbf_estimator must be 'filter' (causal, the paper's) or 'smoother' (fixed-interval RTS "
                             f"over the whole run), got {self.kbf_estimator!r}")
        if any(k not in (1, 2) for k in self.kbf_wheelsets):
            raise ValueError("kbf_wheelsets: the half-vehicle estimator covers wheelsets 1 and 2 only")
        for pair in self.ratio_pairs:
            if len(pair) != 2 or any(c not in self.stat_channels for c in pair):
                raise ValueError(f"ratio_pairs: {pair!r} must be two of the stat_channels")
        if self.raw_decimate < 1:
            raise ValueError("raw_decimate must be >= 1")
        if self.kbf_q_diag and len(self.kbf_q_diag) != 18:
            raise ValueError(f"kbf_q_diag must hold the 18 diagonal entries of Q, got {len(self.kbf_q_diag)}")
        if self.kbf_r_source not in ("paper", "sensors"):
            raise ValueError(f"kbf_r_source must be 'paper' (eq. 15) or 'sensors' (noise densities), "
                             f"got {self.kbf_r_source!r}")

    @property
    def window_samples(self) -> int:
        return int(round(self.window_s * self.sample_rate_Hz))

    @property
    def step_samples(self) -> int:
        return int(round(self.step_s * self.sample_rate_Hz))

    @property
    def max_lag_samples(self) -> int:
        return int(round(self.max_lag_s * self.sample_rate_Hz))


def load_featurize_config(path: str | Path = DEFAULT_CONFIG) -> FeaturizeConfig:
    """The features stage config from YAML (unknown keys are an error naming the key)."""
    return load_config(FeaturizeConfig, path)


def with_noise_densities(cfg: FeaturizeConfig, sensors_path: str | Path) -> FeaturizeConfig:
    """``cfg`` with the noise density of each sensor kind from ``configs/sensors.yaml`` filled in."""
    if cfg.kbf_r_source != "sensors" or cfg.noise_density:
        return cfg
    data = read_yaml(sensors_path)
    try:
        dens = {kind: float(spec["noise_density"]) for kind, spec in data.items() if isinstance(spec, dict)}
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{sensors_path}: every sensor kind needs a numeric noise_density ({exc})") from None
    return dataclasses.replace(cfg, noise_density=dens)


# --------------------------------------------------------------------------- which channels a column needs
SPEED_CHANNEL = "speed_m_s"


def kbf_channels(fc: Mapping[str, Any]) -> tuple[str, ...]:
    """Run channels the KBF columns need: the estimator's measurements, the wheelsets' creepage inputs and the
    channels of the maximum-likelihood adhesion factor (:func:`features.creep_ml.measurement_names`)."""
    names = FULL_MEASUREMENTS if fc.get("kbf_sensor_set", "full") == "full" else REDUCED_MEASUREMENTS
    ws = [f"ws{k}_{q}" for k in fc.get("kbf_wheelsets", [1, 2]) for q in ("lateral_disp_m", "yaw_rate_rad_s")]
    ml = [n for k in fc.get("kbf_wheelsets", [1, 2]) for n in creep_measurement_names(k)]
    return tuple(dict.fromkeys([*names, *ws, *ml]))


def kbf_columns(wheelset: int) -> tuple[str, ...]:
    """The KBF feature columns of one wheelset: F and M RMS, the effective creep coefficient (eq. 4), the
    conicity-free yaw creep coefficient (:func:`features.transfer.yaw_creep_coefficient`) and the
    maximum-likelihood adhesion factor of the window and of the whole run (:mod:`features.creep_ml`, natural log)."""
    k = wheelset
    return (f"kbf_F_rms__ws{k}_N", f"kbf_M_rms__ws{k}_Nm", f"creep_coeff_eff__ws{k}_N", f"kbf_yaw_creep_coeff__ws{k}_N",
            f"creep_ml_log_kappa__ws{k}", f"creep_ml_log_kappa_run__ws{k}")


def column_channels(fc: Mapping[str, Any]) -> dict[str, tuple[str, ...]]:
    """Every feature column a features config (``asdict(FeaturizeConfig)``) builds, and the run channels it needs.

    S&G columns need their channel (in the run and in its dry reference); statistics their channel;
    ratios both channels; KBF and effective creep coefficient columns the estimator's measurements
    (:func:`kbf_channels`); ``speed_m_s`` and ``speed_ratio_to_reference`` the speed. This is what
    :func:`pipeline.feature_table.featurize_run` computes when the run has those channels, and
    what a sensor set (``configs/sensor_sets.yaml``) selects its model's columns by.
    """
    out: dict[str, tuple[str, ...]] = {}
    for ch in fc.get("sg_channels", []):
        for suffix in [""] + [f"__lp{f:g}Hz" for f in fc.get("lowpass_Hz", [])]:
            for kind in ("magnitude", "phase", "combined"):
                out[f"sg_{kind}__{ch}{suffix}"] = (ch,)
    for ch in fc.get("stat_channels", []):
        out[f"rms__{ch}"] = (ch,)
        out[f"band_power__{ch}"] = (ch, SPEED_CHANNEL)  # the band sits at the kinematic frequency of the speed
    for a, b in fc.get("ratio_pairs", []):
        out[f"rms_ratio__{a}__{b}"] = (a, b)
        out[f"band_power_ratio__{a}__{b}"] = (a, b, SPEED_CHANNEL)
    kbf = kbf_channels(fc)
    for k in fc.get("kbf_wheelsets", [1, 2]):
        for col in kbf_columns(k):
            out[col] = (*kbf, SPEED_CHANNEL)
    out["speed_m_s"] = (SPEED_CHANNEL,)
    out["speed_ratio_to_reference"] = (SPEED_CHANNEL,)
    return out


def channels_of_columns(columns: Iterable[str], fc: Mapping[str, Any]) -> tuple[str, ...]:
    """The run channels a list of feature columns needs (sorted); a column the config does not build is an error."""
    needs = column_channels(fc)
    unknown = [c for c in columns if c not in needs]
    if unknown:
        raise ValueError(f"feature column(s) {', '.join(unknown[:5])} are not built by the features config")
    return tuple(sorted({ch for c in columns for ch in needs[c]}))


@dataclass(frozen=True)
class SensorSet:
    """A named set of run channels a fleet can record (``configs/sensor_sets.yaml``)."""

    name: str
    channels: tuple[str, ...]
    description: str = ""
    exclude_columns: tuple[str, ...] = ()  #: column-name prefixes left out although computable

    def columns(self, candidates: Iterable[str], fc: Mapping[str, Any]) -> list[str]:
        """The ``candidates`` (feature columns, in order) computable from this set's channels alone."""
        needs = column_channels(fc)
        have = set(self.channels)
        return [c for c in candidates if c in needs and set(needs[c]) <= have
                and not (self.exclude_columns and c.startswith(self.exclude_columns))]

    def missing(self, channels: Iterable[str]) -> list[str]:
        """This set's channels that are not among ``channels`` (sorted)."""
        return sorted(set(self.channels) - set(channels))


def load_sensor_sets(path: str | Path = DEFAULT_SENSOR_SETS) -> dict[str, SensorSet]:
    """The sensor sets, richest first (the order of the file), by name; errors name the file and the set."""
    data = read_yaml(path)
    sets = data.get("sets")
    unknown = sorted(set(data) - {"sets"})
    if unknown or not isinstance(sets, dict) or not sets:
        raise ConfigError(f"{path}: expected one top-level key 'sets' mapping names to sets"
                          + (f" (unknown key(s) {', '.join(unknown)})" if unknown else ""))
    out = {}
    for name, spec in sets.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("channels"), list) or not spec["channels"]:
            raise ConfigError(f"{path}: sets.{name}: needs a non-empty list 'channels'")
        bad = sorted(set(spec) - {"channels", "description", "exclude_columns"})
        if bad:
            raise ConfigError(f"{path}: sets.{name}: unknown key(s) {', '.join(bad)}")
        out[str(name)] = SensorSet(str(name), tuple(map(str, spec["channels"])), str(spec.get("description", "")),
                                   tuple(map(str, spec.get("exclude_columns") or ())))
    return out
