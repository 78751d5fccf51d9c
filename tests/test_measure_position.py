"""Location tolerances: position of a hole axis in the A|B|C datum reference frame (known offsets and tilt,
independence from how the scan sits in CAD coordinates), missing and parallel datums, position of a
plane, coaxiality, runout, the dispatcher's unsupported kinds — seeded synthetic scans, σ = 4 µm."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.position import coaxiality, datum_frame, position, runout
from rigid import axis_rotation, moved, rotation

SIGMA = 0.004


def with_points(face: FacePoints, pts) -> FacePoints:
    return FacePoints(face.name, face.kind, face.params, pts)


def plane(name, rng, center, e1, e2, l1, l2, n, shift=0.0) -> FacePoints:
    center, e1, e2 = (np.asarray(x, float) for x in (center, e1, e2))
    normal = np.cross(e1, e2)
    a, b = rng.uniform(-l1 / 2, l1 / 2, n), rng.uniform(-l2 / 2, l2 / 2, n)
    pts = center + shift * normal + np.outer(a, e1) + np.outer(b, e2) + rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "plane", {"normal": normal, "point": center, "offset": float(normal @ center)}, pts)


def hole(name, rng, nominal_center, actual_center, r, length, n, tilt=None, axis=(0, 0, 1)) -> FacePoints:
    axis = np.asarray(axis, float)
    th, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-length / 2, length / 2, n)
    e1 = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = e1 - axis * (e1 @ axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    local = r * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)) + np.outer(z, axis)
    if tilt is not None:
        local = local @ tilt.T
    pts = np.asarray(actual_center, float) + local + rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "cylinder", {"axis": axis, "center": np.asarray(nominal_center, float), "radius": r,
                                         "convex": False}, pts)


def block_datums(rng, n=3000):
    """A 30 × 20 × 5 block: A bottom (z = 0, normal −z), B side x = 0 (normal −x), C side y = 0 (normal −y)."""
    a = plane("Face1", rng, [15, 10, 0], [1, 0, 0], [0, -1, 0], 30, 20, n)
    b = plane("Face2", rng, [0, 10, 2.5], [0, 0, 1], [0, 1, 0], 5, 20, n)
    c = plane("Face3", rng, [15, 0, 2.5], [1, 0, 0], [0, 0, 1], 30, 5, n)
    return {"A": a, "B": b, "C": c}


def test_position_of_an_offset_hole_within_2_micrometre():
    rng = np.random.default_rng(1)
    dat = block_datums(rng)
    h = hole("Face9", rng, [10, 6, 2.5], [10.012, 5.995, 2.5], 2, 5, 4000)
    m = measure_characteristic("position", [h], dat, None)
    assert abs(m.value - 2 * np.hypot(0.012, 0.005)) < 0.002
    dev = m.methods["deviation"]  # DRF axes: A normal, B normal, C normal (outward: −z, −x, −y)
    assert abs(dev["b"] - (-0.012)) < 0.001 and abs(dev["c"] - 0.005) < 0.001 and abs(dev["a"]) < 1e-9
    assert m.uncertainty >= 0.0039


def test_position_of_a_tilted_hole_counts_its_ends():
    rng = np.random.default_rng(2)
    dat = block_datums(rng)
    h = hole("Face9", rng, [10, 6, 2.5], [10, 6, 2.5], 2, 5, 4000, tilt=axis_rotation([1, 0, 0], 0.2))
    m = position(h, list(dat.values()))
    truth = 2 * 2.5 * np.sin(np.radians(0.2))  # each end 2.5 mm from the middle: Ø 17.5 µm
    assert abs(m.value - truth) < 0.002
    assert abs(m.methods["end_1"] - m.methods["end_2"]) < 0.002


def test_an_isolated_point_deep_in_a_hole_scanned_at_its_mouth_sets_neither_its_length_nor_its_tilt():
    """FTC-10 T34 (a wrong reject on the perfect part, bench/nist.py): a Ø2.46 × 12 hole, its points within 1.3 mm
    of its mouth and one of its drill point 11 mm deeper, 0.3 mm inside the wall (in the match band). That one
    point set the feature length and tilted the axis: position 0.85 mm against its Ø0.8 zone. It is isolated
    along the axis now; a hole seen at both its ends keeps its whole length."""
    rng = np.random.default_rng(7)
    dat = block_datums(rng)
    mouth = hole("Face9", rng, [10, 6, 2.5], [10, 6, 2.5], 1.23, 12, 400)
    pts = mouth.points[mouth.points[:, 2] > 2.5 + 6 - 1.3]  # 1.3 mm at the top end
    lone = np.array([[10 + 0.934, 6.0, 2.5 - 5.83]])  # near the bottom, 0.296 mm inside the wall
    m = position(with_points(mouth, np.vstack([pts, lone])), list(dat.values()))
    assert m.value < 0.02 and m.methods["length"] < 1.4, (m.value, m.methods["length"])
    both = mouth.points[np.abs(mouth.points[:, 2] - 2.5) > 6 - 1.3]  # both ends, 1.3 mm each
    m = position(with_points(mouth, both), list(dat.values()))
    assert m.value < 0.01 and m.methods["length"] > 11.5


@pytest.mark.parametrize("seed", [3, 4])
def test_position_follows_the_datums_not_the_cad_frame(seed):
    # the whole scan sits 0.05 mm / 0.2° off in CAD coordinates (imperfect alignment): the DRF removes it
    rng = np.random.default_rng(seed)
    dat = block_datums(rng)
    h = hole("Face9", rng, [10, 6, 2.5], [10.012, 5.995, 2.5], 2, 5, 4000)
    rot, t = rotation([1, 0.002, -0.001, 0.0015]), np.array([0.05, -0.03, 0.02])
    off = {k: with_points(v, v.points @ rot.T + t) for k, v in dat.items()}
    m = position(with_points(h, h.points @ rot.T + t), list(off.values()))
    assert abs(m.value - 2 * np.hypot(0.012, 0.005)) < 0.002
    # without the datums B, C the misalignment would show: it does, within A only
    m_a = position(with_points(h, h.points @ rot.T + t), [off["A"]])
    assert m_a.value > m.value + 0.02


@settings(max_examples=4, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.lists(st.floats(-300, 300), min_size=3, max_size=3))
def test_position_invariant_to_rigid_motion(q, t):
    rng = np.random.default_rng(5)
    dat = block_datums(rng, 800)
    h = hole("Face9", rng, [10, 6, 2.5], [10.01, 6.0, 2.5], 2, 5, 1500, tilt=axis_rotation([1, 0, 0], 0.1))
    rot, tt = rotation(q), np.array(t)
    base = position(h, list(dat.values()))
    m = position(moved(h, rot, tt), [moved(d, rot, tt) for d in dat.values()])
    assert abs(m.value - base.value) < 1e-7
    assert abs(m.uncertainty - base.uncertainty) < 1e-9


def test_missing_and_parallel_datums():
    rng = np.random.default_rng(6)
    dat = block_datums(rng)
    h = hole("Face9", rng, [10, 6, 2.5], [10.012, 6.0, 2.5], 2, 5, 3000)
    # only A and B: the remaining freedom is the CAD frame's (scan aligned), same answer here
    m = position(h, [dat["A"], dat["B"]])
    assert abs(m.value - 0.024) < 0.002
    top = plane("Face6", rng, [15, 10, 5], [1, 0, 0], [0, 1, 0], 30, 20, 1000)
    m = measure_characteristic("position", [h], {"A": dat["A"], "B": top}, None)
    assert m.value is None and "parallel to Face1" in m.reason
    m = measure_characteristic("position", [h], {}, None)
    assert m.value is None and "needs datums" in m.reason
    drf = datum_frame(list(dat.values()), measured=False)
    assert np.allclose(drf.origin, [0, 0, 0]) and np.allclose(np.abs(drf.rotation), np.eye(3)[[2, 0, 1]])


def test_position_of_a_plane():
    rng = np.random.default_rng(7)
    dat = block_datums(rng)
    top = plane("Face6", rng, [15, 10, 5], [1, 0, 0], [0, 1, 0], 30, 20, 4000, shift=0.010)
    m = position(top, [dat["A"]])
    assert abs(m.value - 0.020) < 0.003  # zone symmetric about the true position: 2 × 10 µm


def test_surface_profile_with_and_without_datums():
    rng = np.random.default_rng(10)
    dat = block_datums(rng)
    # a hole 10 µm off its true position and 5 µm oversize: deviation 5 ± 10 µm around it → zone 2 × 15 µm
    h = hole("Face9", rng, [10, 6, 2.5], [10.010, 6.0, 2.5], 2.005, 5, 6000)
    h = FacePoints(h.name, h.kind, dict(h.params, radius=2.0), h.points)
    m = measure_characteristic("surface_profile", [h], dat, None)
    assert abs(m.value - 0.030) < 0.003
    assert abs(m.methods["mean_deviation"] - 0.005) < 0.001
    top = plane("Face6", rng, [15, 10, 5], [1, 0, 0], [0, 1, 0], 30, 20, 4000, shift=-0.010)
    m = measure_characteristic("profile", [top], {}, None)  # no datum: relative to the (aligned) CAD frame
    assert abs(m.value - 0.020) < 0.003 and m.methods["max_deviation"] < 0


def test_coaxiality_and_runout():
    rng = np.random.default_rng(8)
    datum = hole("Face4", rng, [0, 0, 5], [0, 0, 5], 5, 10, 4000, axis=(0, 0, 1))
    step = hole("Face5", rng, [0, 0, 15], [0.010, 0, 15], 3, 10, 4000, axis=(0, 0, 1))
    c = measure_characteristic("coaxiality", [step], {"A": datum}, None)
    assert abs(c.value - 0.020) < 0.003
    r = measure_characteristic("runout", [step], {"A": datum}, None)
    assert abs(r.value - 0.020) < 0.004  # an eccentricity e runs out 2e
    tr = measure_characteristic("total_runout", [step], {"A": datum}, None)
    assert tr.value >= r.value - 1e-12
    plane_face = plane("Face6", rng, [0, 0, 20], [1, 0, 0], [0, 1, 0], 5, 5, 500)
    assert "two cylindrical faces" in coaxiality(plane_face, datum).reason
    assert "two cylindrical faces" in runout(plane_face, datum).reason


def test_dispatcher_names_unsupported_and_unknown_kinds():
    rng = np.random.default_rng(9)
    face = plane("Face6", rng, [0, 0, 0], [1, 0, 0], [0, 1, 0], 5, 5, 200)
    for kind in ("symmetry", "line_profile"):  # evaluated now (test_measure_symmetry/_profile_line): no "not supported"
        m = measure_characteristic(kind, [face], {}, None)
        assert "not supported" not in m.reason and (m.value is None) == bool(m.reason)
    m = measure_characteristic("wobble", [face], {}, None)
    assert m.value is None and "unknown characteristic 'wobble'" in m.reason
    assert measure_characteristic("distance", [], {}, None).reason.endswith("no feature face given")
    assert measure_characteristic("Circularity", [face], {}, None).reason.startswith("roundness needs")


def test_every_result_is_json_ready():
    import json

    rng = np.random.default_rng(11)
    dat = block_datums(rng, 1000)
    h = hole("Face9", rng, [10, 6, 2.5], [10.01, 6.0, 2.5], 2, 5, 1500)
    top = plane("Face6", rng, [15, 10, 5], [1, 0, 0], [0, 1, 0], 30, 20, 1500)
    cases = [("distance", [top, dat["A"]]), ("diameter", [h]), ("radius", [h]), ("angle", [top, dat["B"]]),
             ("flatness", [top]), ("straightness", [top]), ("straightness", [h]), ("roundness", [h]),
             ("cylindricity", [h]), ("parallelism", [top]), ("perpendicularity", [h]), ("angularity", [dat["B"]]),
             ("position", [h]), ("surface_profile", [top]), ("circular_runout", [h]), ("symmetry", [top])]
    for kind, feats in cases:
        m = measure_characteristic(kind, feats, dat, 90.0 if kind == "angle" else None, np.random.default_rng(0))
        text = json.dumps({"value": m.value, "u": m.uncertainty, "n": m.points_used, "methods": m.methods},
                          allow_nan=False)
        assert json.loads(text)["n"] == m.points_used
        assert (m.value is None) == bool(m.reason), (kind, m.reason)


def test_position_relative_to_a_datum_bore():
    """A|B with B a bore ⊥ A (the common 'plane + hole' frame): the bore's axis fixes the origin across it,
    so a hole measured 30 µm off its nominal distance from the bore gives Ø 60 µm wherever the part sits."""
    rng = np.random.default_rng(11)
    a = plane("Face1", rng, [15, 10, 0], [1, 0, 0], [0, -1, 0], 30, 20, 3000)
    bore = hole("Face5", rng, [5, 10, 2.5], [5, 10, 2.5], 3, 5, 3000)
    h = hole("Face9", rng, [20, 10, 2.5], [20.03, 10, 2.5], 2, 5, 4000)
    m = position(h, [a, bore])
    assert abs(m.value - 0.06) < 0.003, m
    # the same scan 0.1 mm off in CAD coordinates: the bore datum takes the offset out
    t = np.array([0.1, -0.07, 0.0])
    m2 = position(with_points(h, h.points + t), [with_points(a, a.points + t), with_points(bore, bore.points + t)])
    assert abs(m2.value - m.value) < 0.002
    # a datum that is neither a plane nor a cylinder is still refused with a reason
    cone = FacePoints("Face7", "cone", {"axis": np.array([0, 0, 1.0])}, a.points)
    assert position(h, [a, cone]).value is None


def test_two_bores_parallel_to_the_primary_fix_the_frame_not_their_noise():
    """|A|E|B| with bores E and B both along A's normal (ftc_10's D|E|B): the secondary fixes no direction, the
    line E→B does. A measured bore axis tilted by ~1 mrad of noise must not become the second DRF axis (it did:
    a perfect ftc_10 hole came out at position 138 mm)."""
    rng = np.random.default_rng(7)
    a = plane("Face1", rng, [15, 10, 0], [1, 0, 0], [0, -1, 0], 60, 60, 4000)
    tilt = axis_rotation([1, 0, 0], 0.1)  # 1.7 mrad: noise of a short bore, above the old 1e-3 parallel test
    e = hole("Face5", rng, [0, 0, 2.5], [0, 0, 2.5], 1.75, 5, 800, tilt=tilt)
    b = hole("Face6", rng, [36.5, 53.5, 2.5], [36.5, 53.5, 2.5], 3.0, 5, 1500)
    m_frame, n_frame = datum_frame([a, e, b], measured=True), datum_frame([a, e, b], measured=False)
    assert abs(float(m_frame.rotation[1] @ n_frame.rotation[1])) > 0.9999
    h = hole("Face9", rng, [31.9, 20.0, 2.5], [31.9, 20.0, 2.5], 1.23, 5, 600)
    got = position(h, [a, e, b])
    assert got.value < 0.02


def test_short_secondary_bore_and_tertiary_bore_do_not_move_a_far_primary_origin():
    """|D|B|C| of NIST CTC-03: primary plane D at z = 77, secondary and tertiary bores B and C only 1.9 mm deep at
    the bottom (z ≈ 1), 200 mm apart. B's axis tilted 2.5 mrad (the noise of so short a bore) must not carry its
    centre 77 mm up to D (the datum simulator of B is perpendicular to D), and the tertiary C fixes the rotation
    only, not the origin along B→C: a perfect hole on D came out at position 0.3–0.4 mm before."""
    rng = np.random.default_rng(5)
    d = plane("Face1", rng, [100, 0, 77], [1, 0, 0], [0, 1, 0], 240, 60, 6000)
    tilt = axis_rotation([1, 1, 0], np.degrees(0.0025))
    b = hole("Face5", rng, [0, 0, 0.95], [0, 0, 0.95], 5.56, 1.9, 120, tilt=tilt, axis=(0, 0, -1))
    c = hole("Face6", rng, [203.2, 0, 0.95], [203.2, 0, 0.95], 5.56, 1.9, 120, tilt=tilt.T, axis=(0, 0, -1))
    m_frame, n_frame = datum_frame([d, b, c], measured=True), datum_frame([d, b, c], measured=False)
    # the origin: on D, at B's measured centre (its tilt moves it by 2.5 mrad × ~1 mm, not × 77 mm)
    assert np.linalg.norm(m_frame.origin - n_frame.origin) < 0.01, (m_frame.origin, n_frame.origin)
    h = hole("Face9", rng, [60, 10, 77.15], [60, 10, 77.15], 19.05, 1.9, 600, axis=(0, 0, 1))
    got = position(h, [d, b, c])
    assert got.value < 0.015, got
