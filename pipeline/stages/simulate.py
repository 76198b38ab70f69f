"""Simulate Mk.3 runs: one run from flags, or the scenario grid from --config.

Inputs: ``configs/simulate.yaml`` (the grid, :class:`GridConfig`), ``configs/simulator.yaml``
(numerics, :class:`railsim.simulator.SimulatorSettings`), the vehicle and adhesion-level configs.
Outputs: one Parquet file per run in ``--out DIR`` (``<run_id>.parquet``), columns and schema
metadata as docs/contracts.md section 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tqdm.auto import tqdm

from pipeline.config import (CONFIG_DIR, DEFAULT_LEVELS, DEFAULT_VEHICLE, load_adhesion_levels, load_config,
                             load_vehicle, repo_path)
from pipeline.sim_pool import available_cores, simulate_to_files
from pipeline.storage import code_version, write_text_atomic
from railsim.params import AdhesionLevel
from railsim.scenarios import AdhesionProfile
from railsim.sensors import SensorSuite
from railsim.simulator import RunSpec, SimulationError, Simulator, SimulatorSettings
from railsim.track import TRACK_SPECTRA, TrackSpec
from railsim.variants import VariantRanges, draw_vehicle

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
    # the fleet (issue 10; docs/simulator.md "Fleet variation"): every run is driven by one vehicle
    fleet_size: int = 0                  # drawn vehicles <class>-001.. (configs/variants.yaml); 0: nominal only
    include_nominal: bool = True         # the nominal vehicle <class>-000 is one of the fleet
    variants: str = "configs/variants.yaml"
    fleet_seed: int = 4242               # seed of which fleet vehicle drives each run
    track_spectra: list[str] = field(default_factory=list)  # by section number, cyclic; empty: configs/track.yaml's
    speed_range_kmh: list[float] = field(default_factory=list)  # [lo, hi]: continuous speeds instead of speeds_kmh
    scale_range: list[float] = field(default_factory=list)      # [lo, hi]: continuous scales instead of the list
    cells_per_section: int = 0           # with the ranges: (speed, scale) cells drawn per section
    spectrum_limits: dict[str, list[float]] = field(default_factory=dict)  # spectrum -> [max km/h, max scale]
    #: [km/h, scale] cells run on the training sections for the interpolated_conditions split only (a dry
    #: reference pass and pass 1 of every scenario; configs/splits.yaml's bands keep them out of training)
    interpolated_cells: list[list[float]] = field(default_factory=list)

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
        if self.fleet_size < 0 or (self.fleet_size == 0 and not self.include_nominal):
            raise ValueError(f"fleet_size must be >= 0 (and > 0 without the nominal vehicle), got {self.fleet_size!r}")
        for sp in self.track_spectra:
            if sp not in TRACK_SPECTRA:
                raise ValueError(f"track_spectra: unknown spectrum {sp!r}, expected one of {', '.join(TRACK_SPECTRA)}")
        for name, lo_min in (("speed_range_kmh", 1e-9), ("scale_range", 0.0)):
            rng = getattr(self, name)
            if rng and (len(rng) != 2 or not lo_min <= rng[0] <= rng[1]):
                raise ValueError(f"{name} must be [low, high] with {lo_min:g} <= low <= high, got {rng!r}")
        for sp, lim in self.spectrum_limits.items():
            if sp not in TRACK_SPECTRA or len(lim) != 2 or not (lim[0] > 0 and lim[1] >= 0):
                raise ValueError(f"spectrum_limits.{sp}: expected a spectrum of {', '.join(TRACK_SPECTRA)} "
                                 f"-> [max speed km/h > 0, max scale >= 0], got {lim!r}")
        for cell in self.interpolated_cells:
            if len(cell) != 2 or not (cell[0] > 0 and cell[1] >= 0):
                raise ValueError(f"interpolated_cells: expected [speed km/h > 0, scale >= 0], got {cell!r}")
        if bool(self.speed_range_kmh) != bool(self.scale_range) or bool(self.speed_range_kmh) != (
                self.cells_per_section > 0):
            raise ValueError("speed_range_kmh, scale_range and cells_per_section > 0 go together (continuous cells)")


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


def run_id_for(section: str, pass_index: int, scenario: str, speed_kmh: float, scale: float,
               cell: int | None = None) -> str:
    """Hive-safe run id, e.g. ``S01_p1_constant_dry_200kmh_sc100`` (continuous cells: ``..._sc087_c03``)."""
    rid = f"{section}_p{pass_index}_{scenario}_{speed_kmh:.0f}kmh_sc{round(scale * 100):03d}"
    return rid if cell is None else f"{rid}_c{cell:02d}"


def build_fleet(cfg: GridConfig, vehicle=None, levels=None) -> list:
    """The grid's fleet: ``railsim.variants.VehicleVariant`` of the nominal vehicle (if included) and 1..fleet_size.

    Each drawn vehicle is the deterministic draw of its number (configs/variants.yaml), checked for
    its linear critical speed against the adhesion levels.
    """
    vehicle = load_vehicle() if vehicle is None else vehicle
    levels = load_adhesion_levels() if levels is None else levels
    ranges = load_config(VariantRanges, repo_path(cfg.variants))
    numbers = ([0] if cfg.include_nominal else []) + list(range(1, cfg.fleet_size + 1))
    return [draw_vehicle(vehicle, ranges, n, levels) for n in numbers]


def _cells(cfg: GridConfig, k: int, spectrum: str | None) -> list[tuple[float, float, int | None]]:
    """(speed [km/h], irregularity scale, cell index) of section number ``k``: the lists' product or seeded draws.

    Continuous draws stay within the section spectrum's ``spectrum_limits`` (an FRA class's speed limit).
    """
    if not cfg.cells_per_section:
        return [(kmh, scale, None) for kmh in cfg.speeds_kmh for scale in cfg.irregularity_scales]
    rng = np.random.default_rng([cfg.track_seed_base, k, 1])
    max_kmh, max_scale = cfg.spectrum_limits.get(spectrum or "", (np.inf, np.inf))
    v_lo, v_hi = cfg.speed_range_kmh[0], min(cfg.speed_range_kmh[1], max_kmh)
    s_lo, s_hi = cfg.scale_range[0], min(cfg.scale_range[1], max_scale)
    if v_hi < v_lo or s_hi < s_lo:
        raise ValueError(f"section S{k:02d}: spectrum_limits of {spectrum} exclude speed_range_kmh / scale_range")
    return [(float(rng.uniform(v_lo, v_hi)), float(rng.uniform(s_lo, s_hi)), c) for c in range(cfg.cells_per_section)]


def _spectrum(cfg: GridConfig, k: int) -> str | None:
    """Track-spectrum family of section number ``k`` (None: configs/track.yaml's)."""
    return cfg.track_spectra[(k - 1) % len(cfg.track_spectra)] if cfg.track_spectra else None


def grid_specs(cfg: GridConfig, vehicle=None, levels=None) -> list[RunSpec]:
    """All RunSpecs of the grid (reference, condition and repeat passes).

    With a fleet (``fleet_size`` > 0) every run, the reference passes included, is driven by a
    vehicle drawn from the fleet for it (seeded by ``fleet_seed`` and the section), so a section's
    dry reference comes from another vehicle of the class than most of its condition runs, as in a
    real reference library. ``vehicle`` and ``levels`` default to the config files.
    """
    specs: list[RunSpec] = []
    counter = 0
    fleet = build_fleet(cfg, vehicle, levels) if cfg.fleet_size > 0 else [None]
    pick = None

    def add(section, pass_index, scenario, kmh, scale, speed_factor=1.0, degrade=0.0, cell=None):
        nonlocal counter
        counter += 1
        details = parse_scenario(scenario)
        if details["kind"] == "step":
            details["step_at_s"] = cfg.step_at_s
        k = _section_number(section)
        kseed = cfg.track_seed_base + k
        spectrum = _spectrum(cfg, k)
        car = fleet[int(pick.integers(len(fleet)))] if len(fleet) > 1 else fleet[0]
        specs.append(RunSpec(
            run_id=run_id_for(section, pass_index, scenario, kmh, scale, cell),
            speed_m_s=kmh / 3.6 * speed_factor, duration_s=cfg.duration_s,
            profile=make_profile(details, cfg.step_at_s, length_m=_profile_length_m(kmh, cfg.duration_s),
                                 seed=kseed * 1000 + pass_index), irregularity_scale=scale,
            track_seed=kseed, noise_seed=cfg.noise_seed_base + counter, section=section,
            pass_index=pass_index, scenario=scenario, degrade_fraction=degrade,
            degrade_seed=kseed * 100 + pass_index, extra={"scenario_details": details},
            vehicle=car, track_spectrum=spectrum))

    def add_cell(section, kmh, scale, jit, cell=None):
        """A cell's dry reference pass (0) and pass 1 of every scenario, at jittered speeds over a degraded track."""
        add(section, 0, "constant_dry", kmh, scale, cell=cell)
        for sc in cfg.scenarios:
            add(section, 1, sc, kmh, scale, speed_factor=1.0 + jit.uniform(-cfg.speed_jitter, cfg.speed_jitter),
                degrade=cfg.degrade_fraction, cell=cell)

    for section in list(cfg.train_sections) + list(cfg.unseen_sections):
        # Every pass after the reference runs at a slightly different speed over a slightly changed
        # track, as a fleet's later runs do: a model trained only on passes identical to their
        # reference learns "any difference = low adhesion" (seen: repeat_track macro-F1 0.18 for the CNN).
        k = _section_number(section)
        jit = np.random.default_rng(cfg.track_seed_base + k)
        pick = np.random.default_rng([cfg.fleet_seed, k])
        cells = _cells(cfg, k, _spectrum(cfg, k))
        for kmh, scale, cell in cells:
            add_cell(section, kmh, scale, jit, cell)
        if section in cfg.train_sections:
            for p in range(2, 2 + cfg.repeat_passes):
                for kmh, scale, cell in cells:
                    for sc in cfg.scenarios:
                        add(section, p, sc, kmh, scale,
                            speed_factor=1.0 + jit.uniform(-cfg.speed_jitter, cfg.speed_jitter),
                            degrade=cfg.degrade_fraction, cell=cell)
    # Conditions between the trained ones (the interpolated_conditions split), after every other run so that
    # those keep their seeds: each training section at each cell, its own dry reference pass and pass 1.
    for section in cfg.train_sections if cfg.interpolated_cells else []:
        k = _section_number(section)
        jit = np.random.default_rng([cfg.track_seed_base + k, 2])
        pick = np.random.default_rng([cfg.fleet_seed, k, 2])
        for kmh, scale in cfg.interpolated_cells:
            add_cell(section, float(kmh), float(scale), jit)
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


#: the runs an ``--unstable set-aside`` call did not write, one JSON object a line (ingest reads no .jsonl)
REJECTED_FILE = "rejected_runs.jsonl"


def run(specs: list[RunSpec], simulator: Simulator, out_dir: str | Path, show_progress: bool = True,
        workers: int = 1, set_aside: list | None = None) -> list[Path]:
    """Simulate ``specs`` on ``workers`` processes and write one Parquet file per run into ``out_dir``.

    Each file is written atomically as soon as its run is finished; an unstable run raises before
    any file of its batch is written, or, with a ``set_aside`` list, is appended to it as
    ``(run_id, reason)`` while the other runs are written. The files do not depend on ``workers``
    (pipeline.sim_pool).
    """
    bar = tqdm(total=len(specs), desc="simulate", unit="run", disable=None if show_progress else True, leave=False)
    # the kernel integrates a batch of mixed vehicles and families in one pass: no reordering by vehicle
    try:
        return simulate_to_files(specs, simulator, out_dir, code_version(), workers, on_batch=bar.update,
                                 set_aside=set_aside)
    finally:
        bar.close()


def write_rejected(rejected: list[tuple[str, str]], out_dir: str | Path) -> Path | None:
    """``<out_dir>/rejected_runs.jsonl`` (atomically): each run set aside and the simulator's reason; an
    earlier list is removed when nothing was set aside this time (the folder says what this call did)."""
    path = Path(out_dir) / REJECTED_FILE
    if not rejected:
        path.unlink(missing_ok=True)
        return None
    lines = [json.dumps({"run_id": rid, "reason": reason}) for rid, reason in rejected]
    return write_text_atomic("\n".join(lines) + "\n", path)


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
    p.add_argument("--vehicle-number", type=int, default=0,
                   help="fleet vehicle n (mk3-<n>, the draw of --variants); 0: the nominal vehicle (default: %(default)s)")
    p.add_argument("--variants", type=Path, default=CONFIG_DIR / "variants.yaml",
                   help="fleet scatter and families (configs/variants.yaml)")
    p.add_argument("--track-spectrum", default=None,
                   help=f"track spectrum family: {'|'.join(TRACK_SPECTRA)} (default: configs/track.yaml's)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: every core this process may use); the output does not depend on it")
    p.add_argument("--unstable", choices=("fail", "set-aside"), default="fail",
                   help="a run that leaves the model's range (wheelset beyond the flange-free 20 mm, or NaN): "
                        "fail the whole call (default), or write the other runs and list it in "
                        f"<out>/{REJECTED_FILE} with the reason")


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
        specs = grid_specs(load_config(GridConfig, args.config), sim.vehicle, sim.levels)
    else:
        if not args.duration_s > 0:
            raise ValueError(f"--duration-s must be positive, got {args.duration_s!r}")
        spec = single_spec(args.speed_kmh, args.level, args.duration_s, args.seed, args.irregularity_scale,
                           args.step_to, args.step_at_s)
        if args.vehicle_number < 0:
            raise ValueError(f"--vehicle-number must be >= 0, got {args.vehicle_number!r}")
        if args.track_spectrum is not None and args.track_spectrum not in TRACK_SPECTRA:
            raise ValueError(f"--track-spectrum {args.track_spectrum!r}: expected one of {', '.join(TRACK_SPECTRA)}")
        car = (draw_vehicle(sim.vehicle, load_config(VariantRanges, args.variants), args.vehicle_number, sim.levels)
               if args.vehicle_number else None)
        specs = [dataclasses.replace(spec, vehicle=car, track_spectrum=args.track_spectrum)]
    workers = available_cores() if args.workers is None else args.workers
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers!r}")
    rejected: list | None = [] if args.unstable == "set-aside" else None
    try:
        paths = run(specs, sim, args.out, workers=workers, set_aside=rejected)
    except SimulationError as exc:
        raise SimulationError(f"{exc} (--unstable set-aside writes the other runs and lists these in "
                              f"{Path(args.out) / REJECTED_FILE})") from None
    log.info("wrote %d run files to %s", len(paths), args.out)
    print(f"adhesion simulate: wrote {len(paths)} run file(s) to {args.out}")
    if rejected is not None:
        listed = write_rejected(rejected, args.out)
        if listed is not None:
            print(f"adhesion simulate: set aside {len(rejected)} unstable run(s) ({', '.join(r for r, _ in rejected[:5])}"
                  f"{' ...' if len(rejected) > 5 else ''}): reasons in {listed}")
    return 0
