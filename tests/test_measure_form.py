"""Form tolerances: flatness of warped faces against analytic minimum zones, minimum zone ≤ LS range,
robustness to isolated outliers, straightness, roundness, cylindricity, verdict sanity, rigid-motion
invariance and degenerate input — on seeded synthetic scans (σ = 4 µm)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from freecad_voxinspect.measure.decide import decide
from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.form import cylindricity, flatness, roundness, straightness
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U
from freecad_voxinspect.measure.zone import plane_zone
from rigid import moved, rotation

SIGMA = 0.004
LU, LV = 25.0, 10.0


def warped_face(rng, warp, n=6000, sigma=SIGMA) -> FacePoints:
    """A 25 × 10 face at z = warp(u, v) + noise (u along x, v along y)."""
    u, v = rng.uniform(-LU / 2, LU / 2, n), rng.uniform(-LV / 2, LV / 2, n)
    pts = np.column_stack([u, v, warp(u, v) + rng.normal(0, sigma, n)])
    return FacePoints("Face1", "plane", {"normal": np.array([0, 0, 1.0]), "point": np.zeros(3), "offset": 0.0}, pts)


def bowl(u, v):  # z = a u² + b v²: minimum zone = a (LU/2)² + b (LV/2)² = 20 + 10 µm
    return 0.020 / (LU / 2) ** 2 * u ** 2 + 0.010 / (LV / 2) ** 2 * v ** 2


def twist(u, v):  # z = c u v: minimum zone = 2 c (LU/2)(LV/2) = 25 µm (corner argument)
    return 0.025 / (2 * (LU / 2) * (LV / 2)) * u * v


def sink(u, v):  # a 20 µm sink mark on a flat face
    return -0.020 * np.exp(-((u - 4) ** 2 + (v - 0.5) ** 2) / (2 * 1.5 ** 2))


@pytest.mark.parametrize("warp, truth", [(bowl, 0.030), (twist, 0.025)])
@pytest.mark.parametrize("seed", [1, 2])
def test_warped_flatness_within_5_micrometre_of_analytic_minimum_zone(warp, truth, seed):
    rng = np.random.default_rng(seed)
    face = warped_face(rng, warp)
    rot, t = rotation(rng.normal(size=4)), rng.uniform(-100, 100, 3)
    m = measure_characteristic("flatness", [moved(face, rot, t)], {}, None)
    assert abs(m.value - truth) < 0.005, m.methods
    mt = m.methods
    assert mt["minimum_zone"] <= mt["least_squares"]
    assert mt["minimum_zone"] > truth + 0.015  # raw points: the noise inflates the zone
    assert m.uncertainty >= INSTRUMENT_U
    # verdicts: a tolerance the face truly violates is never accepted, one it truly meets never rejected
    assert decide(m.value, m.uncertainty, None, truth - 0.005) != "accept"
    assert decide(m.value, m.uncertainty, None, truth + 0.005) != "reject"


def test_minimum_zone_is_exact_on_noise_free_analytic_warps():
    rng = np.random.default_rng(3)
    for warp, truth in ((bowl, 0.030), (twist, 0.025)):
        face = warped_face(rng, warp, n=4000, sigma=0.0)
        corners = np.array([[sx * LU / 2, sy * LV / 2] for sx in (-1, 1) for sy in (-1, 1)] + [[0, 0]])
        pts = np.vstack([face.points, np.column_stack([corners, warp(corners[:, 0], corners[:, 1])])])
        width, _ = plane_zone(pts, np.array([0, 0, 1.0]))
        assert width == pytest.approx(truth, abs=1e-9)
        m = flatness(FacePoints("Face1", "plane", face.params, pts))
        assert m.methods["minimum_zone"] == pytest.approx(truth, abs=1e-9)
        assert abs(m.value - truth) < 0.001


def test_sink_mark_is_kept_by_the_filter():
    rng = np.random.default_rng(4)
    dense = warped_face(rng, sink, n=40000, sigma=0.0)
    truth, _ = plane_zone(dense.points, np.array([0, 0, 1.0]))
    m = flatness(warped_face(rng, sink, n=8000))
    assert 0.018 < truth < 0.0201
    assert abs(m.value - truth) < 0.005


def test_robust_flatness_ignores_three_isolated_outliers():
    rng = np.random.default_rng(5)
    face = warped_face(rng, bowl)
    clean = flatness(face)
    pts = face.points.copy()
    pts[[10, 200, 3000], 2] += [0.080, -0.060, 0.050]
    dirty = flatness(FacePoints(face.name, face.kind, face.params, pts))
    assert dirty.methods["outliers"] >= 3
    assert abs(dirty.value - clean.value) < 0.001
    assert dirty.methods["minimum_zone"] > clean.methods["minimum_zone"] + 0.03
    assert dirty.methods["minimum_zone_inliers"] < clean.methods["minimum_zone"] + 0.002
    assert dirty.points_used <= len(pts) - 3


def test_form_uncertainty_shrinks_with_points():
    u = [flatness(warped_face(np.random.default_rng(6), bowl, n=n), instrument=0.0).uncertainty for n in (500, 50000)]
    assert u[1] < 0.75 * u[0]
    assert flatness(warped_face(np.random.default_rng(6), bowl, n=50000)).uncertainty >= INSTRUMENT_U


def test_straightness_of_a_bowed_face_along_its_length():
    rng = np.random.default_rng(7)
    a = 0.016 / (LU / 2) ** 2  # every line element along u is a parabola: zone a (LU/2)² = 16 µm
    face = warped_face(rng, lambda u, v: a * u ** 2, n=8000)
    m = straightness(face)
    assert abs(m.value - 0.016) < 0.004
    assert abs(m.methods["along_length"] - m.value) < 1e-12
    assert m.methods["along_width"] < 0.004  # across the bow the lines are straight
    assert m.methods["minimum_zone"] > m.value


def cylinder_face(rng, d, length, n, radial=None, sigma=SIGMA, arc=360.0) -> FacePoints:
    th, z = rng.uniform(0, np.radians(arc), n), rng.uniform(0, length, n)
    r = d / 2 + (radial(th, z) if radial else 0.0)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th), z]) + rng.normal(0, sigma, (n, 3))
    return FacePoints("Face4", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "radius": d / 2,
                                            "convex": True}, pts)


def test_roundness_of_an_oval_and_cylindricity_of_a_taper():
    rng = np.random.default_rng(8)
    oval = cylinder_face(rng, 20, 10, 20000, radial=lambda th, z: 0.008 * np.cos(2 * th))
    r = roundness(oval)
    assert abs(r.value - 0.016) < 0.004  # radial peak-to-valley of ±8 µm ovality
    assert r.methods["minimum_zone"] > r.value + 0.01
    taper = cylinder_face(rng, 20, 10, 20000, radial=lambda th, z: 0.012 * z / 10)
    c = cylindricity(taper)
    assert abs(c.value - 0.012) < 0.004  # the radius grows 12 µm along the length
    assert c.methods["minimum_zone"] <= c.methods["least_squares"]
    assert roundness(taper).value < 0.005  # every section of a cone is round
    s = straightness(taper)
    assert s.value < 0.005  # and its generatrices are straight


@settings(max_examples=4, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.lists(st.floats(-300, 300), min_size=3, max_size=3))
def test_form_invariant_to_rigid_motion(q, t):
    rot, tt = rotation(q), np.array(t)
    face = warped_face(np.random.default_rng(9), bowl, n=1500)
    cyl = cylinder_face(np.random.default_rng(9), 10, 5, 1500, radial=lambda th, z: 0.005 * np.cos(3 * th))
    for fn, f in ((flatness, face), (straightness, face), (roundness, cyl), (cylindricity, cyl), (straightness, cyl)):
        base, m = fn(f), fn(moved(f, rot, tt))
        assert abs(m.value - base.value) < 1e-7, fn.__name__
        assert abs(m.methods["minimum_zone"] - base.methods["minimum_zone"]) < 1e-7


def test_degenerate_form_input_gives_clear_reasons():
    rng = np.random.default_rng(10)
    face = warped_face(rng, bowl, n=300)
    m = measure_characteristic("flatness", [FacePoints("Face1", "plane", face.params, face.points[:2])], {}, None)
    assert m.value is None and "only 2 points" in m.reason
    line = np.column_stack([np.linspace(0, 5, 30), np.linspace(0, 1, 30), np.zeros(30)])
    m = measure_characteristic("flatness", [FacePoints("Face1", "plane", face.params, line)], {}, None)
    assert m.value is None and "collinear" in m.reason
    cyl = cylinder_face(rng, 10, 5, 300)
    assert "planar face" in measure_characteristic("flatness", [cyl], {}, None).reason
    assert "cylindrical face" in measure_characteristic("roundness", [face], {}, None).reason
    assert "cylindrical face" in measure_characteristic("cylindricity", [face], {}, None).reason
    # few points: no filter, still a value
    small = flatness(warped_face(rng, bowl, n=20))
    assert small.value is not None and small.value <= small.methods["least_squares"]
