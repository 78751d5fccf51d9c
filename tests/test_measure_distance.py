"""Distance between planar faces (thesis Chapter 5 §2.1): gauge block, step heights, the three thesis
methods, uncertainty behaviour, rigid-motion invariance and degenerate input — on seeded synthetic scans."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.distance import distance
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U
from rigid import moved, rotation

SIGMA = 0.004


def rect_face(name, rng, center, e1, e2, l1, l2, n, sigma=SIGMA) -> FacePoints:
    e1, e2 = np.asarray(e1, float), np.asarray(e2, float)
    normal = np.cross(e1, e2)
    a, b = rng.uniform(-l1 / 2, l1 / 2, n), rng.uniform(-l2 / 2, l2 / 2, n)
    pts = np.asarray(center, float) + np.outer(a, e1) + np.outer(b, e2) + rng.normal(0, sigma, (n, 3))
    return FacePoints(name, "plane", {"normal": normal, "point": np.asarray(center, float),
                                      "offset": float(np.dot(normal, center))}, pts)


def gauge_block(rng, n=5000, thickness=2.0):
    """Top and bottom faces of a 25 × 10 × thickness block."""
    top = rect_face("Face6", rng, [0, 0, thickness], [1, 0, 0], [0, 1, 0], 25, 10, n)
    bottom = rect_face("Face5", rng, [0, 0, 0], [1, 0, 0], [0, -1, 0], 25, 10, n)
    return top, bottom


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gauge_block_thickness_within_half_micrometre_in_random_pose(seed):
    rng = np.random.default_rng(seed)
    top, bottom = gauge_block(rng)
    rot, t = rotation(rng.normal(size=4)), rng.uniform(-200, 200, 3)
    m = measure_characteristic("distance", [moved(top, rot, t), moved(bottom, rot, t)], {}, 2.0,
                               np.random.default_rng(0))
    assert abs(m.value - 2.0) < 0.0005
    assert m.points_used == 10000
    g, mm, pp = m.methods["gauge"], m.methods["min_max"], m.methods["p10_90"]
    # every thesis method centres on the truth; their extremes bracket it as the noise dictates
    assert abs(g["mean"] - 2.0) < 0.0005 and abs(mm["mean"] - 2.0) < 0.0005 and abs(pp["mean"] - 2.0) < 0.001
    assert mm["min"] <= g["min"] <= g["mean"] <= g["max"] <= mm["max"]
    assert mm["min"] < pp["min"] < pp["mean"] < pp["max"] < mm["max"]
    assert g["couples"] == 5000
    assert abs(m.methods["a_to_b"] - m.methods["b_to_a"]) < 0.0005
    assert INSTRUMENT_U <= m.uncertainty < INSTRUMENT_U + 0.0002


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_step_height_between_offset_faces_within_2_micrometre(seed):
    # two faces pointing the same way, 20 mm apart laterally, different sizes and point counts
    rng = np.random.default_rng(seed)
    lower = rect_face("Face2", rng, [0, 0, 0], [1, 0, 0], [0, 1, 0], 15, 10, 1500)
    upper = rect_face("Face7", rng, [20, 3, 7.25], [1, 0, 0], [0, 1, 0], 8, 6, 900)
    rot, t = rotation(rng.normal(size=4)), rng.uniform(-50, 50, 3)
    m = distance(moved(lower, rot, t), moved(upper, rot, t), np.random.default_rng(1))
    assert abs(m.value - 7.25) < 0.002
    assert m.methods["gauge"]["couples"] == 900
    assert m.methods["angle_deg"] < 0.05


def test_slightly_non_parallel_faces_report_the_mean_of_both_directions():
    rng = np.random.default_rng(7)
    a = rect_face("Face1", rng, [0, 0, 0], [1, 0, 0], [0, -1, 0], 20, 10, 4000, sigma=0.0)
    tilt = np.radians(0.05)
    e1 = np.array([np.cos(tilt), 0, np.sin(tilt)])
    b = rect_face("Face2", rng, [0, 0, 5], e1, [0, 1, 0], 20, 10, 4000, sigma=0.0)
    m = distance(a, b)
    # noise-free: B's mean distance to A's plane and A's to B's, from the sampled centroids
    dc = b.points.mean(axis=0) - a.points.mean(axis=0)
    nb = np.cross(e1, [0, 1, 0])
    assert abs(m.methods["a_to_b"] - abs(dc[2])) < 1e-9
    assert abs(m.methods["b_to_a"] - abs(np.dot(nb, dc))) < 1e-9
    assert abs(m.value - (abs(dc[2]) + abs(np.dot(nb, dc))) / 2) < 1e-9
    assert abs(m.value - 5.0) < 0.0002
    assert abs(m.methods["angle_deg"] - 0.05) < 1e-6


def test_plane_to_axis_distance():
    rng = np.random.default_rng(8)
    th, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(-10, 10, 3000)
    pts = np.column_stack([4 * np.cos(th), 12.0 + 4 * np.sin(th), z]) + rng.normal(0, SIGMA, (3000, 3))
    hole = FacePoints("Face3", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.array([0, 12.0, 0]),
                                            "radius": 4.0, "convex": False}, pts)
    side = rect_face("Face4", rng, [0, 0, 0], [1, 0, 0], [0, 0, 1], 30, 20, 3000)  # plane y = 0, normal −y
    m = measure_characteristic("distance", [side, hole], {}, 12.0)
    assert abs(m.value - 12.0) < 0.002
    assert m.methods["angle_deg"] < 0.05


def test_uncertainty_shrinks_with_points_and_never_below_instrument_term():
    u_small, u_large = [], []
    for instrument, store in ((INSTRUMENT_U, None), (0.0, None)):
        res = []
        for n in (200, 20000):
            top, bottom = gauge_block(np.random.default_rng(9), n=n)
            res.append(distance(top, bottom, instrument=instrument).uncertainty)
        (u_small if instrument else u_large).append(res)
    (small_n, big_n), = u_small
    assert big_n < small_n and big_n >= INSTRUMENT_U and small_n >= INSTRUMENT_U
    (fit_small, fit_big), = u_large  # fit term alone: ≈ 1/√N (factor 10 for 100× the points)
    assert 6 < fit_small / fit_big < 15
    assert 0 < fit_big < 0.0002


@settings(max_examples=5, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.lists(st.floats(-300, 300), min_size=3, max_size=3))
def test_distance_invariant_to_rigid_motion(q, t):
    top, bottom = gauge_block(np.random.default_rng(10), n=800)
    base = distance(top, bottom, np.random.default_rng(3))
    rot, tt = rotation(q), np.array(t)
    m = distance(moved(top, rot, tt), moved(bottom, rot, tt), np.random.default_rng(3))
    assert abs(m.value - base.value) < 1e-9
    for key in ("gauge", "min_max", "p10_90"):
        for k in ("min", "mean", "max"):
            assert abs(m.methods[key][k] - base.methods[key][k]) < 1e-9
    assert abs(m.uncertainty - base.uncertainty) < 1e-9


def test_degenerate_input_gives_clear_reasons():
    rng = np.random.default_rng(11)
    top, bottom = gauge_block(rng, n=500)
    two = FacePoints("Face6", "plane", top.params, top.points[:2])
    m = measure_characteristic("distance", [two, bottom], {}, 2.0)
    assert m.value is None and m.uncertainty is None
    assert "Face6" in m.reason and "only 2 points" in m.reason
    line = FacePoints("Face6", "plane", top.params, np.column_stack([np.linspace(0, 9, 50), np.zeros(50), np.zeros(50)]))
    m = measure_characteristic("distance", [line, bottom], {}, 2.0)
    assert m.value is None and "collinear" in m.reason
    m = measure_characteristic("distance", [top], {}, 2.0)
    assert m.value is None and "two faces" in m.reason
    bad = FacePoints("Face6", "plane", top.params, np.zeros((10, 2)))
    assert "(N,3)" in measure_characteristic("distance", [bad, bottom], {}, 2.0).reason
    # a datum may serve as the second face
    assert measure_characteristic("distance", [top], {"A": bottom}, 2.0).value == pytest.approx(2.0, abs=0.001)
