"""Simulate Mk.3 runs: one run from flags, or the scenario grid from --config.

Inputs: ``configs/simulate.yaml`` (the grid, :class:`GridConfig`), ``configs/simulator.yaml``
(numerics, :class:`railsim.simulator.SimulatorSettings`), the vehicle and adhesion-level configs.
Outputs: one Parquet file per run in ``--out DIR`` (``<run_id>.parquet``), columns and schema
metadata as docs/contracts.md section 1.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tqdm.auto import tqdm

from pipeline.config import (CONFIG_DIR, DEFAULT_LEVELS, DEFAULT_VEHICLE, load_adhesion_levels, load_config,
                             load_vehicle)
from pipeline.sim_pool import available_cores, simulate_to_files
from pipeline.storage import code_version
from railsim.params import AdhesionLevel
from railsim.scenarios import AdhesionProfile
from railsim.sensors import SensorSuite
from railsim.simulator import RunSpec, Simulator, SimulatorSettings
from railsim.track import TrackSpec

log = logging.getLogger(__name__)

DEFAULT_SIMULATOR = CONFIG_DIR / "simulator.yaml"
DEFAULT_GRID = CONFIG_DIR / "simulate.yaml"
DEFAULT_SENSORS = CONFIG_DIR / "sensors.yaml"
DEFAULT_TRACK = CONFIG_DIR / "track.yaml"


@dataclass(frozen=True)
class GridConfig:
    """The scenario grid (``configs/simulate.yaml``)."""

    duration_s: float
    speeds_kmh: list[float]
    irregularity_scales: list[float]
    scenarios: list[str]
    train_sections: list[str]
    unseen_sections: list[str]
    step_at_s: float = 30.0
    repeat_passes: int = 1
    speed_jitter: float = 0.05
    degrade_fraction: float = 0.05
    track_seed_base: int = 1000
    noise_seed_base: int = 50000

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s!r}")
        for v in self.speeds_kmh:
            if not v > 0:
                raise ValueError(f"speeds_kmh must be positive, got {v!r}")
        for sc in self.irregularity_scales:
            if not sc >= 0:
                raise ValueError(f"irregularity_scales must be non-negative, got {sc!r}")
        for name in self.scenarios:
            parse_scenario(name)
        if not 0 <= self.speed_jitter < 0.5:
            raise ValueError(f"speed_jitter must be in [0, 0.5), got {self.speed_jitter!r}")
        if self.repeat_passes < 0:
            raise ValueError(f"repeat_passes must be >= 0, got {self.repeat_passes!r}")
        for s in list(self.train_sections) + list(self.unseen_sections):
            _section_number(s)


def _section_number(section: str) -> int:
    digits = "".join(ch for ch in section if ch.isdigit())
    if not digits or not section.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"section {section!r}: expected a name like S01 (letters then digits)")
    return int(digits)


def parse_scenario(name: str) -> dict:
    """Scenario name -> details: ``constant_<level>``, ``step_<level>_to_<level>``, ``varying``."""
    if name == "varying":
        return {"kind": "varying"}
    if name.startswith("constant_"):
        return {"kind": "constant", "level": AdhesionLevel.parse(name[len("constant_"):]).label}
    if name.startswith("step_") and "_to_" in name:
        a, b = name[len("step_"):].split("_to_", 1)
        return {"kind": "step", "level": AdhesionLevel.parse(a).label, "step_to": AdhesionLevel.parse(b).label}
    raise ValueError(f"unknown scenario {name!r}: expected constant_<level>, step_<level>_to_<level> or varying")


def make_profile(details: dict, step_at_s: float = 30.0, length_m: float = 5000.0, seed: int = 0):
    """The ``railsim.scenarios.AdhesionProfile`` of a scenario (``varying``: seeded by ``seed``)."""
    kind = details["kind"]
    if kind == "constant":
        return AdhesionProfile.constant(details["level"])
    if kind == "step":
        return AdhesionProfile.step(details["level"], details["step_to"], at_s=step_at_s)
    return AdhesionProfile.varying(np.random.default_rng(seed), length_m=length_m)


def _profile_length_m(speed_kmh: float, duration_s: float) -> float:
    return 500.0 + 1.1 * speed_kmh / 3.6 * duration_s


def run_id_for(section: str, pass_index: int, scenario: str, speed_kmh: float, scale: float) -> str:
    """Hive-safe run id, e.g. ``S01_p1_constant_dry_200kmh_sc100``."""
    return f"{section}_p{pass_index}_{scenario}_{speed_kmh:.0f}kmh_sc{round(scale * 100):03d}"


def grid_specs(cfg: GridConfig) -> list[RunSpec]:
    """All RunSpecs of the grid (reference, condition and repeat passes)."""
    specs: list[RunSpec] = []
    counter = 0

    def add(section, pass_index, scenario, kmh, scale, speed_factor=1.0, degrade=0.0):
        nonlocal counter
        counter += 1
        details = parse_scenario(scenario)
        if details["kind"] == "step":
            details["step_at_s"] = cfg.step_at_s
        kseed = cfg.track_seed_base + _section_number(section)
        specs.append(RunSpec(
            run_id=run_id_for(section, pass_index, scenario, kmh, scale),
            speed_m_s=kmh / 3.6 * speed_factor, duration_s=cfg.duration_s,
            profile=make_profile(details, cfg.step_at_s, length_m=_profile_length_m(kmh, cfg.duration_s),
                                 seed=kseed * 1000 + pass_index), irregularity_scale=scale,
            track_seed=kseed, noise_seed=cfg.noise_seed_base + counter, section=section,
            pass_index=pass_index, scenario=scenario, degrade_fraction=degrade,
            degrade_seed=kseed * 100 + pass_index, extra={"scenario_details": details}))

    for section in list(cfg.train_sections) + list(cfg.unseen_sections):
        # Every pass after the reference runs at a slightly different speed over a slightly changed
        # track, as a fleet's later runs do: a model trained only on passes identical to their
        # reference learns "any difference = low adhesion" (seen: repeat_track macro-F1 0.18 for the CNN).
        jit = np.random.default_rng(cfg.track_seed_base + _section_number(section))
        for kmh in cfg.speeds_kmh:
            for scale in cfg.irregularity_scales:
                add(section, 0, "constant_dry", kmh, scale)
                for sc in cfg.scenarios:
                    add(section, 1, sc, kmh, scale,
                        speed_factor=1.0 + jit.uniform(-cfg.speed_jitter, cfg.speed_jitter),
                        degrade=cfg.degrade_fraction)
        if section in cfg.train_sections:
            for p in range(2, 2 + cfg.repeat_passes):
                for kmh in cfg.speeds_kmh:
                    for scale in cfg.irregularity_scales:
                        for sc in cfg.scenarios:
                            add(section, p, sc, kmh, scale,
                                speed_factor=1.0 + jit.uniform(-cfg.speed_jitter, cfg.speed_jitter),
                                degrade=cfg.degrade_fraction)
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise ValueError("simulate grid: duplicate run ids (repeated speeds, scales or scenarios in the config?)")
    return specs


def single_spec(speed_kmh: float, level: str, duration_s: float, seed: int, scale: float,
                step_to: str | None = None, step_at_s: float | None = None,
                track_seed_base: int = 1000) -> RunSpec:
    """The RunSpec of a run given on the command line.

    ``seed`` k names section ``S<k>`` and uses the grid's track seed for it
    (``track_seed_base + k``), so a single run covers the same track as the grid's section.
    """
    if seed < 0:
        raise ValueError(f"--seed must be a non-negative section number, got {seed!r}")
    if not speed_kmh > 0:
        raise ValueError(f"--speed-kmh must be positive, got {speed_kmh!r}")
    lev = AdhesionLevel.parse(level).label
    if step_to is not None:
        if step_at_s is None:
            raise ValueError("--step-to needs --step-at-s")
        scenario = f"step_{lev}_to_{AdhesionLevel.parse(step_to).label}"
    else:
        scenario = f"constant_{lev}"
    details = parse_scenario(scenario)
    if step_to is not None:
        details["step_at_s"] = step_at_s
    section = f"S{seed:02d}"
    return RunSpec(run_id=run_id_for(section, 1, scenario, speed_kmh, scale), speed_m_s=speed_kmh / 3.6,
                   duration_s=duration_s,
                   profile=make_profile(details, step_at_s or 0.0, _profile_length_m(speed_kmh, duration_s), seed),
                   irregularity_scale=scale, track_seed=track_seed_base + seed, noise_seed=seed + 7919,
                   section=section,
                   pass_index=1, scenario=scenario, extra={"scenario_details": details})


def run(specs: list[RunSpec], simulator: Simulator, out_dir: str | Path, show_progress: bool = True,
        workers: int = 1) -> list[Path]:
    """Simulate ``specs`` on ``workers`` processes and write one Parquet file per run into ``out_dir``.

    Each file is written atomically as soon as its run is finished; an unstable run raises before
    any file of its batch is written. The files do not depend on ``workers`` (pipeline.sim_pool).
    """
    bar = tqdm(total=len(specs), desc="simulate", unit="run", disable=None if show_progress else True, leave=False)
    try:
        return simulate_to_files(specs, simulator, out_dir, code_version(), workers, on_batch=bar.update)
    finally:
        bar.close()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="grid config (configs/simulate.yaml); overrides the single-run flags")
    p.add_argument("--out", type=Path, required=True, help="output folder for the run files")
    p.add_argument("--speed-kmh", type=float, default=200.0, help="vehicle speed [km/h] (default: %(default)s)")
    p.add_argument("--level", default="dry", help="adhesion level: dry|wet|low|very_low (default: %(default)s)")
    p.add_argument("--step-to", default=None, help="level after a step (with --step-at-s)")
    p.add_argument("--step-at-s", type=float, default=None, help="time of the step [s] (required with --step-to)")
    p.add_argument("--duration-s", type=float, default=60.0, help="simulated time [s] (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1,
                   help="track section k (S<k>, the grid's irregularity seed for it) (default: %(default)s)")
    p.add_argument("--irregularity-scale", type=float, default=1.0,
                   help="track irregularity scale: 1.0 full, 0.5 half (default: %(default)s)")
    p.add_argument("--simulator-config", type=Path, default=DEFAULT_SIMULATOR, help="numerics (configs/simulator.yaml)")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE, help="vehicle parameters (configs/vehicles/mk3.yaml)")
    p.add_argument("--levels", type=Path, default=DEFAULT_LEVELS, help="Polach parameters (configs/adhesion_levels.yaml)")
    p.add_argument("--sensors", type=Path, default=DEFAULT_SENSORS, help="sensor noise (configs/sensors.yaml)")
    p.add_argument("--track", type=Path, default=DEFAULT_TRACK, help="irregularity band (configs/track.yaml)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: every core this process may use); the output does not depend on it")


def build_simulator(vehicle_path=DEFAULT_VEHICLE, levels_path=DEFAULT_LEVELS,
                    simulator_path=DEFAULT_SIMULATOR, sensors_path=DEFAULT_SENSORS,
                    track_path=DEFAULT_TRACK) -> Simulator:
    """Simulator from the config files (vehicle, adhesion levels, numerics, sensor noise, track).

    The spectrum level and the calibrated irregularity amplitude factor live in configs/track.yaml only.
    """
    settings = load_config(SimulatorSettings, simulator_path)
    suite = load_config(SensorSuite, sensors_path)
    track = load_config(TrackSpec, track_path)
    return Simulator(load_vehicle(vehicle_path), load_adhesion_levels(levels_path), settings, suite, track)


def run_cli(args: argparse.Namespace) -> int:
    sim = build_simulator(args.vehicle, args.levels, args.simulator_config, args.sensors, args.track)
    if args.config is not None:
        specs = grid_specs(load_config(GridConfig, args.config))
    else:
        if not args.duration_s > 0:
            raise ValueError(f"--duration-s must be positive, got {args.duration_s!r}")
        specs = [single_spec(args.speed_kmh, args.level, args.duration_s, args.seed, args.irregularity_scale,
                             args.step_to, args.step_at_s)]
    workers = available_cores() if args.workers is None else args.workers
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers!r}")
    paths = run(specs, sim, args.out, workers=workers)
    log.info("wrote %d run files to %s", len(paths), args.out)
    print(f"adhesion simulate: wrote {len(paths)} run file(s) to {args.out}")
    return 0
