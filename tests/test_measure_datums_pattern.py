"""Datums made of several features (issue #11, ISO 5459 / ASME Y14.5-2018 §7.8, §7.12): a common datum axis A-B of
two coaxial cylinders of different radii, a common plane of coplanar pieces, a pattern of parallel holes as one
datum feature (direction, centre, clocking fitted as one rigid pattern) — and the refusals (non-coaxial or
non-parallel "common" axes, non-coplanar planes, mixed kinds). Seeded synthetic points on exact surfaces, σ = 4 µm."""

import math

import numpy as np

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.fitting import cylinder_surface
from freecad_voxinspect.measure.position import datum_frame
from freecad_voxinspect.nominal.faces import Nominal, NominalFace
from freecad_voxinspect.pipeline.inspection import _datum_feature, _groups, on_nominal_surface

SIGMA = 0.004


def rot_z(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_y(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def cyl_points(rng, center, axis, r, z0, z1, n, arc=(0.0, 2 * math.pi)):
    """Points on the cylinder of radius ``r`` about the line (center, axis), axial range [z0, z1] from center."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.array([1.0, 0, 0]) - axis * axis[0]
    if np.linalg.norm(e1) < 0.5:
        e1 = np.array([0, 1.0, 0]) - axis * axis[1]
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    th, z = rng.uniform(*arc, n), rng.uniform(z0, z1, n)
    return (np.asarray(center, float) + r * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2))
            + np.outer(z, axis) + rng.normal(0, SIGMA, (n, 3)))


def plane_points(rng, center, e1, e2, l1, l2, n):
    a, b = rng.uniform(-l1 / 2, l1 / 2, n), rng.uniform(-l2 / 2, l2 / 2, n)
    return np.asarray(center, float) + np.outer(a, e1) + np.outer(b, e2) + rng.normal(0, SIGMA, (n, 3))


def cyl_face(name, center, axis, r, convex=False):
    return NominalFace(name, "cylinder", {"axis": np.asarray(axis, float), "center": np.asarray(center, float),
                                          "radius": r, "convex": convex}, 1.0, np.zeros((2, 3)))


def plane_face(name, point, normal):
    n = np.asarray(normal, float)
    return NominalFace(name, "plane", {"normal": n, "point": np.asarray(point, float),
                                       "offset": float(n @ np.asarray(point, float))}, 1.0, np.zeros((2, 3)))


def nominal_of(faces):
    return Nominal("synthetic", tuple(faces), bbox=np.array([[-100.0, -100, -100], [100, 100, 100]]))


def datum(label, nominal, pts_by_face, common=False):
    """``inspection._datum_feature`` of the faces in ``pts_by_face`` (name → points)."""
    def feature_points(group):
        got = [pts_by_face[f] for f in group]
        f0 = nominal.face(group[0])
        return FacePoints("+".join(group), f0.kind, f0.params, np.vstack(got)), "", []

    return _datum_feature(label, _groups(nominal, list(pts_by_face)), nominal, feature_points, common)


# ----------------------------------------------------------------------------------------- common axis A-B
def common_axis_part(rng, move=np.eye(3), shift=np.zeros(3), arc=(0.0, 2 * math.pi)):
    """A shaft A (Ø10, z 0…20) and a bore B (Ø16, z 40…60) on the nominal axis x = y = 0, the actual part moved by
    (move, shift) about the origin, each size off its nominal (A +6 µm, B −8 µm)."""
    axis = move @ np.array([0, 0, 1.0])
    c = shift
    nom = nominal_of([cyl_face("Face1", [0, 0, 10], [0, 0, 1], 5.0, True),
                      cyl_face("Face2", [0, 0, 50], [0, 0, 1], 8.0, False)])
    pts = {"Face1": cyl_points(rng, c, axis, 5.006, 0, 20, 4000, arc),
           "Face2": cyl_points(rng, c, axis, 7.992, 40, 60, 4000, arc)}
    return nom, pts, c, axis


def _line_dist(p, c, a):
    q = np.asarray(p, float) - c
    return float(np.linalg.norm(q - a * (q @ a)))


def test_common_axis_of_two_coaxial_cylinders_is_the_true_axis():
    rng = np.random.default_rng(1)
    tilt = rot_y(0.002)
    nom, pts, c, axis = common_axis_part(rng, tilt, np.array([0.02, -0.01, 0.0]), arc=(0.2, 0.2 + math.pi))
    fp, why = datum("A-B", nom, pts, common=True)
    assert why == "" and fp.kind == "cylinder"
    fit = cylinder_surface(fp.points, fp.params, fp.name).fit
    assert abs(abs(float(fit.axis @ axis)) - 1) < 1e-7  # direction within 0.45 mrad of the true one (tilt 2 mrad)
    for z in (0.0, 60.0):  # the fitted common axis lies on the true one over the whole length
        p = fit.center + fit.axis * ((np.array([0, 0, z]) - fit.center) @ fit.axis)
        assert _line_dist(p, c, axis) < 0.002
    # coaxiality of a third cylinder on the true axis relative to A-B: ~0 (a wrong axis would show the 2 mrad tilt)
    feat = FacePoints("Face3", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.array([0, 0, 90.0]),
                                            "radius": 4.0, "convex": True}, cyl_points(rng, c, axis, 4.0, 80, 100, 3000))
    m = measure_characteristic("concentricity", [feat], {"A-B": fp}, None)
    assert m.value is not None and m.value < 0.006


def test_common_axis_is_not_one_of_the_two_axes():
    """Two cylinders whose actual axes are 20 µm apart: the common axis lies between them, not on A's."""
    rng = np.random.default_rng(2)
    nom = nominal_of([cyl_face("Face1", [0, 0, 10], [0, 0, 1], 5.0, True),
                      cyl_face("Face2", [0, 0, 50], [0, 0, 1], 8.0, False)])
    pts = {"Face1": cyl_points(rng, [0.02, 0, 0], [0, 0, 1], 5.0, 0, 20, 4000),
           "Face2": cyl_points(rng, [-0.02, 0, 0], [0, 0, 1], 8.0, 40, 60, 4000)}
    fp, why = datum("A-B", nom, pts, common=True)
    fit = cylinder_surface(fp.points, fp.params, fp.name).fit
    x_at = lambda z: float((fit.center + fit.axis * ((z - fit.center[2]) / fit.axis[2]))[0])
    assert abs(x_at(10) - 0.02) < 0.004 and abs(x_at(50) + 0.02) < 0.004  # the line through both centres


def test_non_coaxial_common_axis_is_refused():
    rng = np.random.default_rng(3)
    nom = nominal_of([cyl_face("Face1", [0, 0, 10], [0, 0, 1], 5.0), cyl_face("Face2", [30, 0, 10], [0, 0, 1], 5.0)])
    pts = {"Face1": cyl_points(rng, [0, 0, 0], [0, 0, 1], 5.0, 0, 20, 500),
           "Face2": cyl_points(rng, [30, 0, 0], [0, 0, 1], 5.0, 0, 20, 500)}
    fp, why = datum("A-B", nom, pts, common=True)
    assert fp is None and "not coaxial" in why and "A-B" in why
    skew = nominal_of([cyl_face("Face1", [0, 0, 10], [0, 0, 1], 5.0), cyl_face("Face2", [0, 0, 50], [1, 0, 0], 5.0)])
    fp, why = datum("A-B", skew, pts, common=True)
    assert fp is None and "not parallel" in why


def test_common_plane_of_coplanar_pieces_and_refusals():
    rng = np.random.default_rng(4)
    nom = nominal_of([plane_face("Face1", [-20, 0, 0], [0, 0, 1]), plane_face("Face2", [20, 0, 0], [0, 0, 1]),
                      plane_face("Face3", [20, 0, 1.0], [0, 0, 1]), cyl_face("Face4", [0, 0, 0], [0, 0, 1], 3.0)])
    a = plane_points(rng, [-20, 0, 0.01], [1, 0, 0], [0, 1, 0], 10, 10, 2000)
    b = plane_points(rng, [20, 0, -0.01], [1, 0, 0], [0, 1, 0], 10, 10, 2000)
    fp, why = datum("A-B", nom, {"Face1": a, "Face2": b}, common=True)
    assert why == "" and fp.kind == "plane" and len(fp.points) == 4000
    # one plane through both pieces: tilted by atan(0.02/40) about y, not either piece's own plane
    drf = datum_frame([fp], measured=True)
    assert abs(abs(drf.rotation[0] @ np.array([1, 0, 0])) - 0.0005) < 0.0001
    fp, why = datum("A-B", nom, {"Face1": a, "Face3": b}, common=True)
    assert fp is None and "not coplanar" in why
    fp, why = datum("A-B", nom, {"Face1": a, "Face4": cyl_points(rng, [0, 0, 0], [0, 0, 1], 3, 0, 5, 300)}, True)
    assert fp is None and "not supported" in why


# ----------------------------------------------------------------------------------------- pattern datum
S = 10.0  # holes at (±S, ±S), axis z, depth 0…−8 below datum plane A (z = 0, normal −z... outward +z here)
HOLES = [(S, S), (-S, S), (-S, -S), (S, -S)]


def pattern_part(rng, shift_first=(0.0, 0.0), move=np.eye(3), offset=np.zeros(3)):
    """Plate: datum A the top z = 0 (normal +z), datum B a 4× Ø6 hole pattern, the toleranced Ø4 hole at (30, 0).
    The actual part (points) moved rigidly by (move, offset); hole 1 shifted by ``shift_first`` on the part."""
    faces = [plane_face("Face1", [0, 0, 0], [0, 0, 1])]
    faces += [cyl_face(f"Face{i + 2}", [x, y, -4], [0, 0, 1], 3.0) for i, (x, y) in enumerate(HOLES)]
    faces.append(cyl_face("Face9", [30, 0, -4], [0, 0, 1], 2.0))
    nom = nominal_of(faces)
    place = lambda p: p @ move.T + offset
    pts = {"Face1": place(plane_points(rng, [0, 0, 0], [1, 0, 0], [0, 1, 0], 70, 40, 4000))}
    for i, (x, y) in enumerate(HOLES):
        dx, dy = shift_first if i == 0 else (0.0, 0.0)
        pts[f"Face{i + 2}"] = place(cyl_points(rng, [x + dx, y + dy, 0], [0, 0, 1], 3.0, -8, 0, 2500))
    feat_pts = place(cyl_points(rng, [30, 0, 0], [0, 0, 1], 2.0, -8, 0, 2500))
    feat = FacePoints("Face9", "cylinder", nom.face("Face9").params, feat_pts)
    return nom, pts, feat


def pattern_datums(nom, pts):
    a = FacePoints("A", "plane", nom.face("Face1").params, pts["Face1"])
    b, why = datum("B", nom, {k: v for k, v in pts.items() if k != "Face1"})
    assert why == "" and b.kind == "pattern"
    return a, b


def test_pattern_datum_on_a_perfect_part_in_another_pose_gives_zero_position():
    rng = np.random.default_rng(5)
    nom, pts, feat = pattern_part(rng, move=rot_z(0.003) @ rot_y(0.001), offset=np.array([0.05, -0.03, 0.02]))
    a, b = pattern_datums(nom, pts)
    m = measure_characteristic("position", [feat], {"A": a, "B": b}, None)
    assert m.value is not None and m.value < 0.004  # the pose is absorbed by the DRF: 3 mrad × 30 mm would be 0.18
    m_prim = measure_characteristic("position", [feat], {"B": b}, None)  # the pattern alone (primary)
    assert m_prim.value is not None and m_prim.value < 0.004


def test_pattern_datum_one_hole_shifted_moves_and_clocks_the_frame():
    """Hole 1 at (S, S) shifted δ in x: the pattern's rigid LS fit moves the origin δ/4 in x and turns the frame
    by θ = −atan(δ / (8S + δ)) about z (2-D Procrustes of the four centres) — the Ø4 hole at (30, 0), exactly at
    its nominal place on the part, then shows the position 2·|R(−θ)·(P − o) − P|."""
    rng = np.random.default_rng(6)
    delta = 0.1
    nom, pts, feat = pattern_part(rng, shift_first=(delta, 0.0))
    a, b = pattern_datums(nom, pts)
    drf_m, drf_n = datum_frame([a, b], measured=True), datum_frame([a, b], measured=False)
    theta = -math.atan(delta / (8 * S + delta))
    assert abs(drf_m.origin[0] - delta / 4) < 0.002 and abs(drf_m.origin[1]) < 0.002
    turn = math.atan2(float(np.cross(drf_n.rotation[1], drf_m.rotation[1]) @ np.array([0, 0, 1.0])),
                      float(drf_n.rotation[1] @ drf_m.rotation[1]))
    assert abs(turn - theta) < 1e-4
    p = np.array([30.0, 0.0])
    o = np.array([delta / 4, 0.0])
    r = np.array([[math.cos(-theta), -math.sin(-theta)], [math.sin(-theta), math.cos(-theta)]])
    expected = 2 * float(np.linalg.norm(r @ (p - o) - p))
    m = measure_characteristic("position", [feat], {"A": a, "B": b}, None)
    assert abs(expected - 0.0902) < 0.001
    assert abs(m.value - expected) < 0.004
    # and the frame of the pattern is not the frame of its first hole: a single hole as B would give 2·δ = 0.2
    single = FacePoints("B1", "cylinder", nom.face("Face2").params, pts["Face2"])
    assert abs(measure_characteristic("position", [feat], {"A": a, "B": single}, None).value - 2 * delta) < 0.006


def test_pattern_datum_bestfit_mode_projects_each_member():
    rng = np.random.default_rng(7)
    nom, pts, feat = pattern_part(rng, shift_first=(0.1, 0.0))
    _, b = pattern_datums(nom, pts)
    on = on_nominal_surface(b)
    idx = b.params["index"]
    r = np.hypot(on.points[idx == 0, 0] - S, on.points[idx == 0, 1] - S)
    assert np.allclose(r, 3.0, atol=1e-9)  # on the nominal hole, the 0.1 mm shift gone


def test_pattern_of_non_parallel_or_mixed_features_is_refused():
    rng = np.random.default_rng(8)
    nom = nominal_of([cyl_face("Face1", [0, 0, 0], [0, 0, 1], 3.0), cyl_face("Face2", [20, 0, 0], [1, 0, 0], 3.0),
                      plane_face("Face3", [0, 0, 5], [0, 0, 1])])
    c = cyl_points(rng, [0, 0, 0], [0, 0, 1], 3, 0, 5, 300)
    fp, why = datum("B", nom, {"Face1": c, "Face2": c})
    assert fp is None and "not parallel" in why
    fp, why = datum("B", nom, {"Face1": c, "Face3": c})
    assert fp is None and "not supported" in why


def test_primary_axis_tilt_lever_does_not_depend_on_the_cad_origin():
    """The primary pattern's (or axis') tilt uncertainty acts over the distance along the axis from the datum's centre,
    not from the CAD origin (which no datum fixes along the axis): the same part 200 mm along z, same uncertainty."""
    us = []
    for dz in (0.0, 200.0):
        rng = np.random.default_rng(9)
        nom, pts, feat = pattern_part(rng)
        off = np.array([0, 0, dz])
        moved = lambda fp: FacePoints(fp.name, fp.kind, {**fp.params, "center": fp.params["center"] + off}, fp.points + off)
        nom = nominal_of([NominalFace(f.name, f.kind, {**f.params, **({"center": f.params["center"] + off}
                                                                        if "center" in f.params else {})},
                                      1.0, np.zeros((2, 3))) for f in nom.faces])
        _, b = pattern_datums(nom, {k: v + off for k, v in pts.items()})
        m = measure_characteristic("position", [moved(feat)], {"B": b}, None)
        assert m.value < 0.004
        single = FacePoints("B1", "cylinder", nom.face("Face2").params, pts["Face2"] + off)
        us.append((m.uncertainty, measure_characteristic("position", [moved(feat)], {"B": single}, None).uncertainty))
    assert abs(us[0][0] - us[1][0]) < 1e-4 and abs(us[0][1] - us[1][1]) < 1e-4


def test_pattern_after_an_axis_or_as_tertiary_is_refused():
    rng = np.random.default_rng(10)
    nom, pts, feat = pattern_part(rng)
    a, b = pattern_datums(nom, pts)
    bore = FacePoints("C", "cylinder", nom.face("Face2").params, pts["Face2"])
    for dats in ({"C": bore, "B": b}, {"A": a, "C": bore, "B": b}):
        m = measure_characteristic("position", [feat], dats, None)
        assert m.value is None and "pattern as" in m.reason and "not supported" in m.reason


def test_measure_plan_evaluates_a_common_axis_a_b_not_a_alone():
    """``measure_plan``: the compartment "A-B" is one datum (the common axis of A and B), not A (with B dropped or
    taken as secondary). A's and B's actual axes are 40 µm apart at their centres, the coaxial Face3 lies on the line
    through them (the LS common axis): concentricity to A-B ~0, where A's axis alone gives ≈ 0.15; position to A-B is
    measured; a
    "common" axis A-C of parallel, separate axes is not measured, with the reason."""
    from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
    from freecad_voxinspect.pipeline.inspection import measure_plan
    from freecad_voxinspect.register.match import FaceMatch

    rng = np.random.default_rng(11)
    nom = nominal_of([cyl_face("Face1", [0, 0, 10], [0, 0, 1], 5.0, True),
                      cyl_face("Face2", [0, 0, 50], [0, 0, 1], 8.0, False),
                      cyl_face("Face3", [0, 0, 90], [0, 0, 1], 4.0, True),
                      cyl_face("Face4", [30, 0, 10], [0, 0, 1], 5.0, True)])
    # the common LS axis of the two segments (x = 0.02 over z 0…20, −0.02 over z 40…60, equal point densities): the
    # LS line through them, x = slope·(z − 30) with slope = Σ(z − 30)·x / Σ(z − 30)² = −0.8 / (2·(400 + 400/12))
    slope = -0.8 / (2 * (400 + 400 / 12))
    line = lambda z0: [slope * (0 - 30), 0, 0]  # its point at z = 0
    direction = np.array([slope, 0, 1.0])
    pts = [cyl_points(rng, [0.02, 0, 0], [0, 0, 1], 5.0, 0, 20, 3000),
           cyl_points(rng, [-0.02, 0, 0], [0, 0, 1], 8.0, 40, 60, 3000),
           cyl_points(rng, line(0), direction, 4.0, 80, 100, 3000),
           cyl_points(rng, [30, 0, 0], [0, 0, 1], 5.0, 0, 20, 3000)]
    start = np.cumsum([0] + [len(p) for p in pts])
    matches = {f"Face{i + 1}": FaceMatch(f"Face{i + 1}", np.arange(start[i], start[i + 1]), ()) for i in range(4)}
    chars = (Characteristic("T1", "concentricity", ("Face3",), 0.0, None, 0.05, ("A-B",)),
             Characteristic("T2", "position", ("Face3",), 0.0, None, 0.05, ("A-B",)),
             Characteristic("T3", "concentricity", ("Face3",), 0.0, None, 0.05, ("A-C",)),
             Characteristic("T4", "concentricity", ("Face3",), 0.0, None, 0.05, ("A",)))
    plan = Plan("test", "mm", chars, (Datum("A", ("Face1",)), Datum("B", ("Face2",)), Datum("C", ("Face4",))))
    got = {e["id"]: e for e in measure_plan(plan, nom, matches, np.vstack(pts))}
    assert got["T1"]["verdict"] == "accept" and got["T1"]["value"] < 0.008, got["T1"]
    assert got["T2"]["value"] is not None and got["T2"]["value"] < 0.008, got["T2"]
    assert got["T3"]["verdict"] == "not measured" and "not coaxial" in got["T3"]["reason"], got["T3"]
    assert got["T4"]["value"] > 0.12  # A alone: the frame the old evaluation used
