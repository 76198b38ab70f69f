"""Sprague & Geers metric: the paper's Table II, invariants, windowed vs direct sums, edge cases."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from features.sprague_geers import SGResult, n_windows, sliding_sums, sprague_geers, windowed

# Paper Table II (Ward et al., RSSB T959): (gain, phase [deg]) -> (M, P, C), quoted to two decimals.
TABLE_II = [
    (0.5, 0.0, -0.5, 0.0, 0.5),
    (1.0, 0.0, 0.0, 0.0, 0.0),
    (2.0, 0.0, 1.0, 0.0, 1.0),
    (1.0, -90.0, 0.0, 0.52, 0.52),
    (1.0, 90.0, 0.0, 0.48, 0.48),
    (1.0, 180.0, 0.0, 1.0, 1.0),
]


@pytest.mark.parametrize("gain, phase_deg, M, P, C", TABLE_II)
def test_table_ii_of_the_paper(gain, phase_deg, M, P, C):
    # The paper does not give its record length. Over a whole number of periods a
    # +-90 deg shift gives P = 0.5 exactly (next test); 2.75 periods of
    # m = sin(w t), c = gain sin(w t + phase) reproduces 0.52 / 0.48 (and M = 0,
    # since sin(2 w T) = 0): that is the sign convention of the table.
    t = np.linspace(0.0, 2.75 * 2 * np.pi, 27_500, endpoint=False)
    m = np.sin(t)
    c = gain * np.sin(t + np.deg2rad(phase_deg))
    r = sprague_geers(m, c)
    np.testing.assert_allclose([r.magnitude, r.phase, r.combined], [M, P, C], atol=0.005)


def test_quarter_period_shift_over_whole_periods_is_exactly_half():
    # closed form: mean(sin t cos t) = 0 over whole periods -> P = arccos(0)/pi = 0.5
    t = np.linspace(0.0, 3 * 2 * np.pi, 3000, endpoint=False)
    r = sprague_geers(np.sin(t), np.cos(t))
    assert r.phase == pytest.approx(0.5, abs=1e-12)
    assert r.magnitude == pytest.approx(0.0, abs=1e-12)


finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.integers(2, 200), elements=finite), st.floats(0.01, 100.0))
def test_invariants(m, k):
    if np.dot(m, m) < 1e-6:
        return  # zero-energy reference: NaN by definition (tested below)
    same = sprague_geers(m, m)
    assert same.magnitude == pytest.approx(0.0, abs=1e-12)
    assert same.phase == pytest.approx(0.0, abs=1e-6)  # arccos near 1 loses half the digits
    scaled = sprague_geers(m, k * m)
    assert scaled.magnitude == pytest.approx(k - 1.0, rel=1e-12, abs=1e-12)
    assert scaled.phase == pytest.approx(0.0, abs=1e-6)
    flipped = sprague_geers(m, -m)
    assert flipped.phase == pytest.approx(1.0, abs=1e-6)
    assert flipped.combined == pytest.approx(np.hypot(flipped.magnitude, flipped.phase), rel=1e-12)


def test_zero_energy_window_is_nan_and_flat_current_is_minus_one():
    z = np.zeros(10)
    x = np.arange(10.0)
    r = sprague_geers(z, x)
    assert np.isnan(r.magnitude) and np.isnan(r.phase) and np.isnan(r.combined)
    r = sprague_geers(x, z)
    assert r.magnitude == -1.0 and np.isnan(r.phase) and np.isnan(r.combined)


def test_different_lengths_and_bad_windows_are_errors():
    with pytest.raises(ValueError, match="differ in length"):
        sprague_geers(np.ones(5), np.ones(6))
    with pytest.raises(ValueError, match="differ in length"):
        windowed(np.ones(50), np.ones(49), 10, 5)
    with pytest.raises(ValueError, match="window"):
        windowed(np.ones(50), np.ones(50), 0, 5)
    with pytest.raises(ValueError, match="step"):
        windowed(np.ones(50), np.ones(50), 10, 2.5)


@pytest.mark.parametrize("window, step", [(500, 50), (500, 500), (500, 7), (64, 100), (1, 1)])
def test_windowed_equals_direct_per_window(rng, window, step):
    n = 20_011
    m = rng.standard_normal(n)
    c = 0.7 * m + 0.3 * rng.standard_normal(n)
    r = windowed(m, c, window, step)
    nw = n_windows(n, window, step)
    assert r.magnitude.shape == (nw,) and isinstance(r, SGResult)
    direct = np.array([sprague_geers(m[i * step:i * step + window], c[i * step:i * step + window])
                       for i in range(nw)])
    np.testing.assert_allclose(np.column_stack(r), direct, rtol=1e-10, atol=1e-10)


def test_sliding_sums_stay_exact_with_large_dc_offset(rng):
    # two routes: blocked running sums vs direct per-window sums (pairwise summation),
    # 4e6 samples of m^2 with m = 1e3 + noise (a large DC offset)
    n, window, step = 4_000_000, 500, 50
    m = 1.0e3 + rng.standard_normal(n)
    x = m * m
    ours = sliding_sums(x, window, step)
    starts = np.arange(ours.size)[::401] * step
    direct = np.array([x[a:a + window].sum() for a in starts])
    np.testing.assert_allclose(ours[::401], direct, rtol=1e-12)
    # the test has teeth: one global cumsum is not that accurate on this record
    cs = np.concatenate([[0.0], np.cumsum(x)])
    naive = cs[starts + window] - cs[starts]
    assert np.max(np.abs(naive / direct - 1.0)) > 1e-12


def test_nan_propagates_only_to_its_windows(rng):
    n, window, step = 5000, 100, 30
    m = rng.standard_normal(n)
    c = m + 0.1 * rng.standard_normal(n)
    clean = windowed(m, c, window, step)
    bad_index = 2345
    c2 = c.copy()
    c2[bad_index] = np.nan
    m2 = m.copy()
    m2[10] = np.inf
    r = windowed(m2, c2, window, step)
    starts = np.arange(clean.magnitude.size) * step
    hit = ((starts <= bad_index) & (bad_index < starts + window)) | ((starts <= 10) & (10 < starts + window))
    assert np.all(np.isnan(r.magnitude[hit])) and np.all(np.isnan(r.phase[hit]))
    np.testing.assert_allclose(r.magnitude[~hit], clean.magnitude[~hit], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(r.phase[~hit], clean.phase[~hit], rtol=1e-12, atol=1e-14)


def test_short_record_gives_no_windows():
    r = windowed(np.ones(10), np.ones(10), 20, 5)
    assert r.magnitude.shape == (0,)
