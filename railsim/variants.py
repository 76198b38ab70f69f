"""Per-vehicle parameter scatter and model-structure families of a fleet class (issue 10).

Pure numerics: ``pipeline.config`` reads :class:`VariantRanges` from ``configs/variants.yaml``
(every range with its source there). :func:`draw_vehicle` turns a vehicle number into one
deterministic :class:`VehicleVariant` (the same number and ranges give the same vehicle in every
process and on every machine): the scattered :class:`railsim.params.VehicleParams`, its yaw-damper
and creep-law families, and the factors on its sensors' noise densities and bias spreads.

A drawn vehicle whose linear critical speed (dry and very low, the model's own damper
linearisation, :mod:`railsim.linear`) is below ``min_critical_speed_kmh`` is drawn again from the
same generator: a fleet does not run a coach that hunts within its speed range (it is reprofiled),
and a hunting run would end in flange contact, which the plan-view model does not have.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

import numpy as np

from railsim.contact import contact_patch
from railsim.dynamics import PlanViewModel
from railsim.linear import creep_slope_factor, critical_speed_m_s
from railsim.params import CREEP_MODELS, DAMPER_MODELS, AdhesionLevels, VehicleParams

__all__ = ["NOMINAL_NUMBER", "SENSOR_KINDS_SCATTERED", "VariantRanges", "VehicleVariant", "draw_vehicle",
           "nominal_variant", "vehicle_id"]

NOMINAL_NUMBER = 0
SENSOR_KINDS_SCATTERED = ("acc", "gyro", "disp", "vel", "yaw")

_MASSES = ("body_mass_kg", "body_yaw_inertia_kg_m2", "bogie_mass_kg", "bogie_yaw_inertia_kg_m2",
           "wheelset_mass_kg", "wheelset_yaw_inertia_kg_m2")
_PRIMARY_K = ("primary_longitudinal_stiffness_N_m", "primary_lateral_stiffness_N_m",
              "bush_longitudinal_stiffness_N_m", "bush_lateral_stiffness_N_m")
_SECONDARY_K = ("secondary_lateral_stiffness_N_m", "secondary_yaw_stiffness_Nm_rad", "yaw_damper_stiffness_N_m",
                "yaw_damper_series_stiffness_N_m")
_DAMPERS = ("secondary_lateral_damping_N_s_m", "bush_longitudinal_damping_N_s_m", "bush_lateral_damping_N_s_m",
            "yaw_damper_breakout_N", "yaw_damper_damping_N_s_m")


@dataclass(frozen=True)
class VariantRanges:
    """Scatter of a fleet class (``configs/variants.yaml``); relative ranges are half-widths of a uniform draw.

    Attributes
    ----------
    class_name : str
        Fleet class; vehicle ids are ``<class_name>-<number:03d>``.
    seed_base : int
        ``variant_seed`` of vehicle n is ``seed_base + n`` (n >= 1; the nominal vehicle 0 has seed 0).
    mass_inertia_rel, primary_stiffness_rel, secondary_stiffness_rel, damper_rel : float
        +- share of each mass/inertia, primary stiffness, secondary stiffness (including the yaw
        damper's series stiffnesses), damper coefficient (including the friction breakout force) [-].
    wheel_radius_m, conicity : list of float
        [low, high] of the uniform draws [m, -].
    accelerometer_offset_m : float
        +- shift of the bogie accelerometer along the bogie from its nominal place [m].
    noise_density_factor, bias_std_factor : list of float
        [low, high] of the log-uniform factor on each sensor kind's noise density and bias spread [-].
    damper_models, creep_models : list of str
        Families drawn vehicles take (``family_assignment``).
    family_assignment : str
        ``cycle``: vehicle n gets damper_models[(n - 1) % n_d] and creep_models[((n - 1) // n_d) % n_c]
        (every combination once in the first n_d n_c vehicles); ``random``: uniform from the generator.
    min_critical_speed_kmh : float
        A draw with a lower linear critical speed (dry or very low) is drawn again [km/h].
    max_redraws : int
        Give up (ValueError naming the vehicle) after this many draws.
    """

    class_name: str = "mk3"
    seed_base: int = 7000
    mass_inertia_rel: float = 0.10
    primary_stiffness_rel: float = 0.30
    secondary_stiffness_rel: float = 0.30
    damper_rel: float = 0.50
    wheel_radius_m: list[float] = field(default_factory=lambda: [0.420, 0.457])
    conicity: list[float] = field(default_factory=lambda: [0.05, 0.40])
    accelerometer_offset_m: float = 0.5
    noise_density_factor: list[float] = field(default_factory=lambda: [0.5, 3.0])
    bias_std_factor: list[float] = field(default_factory=lambda: [0.5, 3.0])
    damper_models: list[str] = field(default_factory=lambda: list(DAMPER_MODELS))
    creep_models: list[str] = field(default_factory=lambda: list(CREEP_MODELS))
    family_assignment: str = "cycle"
    min_critical_speed_kmh: float = 240.0
    max_redraws: int = 200

    def __post_init__(self) -> None:
        for name in ("mass_inertia_rel", "primary_stiffness_rel", "secondary_stiffness_rel", "damper_rel"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"VariantRanges.{name} must be in [0, 1), got {getattr(self, name)!r}")
        for name in ("wheel_radius_m", "conicity", "noise_density_factor", "bias_std_factor"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not 0.0 < lo_hi[0] <= lo_hi[1]:
                raise ValueError(f"VariantRanges.{name} must be [low, high] with 0 < low <= high, got {lo_hi!r}")
        for name, known in (("damper_models", DAMPER_MODELS), ("creep_models", CREEP_MODELS)):
            values = getattr(self, name)
            bad = [v for v in values if v not in known]
            if not values or bad:
                raise ValueError(f"VariantRanges.{name}: expected a non-empty list of {', '.join(known)}, "
                                 f"got {values!r}")
        if self.family_assignment not in ("cycle", "random"):
            raise ValueError(f"VariantRanges.family_assignment must be 'cycle' or 'random', "
                             f"got {self.family_assignment!r}")
        if self.accelerometer_offset_m < 0 or self.max_redraws < 1 or self.seed_base < 1:
            raise ValueError("VariantRanges: accelerometer_offset_m >= 0, max_redraws >= 1, seed_base >= 1 needed")


def vehicle_id(class_name: str, number: int) -> str:
    """``mk3-007`` from class ``mk3`` and number 7."""
    return f"{class_name}-{int(number):03d}"


@dataclass(frozen=True, eq=False)
class VehicleVariant:
    """One vehicle of the fleet: its parameters, families and sensor factors.

    Attributes
    ----------
    vehicle_id : str
    number : int
    params : VehicleParams
        The drawn parameter set (its ``damper_model`` and ``creep_model`` are the families).
    variant_seed : int
        Seed of the draw (0: the nominal vehicle, nothing drawn).
    noise_density_factor, bias_std_factor : dict[str, float]
        Factor per sensor kind.
    drawn : dict
        The drawn values (parameter name -> value), for ``vehicle_params_json``.
    """

    vehicle_id: str
    number: int
    params: VehicleParams
    variant_seed: int
    noise_density_factor: dict
    bias_std_factor: dict
    drawn: dict

    @property
    def damper_model(self) -> str:
        return self.params.damper_model

    @property
    def creep_model(self) -> str:
        return self.params.creep_model

    def sensor_suite(self, base):
        """``base`` (a ``railsim.sensors.SensorSuite``) with this vehicle's noise densities and bias spreads."""
        if not self.noise_density_factor and not self.bias_std_factor:
            return base
        specs = {}
        for kind in SENSOR_KINDS_SCATTERED:
            spec = base[kind]
            specs[kind] = dataclasses.replace(
                spec, noise_density=spec.noise_density * self.noise_density_factor.get(kind, 1.0),
                bias_std=spec.bias_std * self.bias_std_factor.get(kind, 1.0))
        return dataclasses.replace(base, **specs)

    def params_json(self) -> str:
        """The drawn parameters as a sorted JSON object (the ``vehicle_params_json`` metadata)."""
        return json.dumps(self.drawn, sort_keys=True)


def nominal_variant(vehicle: VehicleParams, class_name: str = "mk3") -> VehicleVariant:
    """The nominal vehicle ``<class>-000``: the config's parameters, nothing scattered."""
    drawn = {f.name: getattr(vehicle, f.name) for f in dataclasses.fields(vehicle) if f.name != "name"}
    return VehicleVariant(vehicle_id(class_name, NOMINAL_NUMBER), NOMINAL_NUMBER, vehicle, 0, {}, {}, drawn)


def _uniform_rel(rng, value: float, rel: float) -> float:
    return float(value * (1.0 + rel * rng.uniform(-1.0, 1.0)))


def _log_uniform(rng, lo_hi) -> float:
    lo, hi = lo_hi
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _families(ranges: VariantRanges, number: int, rng) -> tuple[str, str]:
    nd, nc = len(ranges.damper_models), len(ranges.creep_models)
    if ranges.family_assignment == "cycle":
        k = number - 1
        return ranges.damper_models[k % nd], ranges.creep_models[(k // nd) % nc]
    return ranges.damper_models[int(rng.integers(nd))], ranges.creep_models[int(rng.integers(nc))]


def _one_draw(nominal: VehicleParams, ranges: VariantRanges, number: int, rng) -> tuple[VehicleParams, dict, dict]:
    v = nominal
    new: dict = {}
    for names, rel in ((_MASSES, ranges.mass_inertia_rel), (_PRIMARY_K, ranges.primary_stiffness_rel),
                       (_SECONDARY_K, ranges.secondary_stiffness_rel), (_DAMPERS, ranges.damper_rel)):
        for name in names:
            new[name] = _uniform_rel(rng, getattr(v, name), rel)
    new["wheel_radius_m"] = float(rng.uniform(*ranges.wheel_radius_m))
    new["conicity"] = float(rng.uniform(*ranges.conicity))
    # gravitational stiffness with the conicity: both grow with the contact-angle difference of the
    # profile pair (Wickens 2003, ch. 2), so the nominal ratio K_gy / lambda is kept
    new["gravitational_stiffness_N_m"] = v.gravitational_stiffness_N_m * new["conicity"] / v.conicity
    new["bogie_accelerometer_offset_m"] = float(
        v.bogie_accelerometer_offset_m + ranges.accelerometer_offset_m * rng.uniform(-1.0, 1.0))
    new["damper_model"], new["creep_model"] = _families(ranges, number, rng)
    noise = {k: _log_uniform(rng, ranges.noise_density_factor) for k in SENSOR_KINDS_SCATTERED}
    bias = {k: _log_uniform(rng, ranges.bias_std_factor) for k in SENSOR_KINDS_SCATTERED}
    return dataclasses.replace(v, name=v.name, **new), noise, bias


def critical_speeds_kmh(vehicle: VehicleParams, levels: AdhesionLevels) -> dict[str, float]:
    """Linear critical speed at dry and very low adhesion of a parameter set [km/h] (inf: none below 300 m/s)."""
    model = PlanViewModel(vehicle, contact_patch(vehicle))
    return {name: 3.6 * critical_speed_m_s(model, creep_slope_factor(levels[name]), tol_m_s=0.5)
            for name in ("dry", "very_low")}


def draw_vehicle(nominal: VehicleParams, ranges: VariantRanges, number: int,
                 levels: AdhesionLevels | None = None) -> VehicleVariant:
    """Vehicle ``number`` of the class: a deterministic draw (``number`` 0 is the nominal vehicle).

    Parameters
    ----------
    nominal : VehicleParams
        The class's nominal parameters (``configs/vehicles/mk3.yaml``).
    ranges : VariantRanges
    number : int
        Vehicle number >= 0.
    levels : AdhesionLevels, optional
        For the critical-speed check of each draw; without them no draw is rejected.

    Returns
    -------
    VehicleVariant
        ``drawn`` also records ``critical_speed_dry_kmh``, ``critical_speed_very_low_kmh``,
        ``redraws`` and the sensor factors.
    """
    if number < 0:
        raise ValueError(f"vehicle number must be >= 0, got {number!r}")
    vid = vehicle_id(ranges.class_name, number)
    if number == NOMINAL_NUMBER:
        return dataclasses.replace(nominal_variant(nominal, ranges.class_name), vehicle_id=vid)
    seed = ranges.seed_base + number
    rng = np.random.default_rng(seed)
    for attempt in range(ranges.max_redraws):
        params, noise, bias = _one_draw(nominal, ranges, number, rng)
        vc = critical_speeds_kmh(params, levels) if levels is not None else {}
        if all(v >= ranges.min_critical_speed_kmh for v in vc.values()):
            break
    else:
        raise ValueError(f"vehicle {vid}: no draw in {ranges.max_redraws} with a linear critical speed above "
                         f"{ranges.min_critical_speed_kmh} km/h (configs/variants.yaml ranges too wide?)")
    drawn = {f.name: getattr(params, f.name) for f in dataclasses.fields(params) if f.name != "name"}
    drawn.update({f"noise_density_factor_{k}": noise[k] for k in SENSOR_KINDS_SCATTERED})
    drawn.update({f"bias_std_factor_{k}": bias[k] for k in SENSOR_KINDS_SCATTERED})
    drawn.update({f"critical_speed_{k}_kmh": (v if math.isfinite(v) else None) for k, v in vc.items()})
    drawn["redraws"] = attempt
    return VehicleVariant(vid, number, params, seed, noise, bias, drawn)
