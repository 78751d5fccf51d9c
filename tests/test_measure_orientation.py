"""Orientation tolerances and angles: angle accuracy (0.01°), parallelism / perpendicularity / angularity
zones against analytic truths for planes and axes, the secondary datum fixing the zone's azimuth,
rigid-motion invariance and degenerate input — seeded synthetic scans with σ = 4 µm."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.orientation import angle, orientation
from rigid import axis_rotation, moved, rotation

SIGMA = 0.004


def rect(name, rng, center, e1, e2, l1, l2, n, actual=None, sigma=SIGMA) -> FacePoints:
    """Nominal plane (center, e1 × e2); the points may be rotated by ``actual`` about the center."""
    center, e1, e2 = (np.asarray(x, float) for x in (center, e1, e2))
    normal = np.cross(e1, e2)
    a, b = rng.uniform(-l1 / 2, l1 / 2, n), rng.uniform(-l2 / 2, l2 / 2, n)
    local = np.outer(a, e1) + np.outer(b, e2)
    if actual is not None:
        local = local @ actual.T
    pts = center + local + rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "plane", {"normal": normal, "point": center, "offset": float(normal @ center)}, pts)


def cyl(name, rng, center, axis, r, length, n, actual=None) -> FacePoints:
    center, axis = np.asarray(center, float), np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1, 0, 0] if abs(axis[0]) < 0.9 else [0, 1, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    th, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-length / 2, length / 2, n)
    local = r * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)) + np.outer(z, axis)
    if actual is not None:
        local = local @ actual.T
    pts = center + local + rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "cylinder", {"axis": axis, "center": center, "radius": r, "convex": False}, pts)


def datum_a(rng, n=4000):
    return rect("Face1", rng, [0, 0, 0], [1, 0, 0], [0, -1, 0], 25, 10, n)  # bottom, normal −z


@pytest.mark.parametrize("deg", [15.0, 30.0, 60.0, 90.0, 120.0, 135.0])
def test_angle_between_planes_within_a_hundredth_of_a_degree(deg):
    rng = np.random.default_rng(int(deg))
    base = rect("Face6", rng, [0, 0, 2], [1, 0, 0], [0, 1, 0], 25, 10, 4000)  # top, normal +z
    t = np.radians(deg)
    # a face hinged on the top's edge x = 12.5, rising at `deg` from the top face (interior angle 180 − deg)
    e = np.array([np.cos(t), 0, np.sin(t)])
    face = rect("Face7", rng, np.array([12.5, 0, 2]) + 4 * e, e, [0, 1, 0], 8, 10, 3000)
    rot, tr = rotation(rng.normal(size=4)), rng.uniform(-100, 100, 3)
    m = measure_characteristic("angle", [moved(base, rot, tr), moved(face, rot, tr)], {}, deg)
    assert abs(m.value - deg) < 0.01
    assert 0 < m.uncertainty < 0.1
    # the other branch is chosen when the drawing asks for it
    m2 = measure_characteristic("angle", [base, face], {}, 180 - deg)
    assert abs(m2.value - (180 - deg)) < 0.01


def test_angle_between_plane_and_axis_and_between_axes():
    rng = np.random.default_rng(2)
    base = datum_a(rng)
    tilt = axis_rotation([1, 0, 0], 0.3)
    hole = cyl("Face9", rng, [3, 0, 2], [0, 0, 1], 2, 4, 3000, actual=tilt)
    m = angle(base, hole)
    assert abs(m.value - 89.7) < 0.01
    other = cyl("Face10", rng, [-6, 0, 2], [0, 0, 1], 1.5, 4, 3000)
    assert abs(angle(hole, other).value - 0.3) < 0.01


def test_parallelism_of_a_tilted_face():
    rng = np.random.default_rng(3)
    top = rect("Face6", rng, [0, 0, 2], [1, 0, 0], [0, 1, 0], 25, 10, 6000, actual=axis_rotation([0, 1, 0], 0.05))
    m = orientation("parallelism", top, [datum_a(rng)])
    truth = 25 * np.sin(np.radians(0.05))  # 21.8 µm along the datum normal
    assert abs(m.value - truth) < 0.003
    assert abs(m.methods["angle_deg"] - 0.05) < 0.005
    assert m.methods["minimum_zone"] > m.value  # raw points carry the noise


def test_perpendicularity_with_free_and_with_fixed_azimuth():
    rng = np.random.default_rng(4)
    a = datum_a(rng)
    b = rect("Face3", rng, [0, -5, 5], [1, 0, 0], [0, 0, -1], 25, 10, 4000)  # side y = −5, normal −y
    # side face x = 12.5 (normal +x), 10 mm tall, leaning 0.05° and turned 0.1° about the datum normal
    actual = axis_rotation([0, 0, 1], 0.1) @ axis_rotation([0, 1, 0], 0.05)
    side = rect("Face2", rng, [12.5, 0, 5], [0, 1, 0], [0, 0, 1], 10, 10, 4000, actual=actual)
    free = orientation("perpendicularity", side, [a])
    lean = 10 * np.sin(np.radians(0.05))  # 8.7 µm: the turn about A's normal is free
    assert abs(free.value - lean) < 0.003
    fixed = orientation("perpendicularity", side, [a, b])
    turn = 10 * np.sin(np.radians(0.1))  # with B the zone's azimuth is fixed: the turn adds at the corners
    assert abs(fixed.value - (lean + turn)) < 0.003
    assert fixed.value > free.value + 0.005


def test_angularity_of_a_30_degree_face():
    rng = np.random.default_rng(5)
    a = datum_a(rng)
    t = np.radians(30)
    e = np.array([np.cos(t), 0, np.sin(t)])
    err = axis_rotation([0, 1, 0], -0.05)  # 0.05° more inclined than drawn
    face = rect("Face7", rng, [0, 0, 5], e, [0, 1, 0], 12, 10, 5000, actual=err)
    m = measure_characteristic("angularity", [face], {"A": a}, None)
    assert abs(m.methods["nominal_angle_deg"] - 30) < 1e-9
    assert abs(m.value - 12 * np.sin(np.radians(0.05))) < 0.003


def test_axis_orientation_zones():
    rng = np.random.default_rng(6)
    a = datum_a(rng)
    hole = cyl("Face9", rng, [3, 0, 5], [0, 0, 1], 2, 10, 4000, actual=axis_rotation([1, 0, 0], 0.1))
    m = orientation("perpendicularity", hole, [a])
    assert abs(m.value - 10 * np.sin(np.radians(0.1))) < 0.003  # Ø zone: 17.5 µm
    pin = cyl("Face11", rng, [0, 0, 5], [1, 0, 0], 1.5, 20, 4000, actual=axis_rotation([0, 1, 0], 0.05))
    m = orientation("parallelism", pin, [a])
    assert abs(m.value - 20 * np.sin(np.radians(0.05))) < 0.003


@settings(max_examples=4, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.lists(st.floats(-300, 300), min_size=3, max_size=3))
def test_orientation_invariant_to_rigid_motion(q, t):
    rng = np.random.default_rng(7)
    a = datum_a(rng, 1500)
    side = rect("Face2", rng, [12.5, 0, 5], [0, 1, 0], [0, 0, 1], 10, 10, 1500, actual=axis_rotation([0, 1, 0], 0.05))
    hole = cyl("Face9", rng, [3, 0, 5], [0, 0, 1], 2, 10, 1500, actual=axis_rotation([1, 0, 0], 0.1))
    rot, tt = rotation(q), np.array(t)
    for fn in (lambda f, d: orientation("perpendicularity", f, [d]), lambda f, d: angle(d, f)):
        for feat in (side, hole):
            base, m = fn(feat, a), fn(moved(feat, rot, tt), moved(a, rot, tt))
            assert abs(m.value - base.value) < 1e-6  # numerical noise at 300 mm offsets (nm, µ°)


def test_degenerate_orientation_input():
    rng = np.random.default_rng(8)
    side = rect("Face2", rng, [12.5, 0, 5], [0, 1, 0], [0, 0, 1], 10, 10, 500)
    m = measure_characteristic("perpendicularity", [side], {}, None)
    assert m.value is None and "needs a datum" in m.reason
    cone = FacePoints("Face5", "cone", {}, side.points)
    m = measure_characteristic("parallelism", [cone], {"A": datum_a(rng, 500)}, None)
    assert m.value is None and "Face5 is a cone" in m.reason
    two = FacePoints("Face1", "plane", datum_a(rng, 10).params, np.zeros((2, 3)))
    m = measure_characteristic("angle", [side, two], {}, 90.0)
    assert m.value is None and "only 2 points" in m.reason
