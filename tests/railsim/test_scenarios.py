"""Tests of railsim.scenarios: adhesion profiles and their Polach parameter arrays."""

import json

import numpy as np
import pytest

from railsim.params import AdhesionLevel
from railsim.scenarios import AdhesionProfile, polach_arrays

NAMES = ("mu0", "kA", "kS", "A", "B_s_m")


@pytest.mark.parametrize("level", list(AdhesionLevel))
def test_constant_returns_config_values(levels, level):
    x = np.linspace(0, 1000, 12).reshape(3, 4)
    out = polach_arrays(AdhesionProfile.constant(level.label), levels, 5.0, x)
    for name in NAMES:
        assert out[name].shape == x.shape
        np.testing.assert_array_equal(out[name], getattr(levels[level], name))  # exactly the config's value
    np.testing.assert_array_equal(out["mu"], levels[level].mu0)
    np.testing.assert_array_equal(out["level"], int(level))
    assert out["level"].dtype == np.int8


def test_step_in_distance_reaches_each_wheelset_in_turn(levels, vehicle):
    prof = AdhesionProfile.step("dry", "very_low", at_m=500.0)
    # wheelset k at x1 - offset_k: wheelset 1 past the step, wheelsets 3-4 still before it
    x1 = 510.0
    x = x1 - np.array(vehicle.wheelset_offsets_m)[:, None] * np.ones((1, 2))
    out = polach_arrays(prof, levels, np.array([0.0, 99.0]), x)
    np.testing.assert_array_equal(out["level"][:, 0], [3, 3, 0, 0])
    np.testing.assert_array_equal(out["kA"][:, 1], [levels.very_low.kA] * 2 + [levels.dry.kA] * 2)
    edge = polach_arrays(prof, levels, 0.0, np.array([np.nextafter(500.0, 0), 500.0]))
    np.testing.assert_array_equal(edge["level"], [0, 3])


def test_step_in_time_switches_all_wheelsets(levels):
    prof = AdhesionProfile.step(AdhesionLevel.WET, AdhesionLevel.LOW, at_s=10.0)
    t = np.array([9.99, 10.0, 20.0])[None, :]
    x = np.array([0.0, 2.6, 16.0, 18.6])[:, None]
    out = polach_arrays(prof, levels, t, x)
    assert out["mu0"].shape == (4, 3)
    np.testing.assert_array_equal(out["level"], np.array([[1, 2, 2]] * 4))
    np.testing.assert_array_equal(out["mu0"][:, 0], levels.wet.mu0)


def test_patches(levels):
    prof = AdhesionProfile.patches("dry", [(100.0, 50.0, "very_low"), (140.0, 20.0, "wet")])
    x = np.array([99.9, 100.0, 139.9, 140.0, 159.9, 160.0, 1e4])
    out = polach_arrays(prof, levels, 0.0, x)
    np.testing.assert_array_equal(out["level"], [0, 3, 3, 1, 1, 0, 0])  # later patch wins in the overlap
    np.testing.assert_array_equal(out["B_s_m"], [levels[int(v)].B_s_m for v in out["level"]])
    with pytest.raises(ValueError, match="patch 0"):
        AdhesionProfile.patches("dry", [(0.0, -1.0, "wet")])


def test_varying_bounds_smoothness_and_determinism(levels):
    prof = AdhesionProfile.varying(7, length_m=5000.0, period_m=100.0)
    again = AdhesionProfile.varying(np.random.default_rng(7), length_m=5000.0, period_m=100.0)
    other = AdhesionProfile.varying(8, length_m=5000.0, period_m=100.0)
    assert prof == again and prof != other
    x = np.linspace(0, 5000.0, 20001)
    out = polach_arrays(prof, levels, 0.0, x)
    # within the [very_low, dry] parameter bounds
    for name in ("mu0", "kA", "kS"):
        lo, hi = getattr(levels.very_low, name), getattr(levels.dry, name)
        assert np.all(out[name] >= lo * (1 - 1e-12)) and np.all(out[name] <= hi * (1 + 1e-12))
    # the walk visits more than one level, and is continuous (no jump bigger than its local slope allows)
    assert len(np.unique(out["level"])) >= 3
    assert np.max(np.abs(np.diff(out["u"]))) < np.pi / 2 * 3.0 * (x[1] - x[0]) / 100.0
    # the knots themselves are hit exactly
    u_knots = prof.level_coordinate(0.0, 100.0 * np.arange(len(prof.knot_u)))
    np.testing.assert_allclose(u_knots, prof.knot_u, rtol=0, atol=1e-12)


def test_fractional_level_interpolation_and_label(levels):
    # u = 0.5 between dry and wet: geometric mean of mu0, kA, kS; arithmetic mean of A, B
    prof = AdhesionProfile(kind="varying", knot_spacing_m=100.0, knot_u=(0.5, 0.5))
    out = polach_arrays(prof, levels, 0.0, np.array([10.0]))
    assert out["kA"][0] == pytest.approx(np.sqrt(levels.dry.kA * levels.wet.kA), rel=1e-12)
    assert out["mu0"][0] == pytest.approx(np.sqrt(levels.dry.mu0 * levels.wet.mu0), rel=1e-12)
    assert out["B_s_m"][0] == pytest.approx(0.5 * (levels.dry.B_s_m + levels.wet.B_s_m), rel=1e-12)
    # label: nearest level in log initial slope (log(kA + kS)), checked by brute force
    for u in np.linspace(0, 3, 61):
        o = polach_arrays(AdhesionProfile(kind="varying", knot_spacing_m=1.0, knot_u=(u, u)), levels, 0.0, 0.0)
        ref = [abs(np.log(o["kA"] + o["kS"]) - np.log(p.kA + p.kS)) for p in levels.as_list()]
        if np.diff(np.sort(np.ravel(ref))[:2])[0] < 1e-9:
            continue  # an exact tie (u = 1.5: wet and low have proportional kA, kS)
        assert int(o["level"]) == int(np.argmin(ref))


def test_dict_roundtrip_and_bad_input():
    for prof in (AdhesionProfile.constant("wet"), AdhesionProfile.step("dry", "low", at_m=12.5),
                 AdhesionProfile.patches("dry", [(1.0, 2.0, "very_low")]),
                 AdhesionProfile.varying(1, 1000.0)):
        d = json.loads(json.dumps(prof.to_dict()))
        assert AdhesionProfile.from_dict(d) == prof
    with pytest.raises(ValueError, match="exactly one"):
        AdhesionProfile.step("dry", "wet")
    with pytest.raises(ValueError, match="exactly one"):
        AdhesionProfile.step("dry", "wet", at_s=1.0, at_m=2.0)
    with pytest.raises(ValueError, match="unknown key"):
        AdhesionProfile.from_dict({"kind": "constant", "colour": "red"})
    with pytest.raises(ValueError, match="kind"):
        AdhesionProfile(kind="ramp")
    with pytest.raises(ValueError, match="unknown adhesion level"):
        AdhesionProfile.constant("icy")
