"""The compiled kernel (railsim.kernel) against the numpy reference path and numpy's elementary functions."""

import dataclasses

import numpy as np
import pytest

from railsim.kernel import atan_nonneg, exp_nonpos
from railsim.scenarios import AdhesionProfile
from railsim.simulator import RunSpec, Simulator, SimulatorSettings

# Four runs over the speed range of the grids (60-220 km/h), one per level, full irregularity.
RUNS = [(60, "dry"), (120, "wet"), (200, "low"), (220, "very_low")]


def _sims(vehicle, levels, **kw):
    base = SimulatorSettings(settle_s=0.5, **kw)
    return {eng: Simulator(vehicle, levels, dataclasses.replace(base, engine=eng)) for eng in ("numpy", "numba")}


def _specs(duration_s):
    return [RunSpec(f"k{kmh}_{lev}", kmh / 3.6, duration_s, AdhesionProfile.constant(lev), track_seed=1001 + i,
                    noise_seed=7 + i) for i, (kmh, lev) in enumerate(RUNS)]


def test_atan_and_exp_polynomials_match_numpy():
    # Bounds: Cephes atan.c is good to ~1 ulp; exp(a/256)^256 amplifies the rounding of the
    # degree-11 Taylor sum by 256, so ~3e-14. Written as 4e-16 and 1e-13 (measured 2.2e-16, 3e-14).
    x = np.concatenate([[0.0], np.logspace(-300, 6, 4000), np.linspace(0.0, 5.0, 4001)])
    got = np.array([atan_nonneg(v) for v in x])
    np.testing.assert_allclose(got, np.arctan(x), rtol=4e-16, atol=0)
    a = -np.concatenate([[0.0], np.logspace(-12, np.log10(40.0), 3000), np.linspace(0.0, 40.0, 3001)])
    got = np.array([exp_nonpos(v) for v in a])
    np.testing.assert_allclose(got, np.exp(a), rtol=1e-13, atol=0)
    assert exp_nonpos(-1e4) < 1e-17  # clamped at exp(-40): the Polach term it multiplies is nil


def test_kernel_states_match_numpy_reference(vehicle, levels):
    """Two routes: kernel and numpy path integrate the same 4 runs for 2.5 s; states agree to 1e-11 of their scale."""
    sims = _sims(vehicle, levels)
    specs = _specs(2.0)
    X = {eng: sim.simulate_batch(specs, record=False) for eng, sim in sims.items()}
    scale = np.abs(X["numpy"]).max(axis=1, keepdims=True) + 1e-30
    assert np.all(np.isfinite(X["numba"]))
    assert np.max(np.abs(X["numba"] - X["numpy"]) / scale) < 1e-11  # measured 1.5e-14 (5 s)


def test_kernel_record_and_rms_match_numpy_reference(vehicle, levels):
    """Every output column of the kernel path against the numpy path; RMS of the paper's quantities within 1e-6.

    The issue's bound for a new path is 0.5 % on the RMS table; the kernel is the same arithmetic,
    so it is held to the float32 record's resolution instead.
    """
    sims = _sims(vehicle, levels)
    specs = _specs(3.0)
    res = {eng: sim.simulate(specs) for eng, sim in sims.items()}
    for a, b in zip(res["numpy"], res["numba"]):
        assert list(a.columns) == list(b.columns)
        for name, col in a.columns.items():
            ref = np.asarray(col, dtype=float)
            np.testing.assert_allclose(np.asarray(b.columns[name], dtype=float), ref, rtol=1e-6,
                                       atol=1e-6 * np.abs(ref).max(), err_msg=f"{a.spec.run_id}: {name}")
        for name in ("ws1_lateral_creep_force_N", "ws1_creep_moment_Nm", "ws1_gravitational_force_N"):
            rms = [np.sqrt(np.mean(np.square(r.columns[name]))) for r in (a, b)]
            assert rms[1] == pytest.approx(rms[0], rel=1e-6)


def test_kernel_runs_are_independent_of_the_batch(vehicle, levels):
    """A run's output does not depend on which runs share its batch (what makes --workers safe)."""
    sim = _sims(vehicle, levels)["numba"]
    specs = _specs(1.0)
    together = sim.simulate(specs)
    alone = [sim.simulate([sp])[0] for sp in specs[::-1]][::-1]
    for a, b in zip(together, alone):
        for name, col in a.columns.items():
            np.testing.assert_allclose(b.columns[name], col, rtol=1e-9, atol=1e-12, err_msg=name)


def test_engine_is_validated():
    with pytest.raises(ValueError, match="engine"):
        SimulatorSettings(engine="fortran")


@pytest.mark.parametrize("settle_s, chunk_steps", [(0.5, 1000), (0.237, 370)])
def test_record_blocks_leave_every_output_bit_identical(vehicle, levels, monkeypatch, settle_s, chunk_steps):
    """Two routes: the compiled path's record filtered in 200-step blocks (railsim.simulator._record_cuts)
    against one push per chunk (a block longer than any chunk), bit for bit, every column and the noise
    included; also with a settling time and a chunk length that are not multiples of the decimation factor,
    where the chunk bounds fall between output instants."""
    import railsim.simulator as simulator

    sim = _sims(vehicle, levels, chunk_steps=chunk_steps)["numba"]
    sim = Simulator(vehicle, levels, dataclasses.replace(sim.settings, settle_s=settle_s))
    specs = _specs(1.3)
    blocks = sim.simulate(specs)
    monkeypatch.setattr(simulator, "_RECORD_BLOCK", 10 ** 6)
    whole = sim.simulate(specs)
    for a, b in zip(blocks, whole):
        for name, col in a.columns.items():
            np.testing.assert_array_equal(col, b.columns[name], err_msg=name)
    for c0, kc, n_settle in ((0, 1000, 2000), (2000, 1000, 2000), (1000, 1000, 1500), (370, 370, 237)):
        cuts = simulator._record_cuts(c0, kc, n_settle, 200)
        assert cuts[0] == 0 and cuts[-1] == kc and all(np.diff(cuts) > 0)
        assert all(b - a <= 200 for a, b in zip(cuts, cuts[1:]) if c0 + a >= n_settle)  # recorded blocks
        assert all(c0 + c == n_settle or (c0 + c - n_settle) % 200 == 0 for c in cuts[1:-1])
