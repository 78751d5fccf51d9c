"""ISO 14253-1 decision rules at their boundaries, one-sided limits, missing values, bad input, and the
worst-verdict ordering used to colour a face."""

import math

import pytest

from freecad_voxinspect.measure.decide import decide, worst_verdict
from freecad_voxinspect.common.errors import InputError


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
    # no limit at all: nothing to decide — "info", never "accept" (#16.4)
    assert decide(123.0, 1.0, None, None) == "info"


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


def test_info_verdict_is_in_the_vocabulary_and_never_an_accept():
    from freecad_voxinspect.measure.decide import INFO, VERDICTS, count_verdicts, decide_characteristic

    assert INFO == "info" and INFO in VERDICTS
    # a basic 75 mm distance measured 75.0004: nothing to decide, whatever "limits" a reader attached
    assert decide_characteristic(75.0004, 0.004, 75.0, 75.0, informational=True) == "info"
    # a Ø12 without limits measured 10.199: "info", not "accept"
    assert decide_characteristic(10.199, 0.004, None, None) == "info"
    assert decide_characteristic(None, None, None, None, informational=True) == "not measured"
    assert decide_characteristic(20.3, 0.004, 19.8, 20.2) == "reject"  # toleranced: decided as before
    counts = count_verdicts(["info", "accept", "info", "reject"])
    assert counts == {"accept": 1, "reject": 1, "undecided": 0, "not measured": 0, "info": 2}
    with pytest.raises(InputError, match="unknown verdict"):
        count_verdicts(["ok"])


def test_worst_verdict_ignores_info_for_colouring():
    assert worst_verdict(["info", "accept"]) == "accept"
    assert worst_verdict(["accept", "info"]) == "accept"
    assert worst_verdict(["info", "reject"]) == "reject"
    assert worst_verdict(["info", "not measured"]) == "not measured"
    assert worst_verdict(["info", "info"]) == "info"  # only info on a face: neutral, not green
