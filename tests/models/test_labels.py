"""Level names and the low-adhesion grouping on top of railsim.params.AdhesionLevel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from models.labels import ALL_LEVELS, LEVEL_NAMES, is_low_adhesion, level_name, low_adhesion_score, parse_levels
from models.metrics import detection_at_far


def test_names_and_parsing():
    assert ALL_LEVELS == (0, 1, 2, 3)
    assert LEVEL_NAMES == ("dry", "wet", "low", "very_low")
    assert level_name(np.int8(3)) == "very_low"
    assert_array_equal(parse_levels(["dry", "Very low", 2, np.int64(1), 0.0]), [0, 3, 2, 1, 0])
    with pytest.raises(ValueError, match="'icy'"):
        parse_levels(["dry", "icy"])
    assert_array_equal(is_low_adhesion(np.array([0, 1, 2, 3], dtype=np.int8)), [False, False, True, True])


def test_score_shape_error():
    with pytest.raises(ValueError, match="3 classes"):
        low_adhesion_score(np.ones((2, 4)) / 4, [0, 1, 2])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.floats(0, 1)), min_size=1, max_size=80),
       st.floats(0, 0.3))
def test_far_bound_holds_for_any_scores(pairs, max_far):
    y = np.array([p[0] for p in pairs])
    s = np.array([p[1] for p in pairs])
    r = detection_at_far(y, s, max_far)
    neg = ~is_low_adhesion(y)
    if neg.any():
        assert r.false_alarm_rate <= max_far + 1e-12
        assert r.false_alarm_rate == np.mean(s[neg] >= r.threshold)
