"""Profile of a line (ISO 1101 §18.7–18.8): sections of planes (straight lines), cylinders, cones and tori (circles)
against the nominal face's section; a planted ridge, ovality, oversize and offset found within a few µm, located by
datums or by the CAD frame, rigid-motion invariance, explicit intersection planes, degenerate input — σ = 4 µm."""

import doctest
import math

import numpy as np
import pytest

from freecad_voxinspect.measure.decide import decide
from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure import line_profile as line_profile_module
from freecad_voxinspect.measure.line_profile import line_profile
from rigid import moved, rotation

SIGMA = 0.004


def plate(rng, warp=lambda u, v: 0.0 * u, n=8000, lu=20.0, lv=6.0, z0=0.0, name="Face6"):
    u, v = rng.uniform(-lu / 2, lu / 2, n), rng.uniform(-lv / 2, lv / 2, n)
    pts = np.column_stack([u, v, z0 + warp(u, v) + rng.normal(0, SIGMA, n)])
    return FacePoints(name, "plane", {"normal": np.array([0, 0, 1.0]), "point": np.zeros(3), "offset": 0.0}, pts)


def bore(rng, r_of=lambda th, z: 2.0 + 0 * th, n=8000, length=6.0):
    th, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, length, n)
    r = r_of(th, z) + rng.normal(0, SIGMA, n)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th), z])
    return FacePoints("Face9", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "radius": 2.0,
                                            "convex": False}, pts)


def test_doctests():
    assert doctest.testmod(line_profile_module).failed == 0


@pytest.mark.parametrize("seed", [1, 2])
def test_a_ridge_across_a_plane_is_found_in_its_sections(seed):
    rng = np.random.default_rng(seed)
    ridge = plate(rng, lambda u, v: 0.012 * np.exp(-(u - 3.0) ** 2 / (2 * 0.8 ** 2)))
    rot, t = rotation(rng.normal(size=4)), rng.uniform(-100, 100, 3)
    m = measure_characteristic("line_profile", [moved(ridge, rot, t)], {}, None)  # no datum: invariance is a check
    base = line_profile(ridge, [])
    assert abs(base.value - 0.024) < 0.004, base.methods
    assert abs(abs(base.methods["worst_section"]) - 3.0) < 1.0 and base.methods["sections"] == 21  # every 1 mm
    # moving points and nominal together changes nothing (sections turn with the face)
    assert abs(m.value - base.value) < 0.002
    flat = line_profile(plate(rng), [])
    assert flat.value < 0.008 and decide(flat.value, flat.uncertainty, None, 0.02) == "accept"
    assert decide(base.value, base.uncertainty, None, 0.012) == "reject"


def test_located_by_a_datum_the_offset_counts_floating_it_does_not():
    rng = np.random.default_rng(3)
    datum = FacePoints("Face1", "plane", {"normal": np.array([0, 0, -1.0]), "point": np.array([0, 0, -5.0])},
                       np.column_stack([rng.uniform(-10, 10, (4000, 2)), -5 + rng.normal(0, SIGMA, 4000)]))
    face = plate(rng, z0=0.008)  # 8 µm above its basic 5 mm from datum A
    m = measure_characteristic("profile_of_a_line", [face], {"A": datum}, None)
    assert abs(m.value - 0.016) < 0.004, m.methods
    assert abs(m.methods["mean_deviation"] - 0.008) < 0.001
    assert m.methods["section_range"] < 0.008  # the form itself is good


def test_ovality_of_a_bore_in_circular_sections():
    rng = np.random.default_rng(4)
    oval = bore(rng, lambda th, z: 2.0 + 0.008 * np.cos(2 * th))
    m = measure_characteristic("line_profile", [oval], {}, None)
    assert np.allclose(np.abs(m.methods["section_normal"]), [0, 0, 1])
    assert abs(m.value - 0.016) < 0.004, m.methods
    assert m.methods["sections"] >= 5
    # the profile of a surface of the same bore sees the same deviation
    s = measure_characteristic("surface_profile", [oval], {}, None)
    assert abs(s.value - m.value) < 0.004


def test_cone_sections_measure_the_in_section_deviation():
    rng = np.random.default_rng(5)
    z, th = rng.uniform(2, 6, 8000), rng.uniform(0, 2 * np.pi, 8000)
    al = math.radians(30)
    r = z * math.tan(al) + 0.006 + rng.normal(0, SIGMA, 8000)  # 6 µm radially oversize everywhere
    face = FacePoints("Face6", "cone", {"axis": np.array([0, 0, 1.0]), "apex": np.zeros(3), "half_angle": al},
                      np.column_stack([r * np.cos(th), r * np.sin(th), z]))
    m = measure_characteristic("line_profile", [face], {}, None)
    assert abs(m.value - 0.012) < 0.004, m.methods  # in a section ⟂ axis the deviation is the radial 6 µm


def test_torus_sections():
    rng = np.random.default_rng(6)
    phi, psi = rng.uniform(0, 2 * np.pi, 8000), rng.uniform(0, np.pi / 2, 8000)
    big, small = 5.0, 1.0 + 0.005  # tube 5 µm oversize
    rr = small + rng.normal(0, SIGMA, 8000)
    rho = big + rr * np.cos(psi)
    pts = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rr * np.sin(psi)])
    face = FacePoints("Face7", "torus", {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "major_radius": big,
                                         "minor_radius": 1.0}, pts)
    m = measure_characteristic("line_profile", [face], {}, None)
    assert m.value is not None, m.reason
    assert 0.008 < m.value < 0.025, m.methods  # ≥ 2 × 5 µm (the in-section deviation grows where the tube turns)


def test_explicit_intersection_plane_and_degenerate_input():
    rng = np.random.default_rng(7)
    ridge = plate(rng, lambda u, v: 0.012 * np.exp(-(u - 3.0) ** 2 / (2 * 0.8 ** 2)))
    # sections ⟂ v (lines along u): every one crosses the ridge
    m = line_profile(ridge, [], section_normal=[0, 1, 0], spacing=0.5)
    assert abs(m.value - 0.024) < 0.004 and m.methods["sections"] == 12
    m = line_profile(ridge, [], section_normal=[0, 0, 1])
    assert m.value is None and "parallel to the face" in m.reason
    other = FacePoints("Face3", "other", {}, ridge.points)
    m = measure_characteristic("line_profile", [other], {}, None)
    assert m.value is None and "not known analytically" in m.reason
    few = FacePoints("Face6", "plane", ridge.params, ridge.points[:5])
    m = measure_characteristic("line_profile", [few], {}, None)
    assert m.value is None and "only 5 points" in m.reason
    assert measure_characteristic("line_profile", [], {}, None).reason.endswith("no feature face given")
