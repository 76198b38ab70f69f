"""Parameter dataclasses of the plan-view Mk.3 vehicle and the adhesion levels.

Pure data: no file I/O. ``pipeline.config`` builds these from the YAML files in
``configs/`` (``configs/vehicles/mk3.yaml``, ``configs/adhesion_levels.yaml``),
which carry the source or the *assumed* status of every value.

Glossary (suffixes): ``_m`` metres, ``_kg`` kilograms, ``_kg_m2`` kg m^2,
``_N`` newtons, ``_N_m`` N/m (stiffness), ``_N_s_m`` N s/m (damping),
``_Nm_rad`` N m/rad (rotational stiffness), ``_Pa`` pascals, ``_s_m`` s/m.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, fields
from enum import IntEnum

GRAVITY_M_S2 = 9.81

#: yaw-damper model families (docs/simulator.md): elasto-plastic friction (Bouc-Wen), linear viscous,
#: hydraulic (viscous in series with a stiffness, a Maxwell element), blowoff (the hydraulic one whose
#: relief valve opens at the blow-off force: bilinear damping, a second nonlinear damper beside friction)
DAMPER_MODELS = ("friction", "viscous", "hydraulic", "blowoff")
#: creep-law families: Polach (2005); Kalker's linear law with the Shen-Hedrick-Elkins (1983) saturation
#: (Johnson-Vermeulen's cubic); Kalker's linear law with Carter's (1926) two-dimensional saturation (a parabola)
CREEP_MODELS = ("polach", "kalker_she", "kalker_carter")


class AdhesionLevel(IntEnum):
    """The four adhesion levels of the paper (sec. II-B). Stored as this integer."""

    DRY = 0
    WET = 1
    LOW = 2
    VERY_LOW = 3

    @classmethod
    def parse(cls, value: "str | int | AdhesionLevel") -> "AdhesionLevel":
        """Level from a name (``dry``, ``wet``, ``low``, ``very_low``/``very low``) or integer."""
        if isinstance(value, AdhesionLevel):
            return value
        if isinstance(value, (int,)) and not isinstance(value, bool):
            try:
                return cls(value)
            except ValueError:
                raise ValueError(f"unknown adhesion level {value!r}: expected 0-3") from None
        key = str(value).strip().lower().replace(" ", "_").replace("-", "_")
        try:
            return cls[key.upper()]
        except KeyError:
            names = ", ".join(level.label for level in cls)
            raise ValueError(f"unknown adhesion level {value!r}: expected one of {names}") from None

    @property
    def label(self) -> str:
        """Lower-case name used on the command line and in configs (``very_low``)."""
        return self.name.lower()


def _require_positive(obj, *names: str, allow_zero: bool = False) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (value >= 0 if allow_zero else value > 0):
            kind = "non-negative" if allow_zero else "positive"
            raise ValueError(f"{type(obj).__name__}.{name} must be {kind}, got {value!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Plan-view Mk.3 coach parameters: the paper's Table I plus the geometry it omits (docs/simulator.md).

    All values per component (per wheelset, per bogie side pair as stated).
    """

    name: str
    # masses and inertias (paper Table I)
    body_mass_kg: float
    body_yaw_inertia_kg_m2: float
    bogie_mass_kg: float
    bogie_yaw_inertia_kg_m2: float
    wheelset_mass_kg: float
    wheelset_yaw_inertia_kg_m2: float
    # wheel/rail geometry
    wheel_radius_m: float
    conicity: float
    contact_semi_distance_m: float
    gravitational_stiffness_N_m: float
    # vehicle geometry the paper omits (assumed values: docs/simulator.md)
    bogie_semi_wheelbase_m: float
    bogie_semi_spacing_m: float
    primary_lateral_arm_m: float
    yaw_damper_arm_m: float
    bogie_accelerometer_offset_m: float  # lateral accelerometer ahead of the bogie centre, towards its leading wheelset [m]
    # secondary suspension (per bogie)
    secondary_lateral_stiffness_N_m: float
    secondary_lateral_damping_N_s_m: float
    secondary_yaw_stiffness_Nm_rad: float
    yaw_damper_breakout_N: float
    yaw_damper_stiffness_N_m: float
    yaw_dampers_per_bogie: int
    # primary suspension (per wheelset side; coil and bush in PARALLEL, docs/simulator.md)
    primary_longitudinal_stiffness_N_m: float
    primary_lateral_stiffness_N_m: float
    primary_longitudinal_damping_N_s_m: float
    primary_lateral_damping_N_s_m: float
    bush_longitudinal_stiffness_N_m: float
    bush_lateral_stiffness_N_m: float
    bush_longitudinal_damping_N_s_m: float
    bush_lateral_damping_N_s_m: float
    # contact mechanics (Hertz)
    rail_crown_radius_m: float
    youngs_modulus_Pa: float
    poisson_ratio: float
    # model-structure families (configs/variants.yaml); the defaults are the nominal model
    damper_model: str = "friction"
    creep_model: str = "polach"
    yaw_damper_damping_N_s_m: float = 3.0e5          # viscous / hydraulic damper coefficient [N s/m]
    yaw_damper_series_stiffness_N_m: float = 1.0e7   # hydraulic: series (end-mount) stiffness [N/m]
    yaw_damper_blowoff_speed_m_s: float = 0.01       # blowoff: damper speed at which the relief valve opens [m/s]
    yaw_damper_blowoff_ratio: float = 0.1            # blowoff: damping above the blow-off force / below [-]

    def __post_init__(self) -> None:
        if self.damper_model not in DAMPER_MODELS:
            raise ValueError(f"VehicleParams.damper_model must be one of {', '.join(DAMPER_MODELS)}, "
                             f"got {self.damper_model!r}")
        if self.creep_model not in CREEP_MODELS:
            raise ValueError(f"VehicleParams.creep_model must be one of {', '.join(CREEP_MODELS)}, "
                             f"got {self.creep_model!r}")
        positive = [f.name for f in fields(self) if f.name not in {
            "name", "primary_longitudinal_damping_N_s_m", "primary_lateral_damping_N_s_m",
            "poisson_ratio", "yaw_damper_breakout_N", "yaw_dampers_per_bogie", "bogie_accelerometer_offset_m",
            "damper_model", "creep_model"}]
        _require_positive(self, *positive)
        _require_positive(self, "primary_longitudinal_damping_N_s_m",
                          "primary_lateral_damping_N_s_m", "yaw_damper_breakout_N",
                          "yaw_dampers_per_bogie", allow_zero=True)
        if not 0.0 < self.poisson_ratio < 0.5:
            raise ValueError(f"VehicleParams.poisson_ratio must be in (0, 0.5), got {self.poisson_ratio!r}")
        if self.bogie_semi_wheelbase_m >= self.bogie_semi_spacing_m:
            raise ValueError("VehicleParams.bogie_semi_wheelbase_m must be smaller than bogie_semi_spacing_m")

    # --- derived quantities (one place, so simulator and KBF agree) ---
    @property
    def total_mass_kg(self) -> float:
        """Body + 2 bogies + 4 wheelsets [kg]."""
        return self.body_mass_kg + 2 * self.bogie_mass_kg + 4 * self.wheelset_mass_kg

    @property
    def axle_load_N(self) -> float:
        """Static load per wheelset, W = m_total g / 4 [N] (84.7 kN for the Mk.3)."""
        return self.total_mass_kg * GRAVITY_M_S2 / 4.0

    @property
    def wheel_load_N(self) -> float:
        """Static normal load per wheel, Q = W / 2 [N]."""
        return self.axle_load_N / 2.0

    @property
    def primary_kx_N_m(self) -> float:
        """Primary longitudinal stiffness per side, coil + bush in parallel [N/m]."""
        return self.primary_longitudinal_stiffness_N_m + self.bush_longitudinal_stiffness_N_m

    @property
    def primary_ky_N_m(self) -> float:
        """Primary lateral stiffness per side, coil + bush in parallel [N/m]."""
        return self.primary_lateral_stiffness_N_m + self.bush_lateral_stiffness_N_m

    @property
    def primary_cx_N_s_m(self) -> float:
        """Primary longitudinal damping per side, coil damper + bush [N s/m]."""
        return self.primary_longitudinal_damping_N_s_m + self.bush_longitudinal_damping_N_s_m

    @property
    def primary_cy_N_s_m(self) -> float:
        """Primary lateral damping per side, damper + bush [N s/m]."""
        return self.primary_lateral_damping_N_s_m + self.bush_lateral_damping_N_s_m

    @property
    def primary_yaw_stiffness_Nm_rad(self) -> float:
        """Primary yaw stiffness per wheelset, 2 k_x b1^2 [N m/rad] (about 32 MN m/rad)."""
        return 2.0 * self.primary_kx_N_m * self.primary_lateral_arm_m**2

    @property
    def wheelset_offsets_m(self) -> tuple[float, float, float, float]:
        """Distance of wheelsets 1-4 behind wheelset 1 [m]: (0, 2a, 2L, 2L + 2a)."""
        a2 = 2 * self.bogie_semi_wheelbase_m
        L2 = 2 * self.bogie_semi_spacing_m
        return (0.0, a2, L2, L2 + a2)

    @property
    def kinematic_wavelength_m(self) -> float:
        """Klingel wavelength of a free wheelset, 2 pi sqrt(r0 l / lambda) [m]."""
        return 2 * math.pi * math.sqrt(self.wheel_radius_m * self.contact_semi_distance_m / self.conicity)


