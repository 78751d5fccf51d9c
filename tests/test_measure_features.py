"""Feature instances: faces grouped by the analytic surface they lie on (split holes, coplanar plane pieces,
n× patterns), and the CAD's own distance between two features."""

import numpy as np
import pytest

from freecad_voxinspect.measure.features import group_features, nominal_distance, nominal_size, opposite_planes, same_surface


def plane(n, p):
    n = np.asarray(n, float) / np.linalg.norm(n)
    return "plane", {"normal": n, "point": np.asarray(p, float), "offset": float(n @ np.asarray(p, float))}


def cyl(c, r, axis=(0, 0, 1), convex=False):
    return "cylinder", {"axis": np.asarray(axis, float), "center": np.asarray(c, float), "radius": r,
                        "convex": convex}


def test_split_hole_and_coplanar_pieces_are_one_feature_each():
    faces = [("Face12", *cyl((10, 5, 0), 3.0)), ("Face13", *cyl((10, 5, 7.5), 3.0)),  # two halves, one axis
             ("Face14", *cyl((30, 5, 0), 3.0)), ("Face15", *cyl((30, 5, -2), 3.0)),   # the next hole
             ("Face2", *plane((0, 0, 1), (0, 0, 10))), ("Face8", *plane((0, 0, 1), (50, 20, 10))),  # coplanar
             ("Face9", *plane((0, 0, -1), (0, 0, 0)))]                                  # the opposite side
    assert group_features(faces) == [["Face12", "Face13"], ["Face14", "Face15"], ["Face2", "Face8"], ["Face9"]]


def test_what_is_not_the_same_surface():
    assert not same_surface(*plane((0, 0, 1), (0, 0, 10)), *plane((0, 0, 1), (0, 0, 10.01)))  # a step
    assert not same_surface(*plane((0, 0, 1), (0, 0, 0)), *plane((0, 0, -1), (0, 0, 0)))     # other side
    assert not same_surface(*cyl((0, 0, 0), 3.0), *cyl((0, 0, 0), 3.01))                      # other radius
    assert not same_surface(*cyl((0, 0, 0), 3.0), *cyl((0, 0, 0), 3.0, convex=True))         # pin vs hole
    assert not same_surface(*cyl((0, 0, 0), 3.0), *cyl((0, 0, 0), 3.0, axis=(1, 0, 0)))
    assert same_surface(*cyl((0, 0, 0), 3.0), *cyl((0, 0, 5), 3.0, axis=(0, 0, -1)))          # axis sense free
    assert not same_surface("other", {}, "other", {})                                         # free-form: alone
    assert group_features([("Face1", "other", {}), ("Face2", "other", {})]) == [["Face1"], ["Face2"]]


def test_a_six_hole_pattern_is_six_features():
    faces = []
    for k in range(6):
        c = (40 * np.cos(k * np.pi / 3), 40 * np.sin(k * np.pi / 3), 0)
        faces += [(f"Face{2 * k + 1}", *cyl(c, 4.0)), (f"Face{2 * k + 2}", *cyl(c, 4.0))]
    groups = group_features(faces)
    assert len(groups) == 6 and all(len(g) == 2 for g in groups)


def test_nominal_distance_between_features():
    top, bottom = plane((0, 0, 1), (5, 5, 20)), plane((0, 0, -1), (0, 0, 0))
    assert nominal_distance(*top, *bottom) == pytest.approx(20.0)
    assert opposite_planes(top[1], bottom[1])
    assert not opposite_planes(top[1], plane((0, 0, 1), (0, 0, 5))[1])
    side = plane((1, 0, 0), (-3, 0, 0))
    assert nominal_distance(*top, *side) is None                         # not parallel: no single distance
    hole = cyl((12, 5, 0), 2.0)
    assert nominal_distance(*side, *hole) == pytest.approx(15.0)         # plane to a parallel axis
    assert nominal_distance(*top, *hole) is None                         # axis across the plane
    assert nominal_distance(*hole, *cyl((12, 30, 3), 2.0)) == pytest.approx(25.0)
    assert nominal_size(*hole, as_radius=False) == pytest.approx(4.0)
    assert nominal_size(*top, as_radius=True) is None


def test_drafted_walls_still_have_a_distance():
    from freecad_voxinspect.measure.features import drafted_distance

    t = np.radians(1.0)  # a 1° draft on one wall of a 4 mm rib
    a = plane((-1, 0, 0), (0, 0, 0))
    b = plane((np.cos(t), 0, np.sin(t)), (4, 0, 0))
    assert nominal_distance(*a, *b) is None
    assert drafted_distance(a[1], (0, 0, 5), b[1], (4, 0, 5)) == pytest.approx(4.0, abs=0.1)
    assert opposite_planes(a[1], b[1], np.radians(3)) and not opposite_planes(a[1], b[1])
    c = plane((np.cos(0.2), np.sin(0.2), 0), (4, 0, 0))  # 11°: not a draft
    assert drafted_distance(a[1], (0, 0, 5), c[1], (4, 0, 5)) is None
