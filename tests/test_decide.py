"""ISO 14253-1 decision rules at their boundaries, one-sided limits, missing values, bad input, and the
worst-verdict ordering used to colour a face."""

import math

import pytest

from freecad_voxinspect.decide import decide, worst_verdict
from freecad_voxinspect.errors import InputError


@pytest.mark.parametrize("value, u, lo, hi, verdict", [
    (10.0, 0.0, 9.0, 10.0, "accept"),        # exactly on the upper limit, no uncertainty
    (9.0, 0.0, 9.0, 10.0, "accept"),         # exactly on the lower limit
    (9.5, 0.5, 9.0, 10.0, "accept"),         # interval touches both limits: still inside
    (9.75, 0.5, 9.0, 10.0, "undecided"),     # straddles the upper limit
    (9.25, 0.5, 9.0, 10.0, "undecided"),     # straddles the lower limit
    (10.5, 0.5, 9.0, 10.0, "undecided"),     # interval touches the upper limit from outside: not entirely out
    (10.5625, 0.5, 9.0, 10.0, "reject"),     # entirely above
    (8.4375, 0.5, 9.0, 10.0, "reject"),      # entirely below
    (9.5, 1.0, 9.0, 10.0, "undecided"),      # U larger than the tolerance: never accept
    (10.0001, 0.0, 9.0, 10.0, "reject"),     # without U the plain comparison
])
def test_two_sided_boundaries(value, u, lo, hi, verdict):
    assert decide(value, u, lo, hi) == verdict


def test_one_sided_limits():
    # a form tolerance: upper only
    assert decide(0.020, 0.005, None, 0.030) == "accept"
    assert decide(0.025, 0.005, None, 0.030) == "accept"
    assert decide(0.028, 0.005, None, 0.030) == "undecided"
    assert decide(0.035, 0.005, None, 0.030) == "undecided"
    assert decide(0.040, 0.005, None, 0.030) == "reject"
    # a minimum wall thickness: lower only
    assert decide(2.0, 0.01, 1.5, None) == "accept"
    assert decide(1.505, 0.01, 1.5, None) == "undecided"
    assert decide(1.4, 0.01, 1.5, None) == "reject"
    # no limit at all: nothing to violate
    assert decide(123.0, 1.0, None, None) == "accept"


def test_missing_value_or_uncertainty():
    assert decide(None, 0.004, 1.0, 2.0) == "not measured"
    assert decide(None, None, None, None) == "not measured"
    assert decide(math.nan, 0.004, 1.0, 2.0) == "not measured"
    assert decide(math.inf, 0.004, 1.0, 2.0) == "not measured"
    assert decide(1.5, None, 1.0, 2.0) == "accept"  # U missing: treated as 0
    assert decide(2.5, None, 1.0, 2.0) == "reject"
    assert decide(1.5, 0.1, math.nan, 2.0) == "accept"  # a NaN limit is no limit


def test_bad_input_raises_input_error_naming_the_field():
    with pytest.raises(InputError, match="lower limit 3.0 is above upper limit 2.0"):
        decide(2.5, 0.1, 3.0, 2.0)
    with pytest.raises(InputError, match="uncertainty"):
        decide(2.5, -0.1, 1.0, 3.0)
    with pytest.raises(InputError, match="field 'value'"):
        decide("abc", 0.1, 1.0, 3.0)


def test_worst_verdict_ordering():
    assert worst_verdict(["accept", "reject", "undecided"]) == "reject"
    assert worst_verdict(["accept", "undecided"]) == "undecided"
    assert worst_verdict(["accept", "accept"]) == "accept"
    assert worst_verdict(["not measured", "not measured"]) == "not measured"
    # an unmeasured characteristic must not hide behind an accepted one
    assert worst_verdict(["accept", "not measured"]) == "not measured"
    assert worst_verdict(["not measured", "undecided"]) == "undecided"
    assert worst_verdict([]) == "not measured"
    assert worst_verdict(iter(["undecided", "reject"])) == "reject"
    with pytest.raises(InputError, match="unknown verdict 'maybe'"):
        worst_verdict(["accept", "maybe"])