@dataclass(frozen=True)
class PolachParams:
    """Polach creep-law parameters for one adhesion level (Polach, Wear 258 (2005) 992-1000).

    mu = mu0 [(1 - A) exp(-B w) + A], w the slip speed [m/s]; kA, kS the
    reduction factors of the adhesion and slip areas.
    """

    mu0: float
    kA: float
    kS: float
    A: float
    B_s_m: float
    paper_mu: float = float("nan")

    def __post_init__(self) -> None:
        if not 0.0 < self.mu0 < 1.0:
            raise ValueError(f"PolachParams.mu0 must be in (0, 1), got {self.mu0!r}")
        if not 0.0 < self.kS <= self.kA <= 1.0:
            raise ValueError(f"PolachParams needs 0 < kS <= kA <= 1, got kA={self.kA!r}, kS={self.kS!r}")
        if not 0.0 < self.A <= 1.0:
            raise ValueError(f"PolachParams.A must be in (0, 1], got {self.A!r}")
        _require_positive(self, "B_s_m", allow_zero=True)


@dataclass(frozen=True)
class AdhesionLevels:
    """The Polach parameter set of each of the four levels."""

    dry: PolachParams
    wet: PolachParams
    low: PolachParams
    very_low: PolachParams

    def __getitem__(self, level: "AdhesionLevel | str | int") -> PolachParams:
        return getattr(self, AdhesionLevel.parse(level).label)

    def as_list(self) -> list[PolachParams]:
        """Parameter sets in level order (index = AdhesionLevel value)."""
        return [self[level] for level in AdhesionLevel]
