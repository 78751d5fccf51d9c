"""Size of cylindrical faces (ISO 14405-1): LS diameter accuracy Ø2…Ø100 incl. partial arcs, inscribed /
circumscribed ordering, uncertainty behaviour, rigid-motion invariance and degenerate input."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.size import diameter, radius
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U

SIGMA = 0.004


def rotation(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def moved(face: FacePoints, rot, t) -> FacePoints:
    p = dict(face.params, axis=rot @ face.params["axis"], center=rot @ face.params["center"] + t)
    return FacePoints(face.name, face.kind, p, face.points @ rot.T + t)


def cylinder_face(rng, d, length, n, arc_deg=360.0, convex=False, sigma=SIGMA, radial=None, start=0.0):
    """Points on a cylinder of diameter d along z over ``arc_deg`` (noise σ in 3-D); nominal radius off by 5 µm."""
    th = start + rng.uniform(0, np.radians(arc_deg), n)
    z = rng.uniform(0, length, n)
    r = d / 2 + (radial(th, z) if radial else 0.0)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th), z]) + rng.normal(0, sigma, (n, 3))
    params = {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "radius": d / 2 + 0.005, "convex": convex}
    return FacePoints("Face3", "cylinder", params, pts)


@pytest.mark.parametrize("d", [2, 5, 12, 40, 100])
@pytest.mark.parametrize("arc", [360, 120])
def test_diameter_within_3_micrometre_full_and_partial(d, arc):
    rng = np.random.default_rng(int(d * 10 + arc))
    face = cylinder_face(rng, d, length=max(3.0, d / 4), n=3000, arc_deg=arc, start=rng.uniform(0, 6))
    rot, t = rotation(rng.normal(size=4)), rng.uniform(-100, 100, 3)
    m = measure_characteristic("diameter", [moved(face, rot, t)], {}, float(d))
    assert abs(m.value - d) < 0.003, m.methods
    assert m.uncertainty >= INSTRUMENT_U
    if arc == 360:
        assert m.methods["max_inscribed"] is not None
    else:  # an arc does not bound an inscribed / circumscribed circle
        assert m.methods["max_inscribed"] is None and m.methods["min_circumscribed"] is None
        assert 115 < m.methods["coverage_deg"] < 121


def test_partial_arc_is_less_certain_than_full_circle():
    rng = np.random.default_rng(3)
    full = diameter(cylinder_face(rng, 10, 5, 3000, 360), instrument=0.0)
    arc = diameter(cylinder_face(rng, 10, 5, 3000, 90), instrument=0.0)
    assert arc.uncertainty > 3 * full.uncertainty


@pytest.mark.parametrize("convex", [False, True])
def test_inscribed_least_squares_circumscribed_ordering(convex):
    rng = np.random.default_rng(4)
    # a slightly lobed bore / pin (3-UPR, 6 µm) with noise
    face = cylinder_face(rng, 20, 10, 6000, convex=convex, radial=lambda th, z: 0.006 * np.cos(3 * th))
    m = diameter(face)
    mt = m.methods
    assert mt["max_inscribed_raw"] <= mt["max_inscribed"] <= mt["least_squares"] <= mt["min_circumscribed"] \
        <= mt["min_circumscribed_raw"]
    # filtered envelopes see the lobes (±6 µm in radius), not the noise
    assert abs((mt["min_circumscribed"] - mt["max_inscribed"]) / 2 - 0.012) < 0.004
    env = diameter(face, method="envelope")
    assert env.value == (mt["min_circumscribed"] if convex else mt["max_inscribed"])
    assert radius(face).value == pytest.approx(mt["least_squares"] / 2, abs=1e-12)


def test_noise_free_envelopes_are_exact():
    rng = np.random.default_rng(5)
    face = cylinder_face(rng, 8, 4, 2000, sigma=0.0, radial=lambda th, z: 0.01 * np.cos(2 * th))
    mt = diameter(face).methods
    # r = 4 + 0.01 cos 2θ: inscribed radius 3.99, circumscribed 4.01 (centre at the origin by symmetry)
    assert mt["max_inscribed_raw"] == pytest.approx(7.98, abs=2e-5)
    assert mt["min_circumscribed_raw"] == pytest.approx(8.02, abs=2e-5)


def test_uncertainty_shrinks_with_points_and_never_below_instrument_term():
    us = [diameter(cylinder_face(np.random.default_rng(6), 10, 5, n)).uncertainty for n in (100, 10000)]
    assert us[1] < us[0] and min(us) >= INSTRUMENT_U
    fit = [diameter(cylinder_face(np.random.default_rng(6), 10, 5, n), instrument=0.0).uncertainty for n in (100, 10000)]
    assert 6 < fit[0] / fit[1] < 15


@settings(max_examples=5, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.lists(st.floats(-300, 300), min_size=3, max_size=3))
def test_size_invariant_to_rigid_motion(q, t):
    face = cylinder_face(np.random.default_rng(7), 6, 4, 1500, radial=lambda th, z: 0.004 * np.cos(2 * th))
    base = diameter(face)
    m = diameter(moved(face, rotation(q), np.array(t)))
    for key in ("least_squares", "max_inscribed", "min_circumscribed", "max_inscribed_raw"):
        assert abs(m.methods[key] - base.methods[key]) < 1e-8
    assert abs(m.uncertainty - base.uncertainty) < 1e-9


def test_degenerate_cylinders_give_clear_reasons():
    rng = np.random.default_rng(8)
    face = cylinder_face(rng, 10, 5, 500)
    few = FacePoints(face.name, "cylinder", face.params, face.points[:2])
    m = measure_characteristic("diameter", [few], {}, 10.0)
    assert m.value is None and "only 2 points" in m.reason
    line = FacePoints(face.name, "cylinder", face.params, np.column_stack([np.full(40, 5.0), np.zeros(40), np.linspace(0, 5, 40)]))
    m = measure_characteristic("diameter", [line], {}, 10.0)
    assert m.value is None and "collinear" in m.reason
    plane = FacePoints("Face1", "plane", {"normal": np.array([0, 0, 1.0]), "point": np.zeros(3)}, face.points)
    m = measure_characteristic("diameter", [plane], {}, 10.0)
    assert m.value is None and "cylindrical face" in m.reason
    ring = cylinder_face(rng, 10, 0.0, 400)  # one section only: circle with the nominal axis
    m = measure_characteristic("diameter", [ring], {}, 10.0)
    assert abs(m.value - 10.0) < 0.003
    arc = diameter(cylinder_face(rng, 10, 5, 800, 100), method="max_inscribed")
    assert arc.value is None and "max inscribed size undefined" in arc.reason
