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

from pipeline.config import CONFIG_DIR, load_config, read_yaml
from pipeline.references import ReferencePolicy

DEFAULT_CONFIG = CONFIG_DIR / "features.yaml"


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
    kbf_q_diag: list[float] = field(default_factory=list)
    kbf_r_source: str = "paper"
    noise_density: dict[str, float] = field(default_factory=dict)
    remove_run_mean: bool = True
    shared_lag: bool = True
    misalignments_s: list[float] = field(default_factory=list)
    misalign_passes: list[int] = field(default_factory=lambda: [2])
    reference: ReferencePolicy = field(default_factory=ReferencePolicy)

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
