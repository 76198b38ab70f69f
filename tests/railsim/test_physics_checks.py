"""Physics checks of the nonlinear simulator (docs/simulator.md), short runs."""

import numpy as np
import pytest

from railsim.scenarios import AdhesionProfile
from railsim.sensors import SensorSuite, measure
from railsim.simulator import SENSOR_CHANNELS, RunSpec, Simulator, SimulatorSettings


@pytest.fixture(scope="module", params=["numba", "numpy"])
def sim(vehicle, levels, request):
    """The simulator on the compiled kernel and on the numpy reference path: both must pass."""
    from pipeline.config import CONFIG_DIR, load_config

    suite = load_config(SensorSuite, CONFIG_DIR / "sensors.yaml")
    return Simulator(vehicle, levels, SimulatorSettings(settle_s=0.5, batch_size=8, engine=request.param), suite)


def test_stable_at_200_kmh_in_every_level_nonlinear(sim):
    """docs/simulator.md: a 200 km/h run in each level stays bounded (and a kicked vehicle on smooth track decays)."""
    specs = [RunSpec(f"r{lev}", 200 / 3.6, 3.0, AdhesionProfile.constant(lev), irregularity_scale=1.0,
                     track_seed=11) for lev in range(4)]
    res = sim.simulate(specs)
    for r in res:
        y = r.columns["true_ws1_lateral_disp_m"]
        assert np.all(np.isfinite(y))
        assert np.max(np.abs(y - r.columns["track_alignment_m"])) < 5e-3  # far inside the ~7 mm flange gap
    # decay from an initial kick on perfect track (irregularity scale 0), every level
    X = np.zeros((30, 4))
    X[6:10] = 2e-3  # 2 mm wheelset lateral offsets
    specs0 = [RunSpec(f"k{lev}", 200 / 3.6, 4.0, AdhesionProfile.constant(lev), irregularity_scale=0.0)
              for lev in range(4)]
    end = sim.simulate_batch(specs0, record=False, x0=X)
    assert np.max(np.abs(end[6:14])) < 2e-4  # decayed by more than 10x in 4.5 s


def test_streamed_filter_matches_sensors_measure_on_the_full_record(sim, rng):
    """Two routes: the simulator's chunked filter + linearity against measure() on the whole 1 kHz series."""
    from railsim import simulator as S

    spec = RunSpec("two_routes", 150 / 3.6, 1.5, AdhesionProfile.constant("wet"), noise_seed=5)
    res = sim.simulate_batch([spec], keep_raw=True)[0]
    rec = sim.last_raw_record  # 1 kHz noise-free record of the run kept for this check
    truth = {name: rec[:, S._RI[src], 0][None, :] for name, (src, _) in SENSOR_CHANNELS.items()}
    kinds = {name: kind for name, (_, kind) in SENSOR_CHANNELS.items()}
    # the channels of the first release draw from the run's noise seed in sorted order; each later
    # channel (S.LATE_CHANNELS) from its own stream [seed, i], so the older channels are unchanged
    early = {n: k for n, k in kinds.items() if n not in S.LATE_CHANNELS}
    measured, true = measure({n: truth[n] for n in early}, early, sim.suite, 1000.0, np.random.default_rng(5))
    for i, name in enumerate(S.LATE_CHANNELS, start=1):
        m, t = measure({name: truth[name]}, {name: kinds[name]}, sim.suite, 1000.0, np.random.default_rng([5, i]))
        measured.update(m)
        true.update(t)
    for name in SENSOR_CHANNELS:
        np.testing.assert_allclose(res.columns[f"true_{name}"], true[name][0], rtol=1e-5,
                                   atol=1e-6 * np.abs(true[name]).max())
        q = sim.suite[kinds[name]].quantisation
        np.testing.assert_allclose(res.columns[name], measured[name][0], rtol=1e-5,
                                   atol=max(q, 1e-6 * np.abs(measured[name]).max()))
