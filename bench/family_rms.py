"""RMS table per model-structure family (issue 10; docs/simulator.md "Fleet variation").

For the nominal Mk.3 parameters, every yaw-damper x creep-law family, and then every track spectrum
with the nominal families: RMS of wheelset 1's lateral creep force, creep moment and gravitational
force and of the bogie 1 lateral acceleration (truth), at 200 and 100 km/h, dry and very low,
full-scale irregularity, mean over the sections. Also the linear critical speed of each family.
The nominal friction/polach/b176_low rows are docs/simulator.md's RMS table (bench/simulate.py --rms-table).

    .venv/bin/python bench/family_rms.py [--duration-s 30] [--sections 1001 1002]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pipeline.stages.simulate import build_simulator  # noqa: E402
from railsim.params import CREEP_MODELS, DAMPER_MODELS  # noqa: E402
from railsim.scenarios import AdhesionProfile  # noqa: E402
from railsim.simulator import RunSpec, Simulator  # noqa: E402
from railsim.track import TRACK_SPECTRA  # noqa: E402
from railsim.variants import critical_speeds_kmh  # noqa: E402

COLS = ["ws1_lateral_creep_force_N", "ws1_creep_moment_Nm", "ws1_gravitational_force_N",
        "true_bogie1_lateral_acc_m_s2"]


def table(sim: Simulator, label: str, sections, duration_s: float, spectrum=None, speeds=(200, 100)) -> None:
    specs = [RunSpec(f"t{sec}_{kmh}_{lev}", kmh / 3.6, duration_s, AdhesionProfile.constant(lev), track_seed=sec,
                     track_spectrum=spectrum) for sec in sections for kmh in speeds for lev in ("dry", "very_low")]
    res = sim.simulate(specs)
    for kmh, lev in itertools.product(speeds, ("dry", "very_low")):
        vals = np.array([[np.sqrt(np.mean(r.columns[c] ** 2)) for c in COLS] for r in res
                         if r.spec.run_id.endswith(f"_{kmh}_{lev}")])
        m = vals.mean(axis=0)
        print(f"| {label} | {kmh} | {lev} | {m[0]:.0f} | {m[1]:.0f} | {m[2]:.0f} | {m[3]:.3f} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=30.0, help="recorded time per run [s]")
    ap.add_argument("--sections", type=int, nargs="+", default=[1001, 1002], help="track seeds")
    args = ap.parse_args(argv)
    base = build_simulator()
    print(f"load average {os.getloadavg()[0]:.2f}; sections {args.sections}, {args.duration_s:g} s each, scale 1.0")
    print("| family | km/h | level | Fc [N] | Mc [N m] | Fg [N] | bogie acc [m/s^2] |")
    print("|---|---|---|---|---|---|---|")
    for damper, creep in itertools.product(DAMPER_MODELS, CREEP_MODELS):
        v = dataclasses.replace(base.vehicle, damper_model=damper, creep_model=creep)
        sim = Simulator(v, base.levels, base.settings, base.suite, base.track_spec)
        table(sim, f"{damper}/{creep}", args.sections, args.duration_s)
    # the FRA classes at their passenger speed limits (49 CFR 213.9: 80, 90, 110 mph), fra6 also at 200 km/h
    # as in the default grid; fra4 at 200 km/h leaves the plan-view model's 20 mm range (flange contact)
    speeds = {"fra4": (125,), "fra5": (145,), "fra6": (200, 175)}
    for spectrum in TRACK_SPECTRA:
        table(base, f"friction/polach/{spectrum}", args.sections, args.duration_s, spectrum,
              speeds=speeds.get(spectrum, (200,)))
    print("linear critical speed [km/h] (dry, very low):")
    for damper in DAMPER_MODELS:
        vc = critical_speeds_kmh(dataclasses.replace(base.vehicle, damper_model=damper), base.levels)
        print(f"  {damper}: {vc['dry']:.0f}, {vc['very_low']:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
