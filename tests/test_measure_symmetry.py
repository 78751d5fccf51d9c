"""Symmetry (ISO 1101 median plane / ASME 2009 median points): a tab centred on the datum centre plane of the block,
a tab planted 12 µm off centre, a tab whose sides are tilted against each other (median plane tilted), the zone
relative to a single datum face, rigid-motion invariance, and degenerate input (one side only, non-parallel
sides, no datum, a datum that holds both sides of a width) — seeded synthetic scans, σ = 4 µm."""

import doctest

import numpy as np
import pytest

from freecad_voxinspect.measure.decide import decide
from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure import symmetry as symmetry_module
from freecad_voxinspect.measure.symmetry import centre_plane, symmetry
from rigid import axis_rotation, moved, rotation

SIGMA = 0.004


def side(name, rng, y_nominal, ny, n=3000, y_actual=None, tilt_deg=0.0, length=20.0, height=5.0, sigma=SIGMA):
    """A planar side y = const (normal ±y) spanning x ∈ [−length/2, length/2], z ∈ [0, height]; ``tilt_deg`` turns
    the actual side about the z axis through its centre."""
    y_actual = y_nominal if y_actual is None else y_actual
    x, z = rng.uniform(-length / 2, length / 2, n), rng.uniform(0, height, n)
    y = y_actual + np.tan(np.radians(tilt_deg)) * x + rng.normal(0, sigma, n)
    pts = np.column_stack([x, y, z])
    normal = np.array([0, ny, 0.0])
    point = np.array([0, y_nominal, 0.0])
    return FacePoints(name, "plane", {"normal": normal, "point": point, "offset": float(normal @ point)}, pts)


def block_datum(rng, n=3000):
    """Datum A: the centre plane y = 0 of the block's 20 mm width (sides y = ±10)."""
    a = side("Face3", rng, 10.0, 1, n)
    b = side("Face4", rng, -10.0, -1, n)
    return centre_plane("A", a, b)


def tab(rng, offset=0.0, tilt_a=0.0, n=3000):
    """A 6 mm tab (sides y = ±3) at ``offset`` from its nominal centre y = 0."""
    return [side("Face7", rng, 3.0, 1, n, 3.0 + offset, tilt_a), side("Face8", rng, -3.0, -1, n, -3.0 + offset)]


def test_doctests():
    assert doctest.testmod(symmetry_module).failed == 0


@pytest.mark.parametrize("seed", [1, 2])
def test_centred_tab_is_symmetric_within_a_few_micrometre(seed):
    rng = np.random.default_rng(seed)
    m = measure_characteristic("symmetry", tab(rng), {"A": block_datum(rng)}, None)
    assert m.value is not None, m.reason
    assert m.value < 0.006, m.methods
    assert abs(m.methods["mean_width"] - 6.0) < 0.002
    assert m.uncertainty >= 0.0039
    assert decide(m.value, m.uncertainty, None, 0.05) == "accept"


@pytest.mark.parametrize("seed", [3, 4])
def test_planted_offset_is_found(seed):
    rng = np.random.default_rng(seed)
    m = measure_characteristic("symmetry", tab(rng, offset=0.012), {"A": block_datum(rng)}, None)
    assert abs(m.value - 0.024) < 0.004, m.methods
    assert abs(m.methods["mean_offset"] - 0.012) < 0.001
    assert decide(m.value, m.uncertainty, None, 0.010) == "reject"


def test_tilted_side_tilts_the_median_plane():
    # side a turned by 0.05° about z: over x ∈ ±10 it moves ±8.7 µm, the median ±4.4 µm → zone 2 × 4.4 µm + offset
    rng = np.random.default_rng(5)
    m = symmetry(tab(rng, offset=0.005, tilt_a=0.05), [block_datum(rng)])
    half = 10 * np.tan(np.radians(0.05)) / 2
    assert abs(m.value - 2 * (0.005 + half)) < 0.004, m.methods
    assert m.methods["median_range"] > 1.5 * half


def test_relative_to_a_datum_face_at_its_basic_distance():
    # the datum is the block side y = −10 itself; the tab's median plane is nominally 10 mm from it
    rng = np.random.default_rng(6)
    datum = side("Face4", rng, -10.0, -1, 3000)
    m = measure_characteristic("symmetry", tab(rng, offset=-0.008), {"A": datum}, None)
    assert abs(m.value - 0.016) < 0.004, m.methods


def test_invariant_to_rigid_motion():
    rng = np.random.default_rng(7)
    feats, datum = tab(rng, offset=0.01), block_datum(rng)
    base = symmetry(feats, [datum])
    rot, t = rotation([0.3, -0.5, 0.2, 0.7]), np.array([120.0, -40.0, 7.0])
    m = symmetry([moved(f, rot, t) for f in feats], [moved(datum, rot, t)])
    assert abs(m.value - base.value) < 1e-4  # the grid of median cells turns with the part: sub-µm differences
    # an alignment error moves the scan against the CAD frame, not against the datum: no effect
    r2 = axis_rotation([0, 0, 1], 0.1)
    off = [FacePoints(f.name, f.kind, f.params, f.points @ r2.T + [0.02, 0.03, 0]) for f in feats]
    d_off = FacePoints(datum.name, datum.kind, datum.params, datum.points @ r2.T + [0.02, 0.03, 0])
    assert abs(symmetry(off, [d_off]).value - base.value) < 0.002


def test_degenerate_input_is_not_measured_with_a_reason():
    rng = np.random.default_rng(8)
    a, b = tab(rng)
    datum = block_datum(rng)
    m = measure_characteristic("symmetry", [a], {"A": datum}, None)
    assert m.value is None and "two opposite planes" in m.reason
    perp = side("Face9", rng, 0.0, 1, 500)
    perp = FacePoints("Face9", "plane", {"normal": np.array([1.0, 0, 0]), "point": np.zeros(3)}, perp.points)
    m = measure_characteristic("symmetry", [a, perp], {"A": datum}, None)
    assert m.value is None and "not" in m.reason and "Face9" in m.reason
    m = measure_characteristic("symmetry", [a, b], {}, None)
    assert m.value is None and "needs a datum" in m.reason
    # both sides of the datum width merged as one plane (no centre plane): refused, not a wrong frame
    s1, s2 = side("Face3", rng, 10.0, 1), side("Face4", rng, -10.0, -1)
    merged = FacePoints("A", "plane", s1.params, np.vstack([s1.points, s2.points]))
    m = measure_characteristic("symmetry", [a, b], {"A": merged}, None)
    assert m.value is None and "two separate parallel planes" in m.reason
    # sides that do not face each other (one shifted 30 mm along x): no median points
    far = FacePoints(b.name, b.kind, b.params, b.points + [30.0, 0, 0])
    m = symmetry([a, far], [datum])
    assert m.value is None and "overlap" in m.reason
    hole = FacePoints("Face10", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "radius": 1.0},
                      a.points)
    assert "two opposite planes" in measure_characteristic("symmetry", [hole], {"A": datum}, None).reason
