"""Characteristics of real NIST AP242 PMI that were "not measured" on a perfect scan (#11): the diameter of a cone
face (at its gauge plane), the depth of a hole to its drill point (plane to cone and bore), the radius of a torus
face (a fillet / round: its tube radius). Synthetic points on exact surfaces, plus one check on NIST FTC-06's own
PMI and CAD geometry (exact surface samples, no scan) that the definitions reproduce the drawing's nominals, and
that its reference distance between two datum target lines on non-parallel planes is reported as the targets'."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure.depth import hole_depth_instance, nominal_depth

NIST = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI"
SIGMA = 0.004


def _noisy(p, rng, sigma=SIGMA):
    return p + rng.normal(0, sigma, p.shape)


# ------------------------------------------------------------------------------------------ torus radius
def _torus_face(rng, big=30.0, small=1.5, arc=(0.0, math.pi / 2), n=3000, nominal_small=None):
    u = rng.uniform(0, 2 * np.pi, n)
    v = rng.uniform(*arc, n)
    p = np.column_stack([(big + small * np.cos(v)) * np.cos(u), (big + small * np.cos(v)) * np.sin(u),
                         small * np.sin(v) + 1.5])
    params = {"axis": np.array([0, 0, -1.0]), "center": np.array([0, 0, 1.5]), "major_radius": big,
              "minor_radius": small if nominal_small is None else nominal_small}
    return FacePoints("Face6", "torus", params, _noisy(p, rng))


def test_torus_radius_is_the_tube_radius_of_the_ls_torus():
    rng = np.random.default_rng(0)
    m = measure_characteristic("radius", [_torus_face(rng, nominal_small=1.45)], {}, 1.5)
    assert m.measured, m.reason
    assert abs(m.value - 1.5) < 0.002 and m.uncertainty < 0.01
    assert abs(m.methods["major_radius"] - 30.0) < 0.005 and 85 < m.methods["tube_arc_deg"] < 95
    # a round 20 µm too large is seen as such
    big = measure_characteristic("radius", [_torus_face(rng, small=1.52, nominal_small=1.5)], {}, 1.5)
    assert abs(big.value - 1.52) < 0.002


def test_torus_radius_of_a_narrow_strip_is_not_measured():
    rng = np.random.default_rng(1)
    m = measure_characteristic("radius", [_torus_face(rng, arc=(0.0, math.radians(8)))], {}, 1.5)
    assert not m.measured and "tube" in m.reason


def test_torus_diameter_stays_not_measured():
    """Ø on a torus face is ambiguous (tube or ring): never guessed."""
    m = measure_characteristic("diameter", [_torus_face(np.random.default_rng(2))], {}, 3.0)
    assert not m.measured and "torus" in m.reason


# ------------------------------------------------------------------------------------------ cone diameter
ALPHA = math.radians(9.4623)  # FTC-06's tapers (1:3 on the diameter)


def _cone_face(rng, shift=0.0, z=(57.5, 95.0), n=4000):
    """Cone with apex at (0, 0, shift), axis +z; the nominal apex at the origin."""
    zz = rng.uniform(*z, n)
    th = rng.uniform(0, 2 * np.pi, n)
    r = (zz - shift) * math.tan(ALPHA)
    p = np.column_stack([r * np.cos(th), r * np.sin(th), zz])
    return FacePoints("Face124", "cone", {"axis": np.array([0, 0, 1.0]), "apex": np.zeros(3), "half_angle": ALPHA},
                      _noisy(p, rng))


def test_cone_diameter_at_the_gauge_plane_of_the_nominal():
    rng = np.random.default_rng(3)
    m = measure_characteristic("diameter", [_cone_face(rng)], {}, 25.4)
    assert m.measured, m.reason
    assert abs(m.value - 25.4) < 0.002 and m.uncertainty < 0.01
    assert abs(m.methods["gauge_station"] - 12.7 / math.tan(ALPHA)) < 1e-9
    assert m.methods["at_small_end"] < 25.4 < m.methods["at_large_end"]
    r = measure_characteristic("radius", [_cone_face(rng)], {}, 12.7)
    assert abs(r.value - 12.7) < 0.001


def test_cone_diameter_sees_a_cone_sunk_deeper_at_the_fixed_gauge_plane():
    """A taper 0.3 mm too deep (apex moved along +z) is 2·0.3·tan α smaller at the gauge plane, as a ring gauge
    finds it."""
    m = measure_characteristic("diameter", [_cone_face(np.random.default_rng(4), shift=0.3)], {}, 25.4)
    assert abs(m.value - (25.4 - 2 * 0.3 * math.tan(ALPHA))) < 0.002


def test_cone_diameter_off_the_face_or_without_nominal_is_not_measured():
    rng = np.random.default_rng(5)
    m = measure_characteristic("diameter", [_cone_face(rng)], {}, 60.0)
    assert not m.measured and "not the feature the callout means" in m.reason
    m = measure_characteristic("diameter", [_cone_face(rng)], {}, None)
    assert not m.measured and "nominal" in m.reason


# ------------------------------------------------------------------------------------------ hole depth
def _hole(rng, depth_shift=0.0, n=3000, with_bore=True):
    """FTC-06's Ø6.35 hole ↧ 12.7 drilled from the plane y = 85.09 along −y, 118° drill point (apex at y = 70.4823
    nominal); ``depth_shift`` drills the actual hole deeper (bore and point moved along −y)."""
    a = math.radians(59.0)
    apex_y = 70.4823 - depth_shift
    y_cc = apex_y + 3.175 / math.tan(a)  # the cone meets the bore
    xz = rng.uniform(-40, 40, (n, 2))
    xz = xz[np.hypot(xz[:, 0], xz[:, 1]) > 4.0]
    plane = np.column_stack([xz[:, 0], np.full(len(xz), 85.09), xz[:, 1]])
    th, t = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.2, 0.95, n)
    rc = t * 3.175
    cone = np.column_stack([rc * np.cos(th), apex_y + rc / math.tan(a), rc * np.sin(th)])
    th2, y2 = rng.uniform(0, 2 * np.pi, n), rng.uniform(y_cc + 0.2, 84.9, n)
    bore = np.column_stack([3.175 * np.cos(th2), y2, 3.175 * np.sin(th2)])
    feats = [FacePoints("Face126", "plane", {"normal": np.array([0, 1.0, 0]), "point": np.array([0, 85.09, 0]),
                                             "offset": 85.09}, _noisy(plane, rng)),
             FacePoints("Face19", "cone", {"axis": np.array([0, 1.0, 0]), "apex": np.array([0, 70.4823, 0]),
                                           "half_angle": a}, _noisy(cone, rng))]
    if with_bore:
        feats.append(FacePoints("Face21", "cylinder", {"axis": np.array([0, -1.0, 0]),
                                                       "center": np.array([0, 78.74, 0]), "radius": 3.175,
                                                       "convex": False}, _noisy(bore, rng)))
    return feats


def test_hole_depth_is_the_full_diameter_depth_when_the_nominal_says_so():
    rng = np.random.default_rng(6)
    m = measure_characteristic("distance", _hole(rng), {}, 12.7)
    assert m.measured, m.reason
    assert m.methods["definition"] == "full_diameter"
    assert abs(m.value - 12.7) < 0.003 and m.uncertainty < 0.02
    assert abs(m.methods["nominal_depths"]["apex"] - 14.6077) < 1e-3
    deeper = measure_characteristic("distance", _hole(rng, depth_shift=0.2), {}, 12.7)
    assert abs(deeper.value - 12.9) < 0.003


def test_hole_depth_to_the_apex_when_the_nominal_is_the_point_depth():
    rng = np.random.default_rng(7)
    m = measure_characteristic("distance", _hole(rng, with_bore=False), {}, 14.6)
    assert m.methods["definition"] == "apex" and abs(m.value - 14.6077) < 0.01
    other = measure_characteristic("distance", _hole(rng), {}, 20.0)  # neither CAD depth: never guessed
    assert not other.measured and "not the features the dimension means" in other.reason


def test_hole_depth_instance_pairs_the_plane_with_the_whole_hole():
    """The sides (plane) and (cone, bore) are one instance when a CAD depth is the nominal; a depth that is
    none of the CAD's is not the features the dimension means; other sides are left to the ordinary pairing."""
    feats = {f.name: SimpleNamespace(kind=f.kind, params=f.params) for f in _hole(np.random.default_rng(8))}
    face = feats.__getitem__
    sides = [[["Face126"]], [["Face19"], ["Face21"]]]
    inst, why, _ = hole_depth_instance(sides, face, (12.695, 12.705))
    assert inst == [[["Face126"], ["Face19"], ["Face21"]]] and not why
    inst, why, _ = hole_depth_instance(sides, face, (19.9, 20.1))
    assert inst == [] and "not the features the dimension means" in why
    assert hole_depth_instance([[["Face126"]], [["Face21"]]], face, (12.6, 12.8)) is None


