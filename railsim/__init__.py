"""railsim: plan-view 14-DOF Mk.3 coach simulator (pure numerics, no file I/O).

Layers: parameter dataclasses (:mod:`railsim.params`); parts (contact, creep, track,
sensors, scenarios; the fleet's per-vehicle draws and model families, :mod:`railsim.variants`); the model (:mod:`railsim.dynamics` right-hand side,
:mod:`railsim.integrate` RK4, :mod:`railsim.linear` eigen-analysis); the batch
simulator (:mod:`railsim.simulator`).

Example
-------
>>> from pipeline.config import load_vehicle, load_adhesion_levels
>>> from railsim import Simulator, SimulatorSettings, RunSpec
>>> from railsim.scenarios import AdhesionProfile
>>> sim = Simulator(load_vehicle(), load_adhesion_levels(), SimulatorSettings(settle_s=0.2))
>>> res = sim.simulate([RunSpec("demo", 200 / 3.6, 0.2, AdhesionProfile.constant("dry"))])
>>> res[0].to_frame().shape[0]
20
"""

from railsim.dynamics import N_STATES, CreepInputs, PlanViewModel
from railsim.params import AdhesionLevel, AdhesionLevels, PolachParams, VehicleParams
from railsim.simulator import RunResult, RunSpec, SimulationError, Simulator, SimulatorSettings

__all__ = [
    "AdhesionLevel", "AdhesionLevels", "PolachParams", "VehicleParams",
    "PlanViewModel", "CreepInputs", "N_STATES",
    "Simulator", "SimulatorSettings", "RunSpec", "RunResult", "SimulationError",
]
