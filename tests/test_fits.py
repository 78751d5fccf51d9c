"""ISO 286-1 limits and fits: deviations of common classes against the standard's tables."""

from __future__ import annotations

import pytest

from freecad_voxinspect.plan.iso286 import fit_deviations, it_grade, parse_fit


@pytest.mark.parametrize("size, fit, lower_um, upper_um", [
    (20, "H7", 0, 21), (20, "K7", -15, 6), (20, "M7", -21, 0), (20, "N7", -28, -7), (20, "P7", -35, -14),
    (20, "g6", -20, -7), (20, "h9", -52, 0), (10, "f7", -28, -13), (50, "e8", -89, -50), (20, "k6", 2, 15),
    (20, "js6", -6.5, 6.5), (3.5, "G6", 4, 12), (100, "H11", 0, 220), (3, "N9", -29, -4), (5, "N9", -30, 0),
])
def test_standard_deviations(size, fit, lower_um, upper_um):
    letters, grade, hole = parse_fit(fit)
    lo, hi = fit_deviations(size, letters, grade, hole)
    assert (lo * 1000, hi * 1000) == pytest.approx((lower_um, upper_um))


def test_parse_and_grades():
    assert parse_fit("G6", "hole") == ("G", 6, True)
    assert parse_fit("h 7") == ("h", 7, False)
    assert parse_fit("H7", "shaft") == ("H", 7, False)
    assert it_grade(30, 7) == pytest.approx(0.021) and it_grade(30.01, 7) == pytest.approx(0.025)


def test_unsupported_classes_and_sizes_raise():
    with pytest.raises(ValueError, match="cannot read"):
        parse_fit("H")
    with pytest.raises(ValueError, match="not tabulated"):
        fit_deviations(20, "ZC", 7)
    with pytest.raises(ValueError, match="outside"):
        fit_deviations(800, "H", 7)