# ------------------------------------------------------------------------------------------ NIST FTC-06
@pytest.mark.freecad
@pytest.mark.skipif(not (NIST / "nist_ftc_06_asme1_ap242-e1.stp").is_file(), reason="NIST PMI files not present")
def test_ftc06_pmi_nominals_reproduced_from_the_cad_geometry(nist_part):
    """FTC-06's reference Ø1.000 of the tapers (D17, D18) and ↧ .50 of the drilled holes (D23, D24), evaluated on
    exact samples of the CAD's own faces: the definitions give the drawing's nominals."""
    from freecad_voxinspect.nominal.sampling import sample_surface
    from freecad_voxinspect.pipeline.inspection import _datum_target_dimension, characteristic_instances
    from freecad_voxinspect.plan.model import absolute_limits

    nominal, plan = nist_part(NIST / "nist_ftc_06_asme1_ap242-e1.stp")
    chars = {c.id: c for c in plan.characteristics}
    got = {}
    for cid in ("D17", "D18", "D23", "D24"):
        ch = chars[cid]
        instances, why, _ = characteristic_instances(ch, nominal, *absolute_limits(ch))
        assert len(instances) == 1, (cid, why)
        fps = []
        for group in instances[0]:
            s = sample_surface(nominal, count=1500 * len(group), rng=np.random.default_rng(0), faces=group)
            f = nominal.face(group[0])
            fps.append(FacePoints("+".join(group), f.kind, f.params, s.points))
        m = measure_characteristic(ch.characteristic, fps, {}, ch.nominal)
        assert m.measured, (cid, m.reason)
        got[cid] = m
        assert abs(m.value - ch.nominal) < 1e-3, (cid, m.value, ch.nominal)
    assert {got[c].methods["definition"] for c in ("D23", "D24")} == {"full_diameter"}
    assert got["D17"].methods["at_small_end"] < 25.4 < got["D17"].methods["at_large_end"]  # a mid-face gauge plane
    # the CAD's own depths of D23's hole: full diameter 12.7 (the drawing's ↧ .50), apex 14.61
    p, c, b = (nominal.face(n).params for n in ("Face126", "Face19", "Face21"))
    d = nominal_depth(p, c, b)
    assert abs(d["full_diameter"] - 12.7) < 1e-4 and abs(d["apex"] - 14.6077) < 1e-3
    # D21/D22, the reference (1.106) between the faces of each V (planes 50° apart): the distance of the datum
    # target lines J1–J2 / K1–K2 on them — the gauge's basic target locations, nothing on the part (info)
    for cid, pair in (("D21", {"J1", "J2"}), ("D22", {"K1", "K2"})):
        instances, why, _ = characteristic_instances(chars[cid], nominal, *absolute_limits(chars[cid]))
        assert instances == [] and "no single CAD distance" in why
        name, why = _datum_target_dimension(chars[cid], plan)
        assert set(name.split("-")) == pair and "nothing on the part to measure" in why
    assert _datum_target_dimension(chars["D23"], plan) == ("", "")
