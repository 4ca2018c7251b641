"""The configuration object: defaults, partial overrides and refusals."""

import pytest

from service.errors import InvalidInput
from service.thresholds import Thresholds


def test_defaults_are_the_documented_ones():
    t = Thresholds()
    assert t.min_contacts == 3  # "more than 2 contact points"
    assert t.quarter_range == 0.25
    assert Thresholds.from_mapping(None) == t


def test_partial_override_keeps_the_rest():
    t = Thresholds.from_mapping({"min_contacts": 2, "hysteresis_ms": 100})
    assert t.min_contacts == 2 and t.hysteresis_ms == 100.0
    assert t.delta_var == Thresholds().delta_var
    assert isinstance(t.hysteresis_ms, float)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"min_contact": 2}, "unknown thresholds"),
        ({"min_contacts": 0}, "between 1 and 16"),
        ({"min_contacts": 2.5}, "integer"),
        ({"delta_var": float("nan")}, "between"),
        ({"visibility_threshold": 1.5}, "between 0 and 1"),
        ({"hysteresis_frames": True}, "number"),
        ({"quarter_range": "a"}, "number"),
    ],
)
def test_bad_values_are_refused(values, message):
    with pytest.raises(InvalidInput, match=message):
        Thresholds.from_mapping(values)
