"""Exact-surface sampling: points on the analytic faces, outward normals, area-uniform density, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.sampling import sample_surface


def surface_distance(face, points):
    """Unsigned distance of points to the face's analytic surface."""
    p = face.params
    if face.kind == "plane":
        return np.abs(points @ p["normal"] - p["offset"])
    if face.kind == "cylinder":
        w = points - p["center"]
        r = w - np.outer(w @ p["axis"], p["axis"])
        return np.abs(np.linalg.norm(r, axis=1) - p["radius"])
    if face.kind == "sphere":
        return np.abs(np.linalg.norm(points - p["center"], axis=1) - p["radius"])
    raise AssertionError(face.kind)


def analytic_normal(face, points):
    p = face.params
    if face.kind == "plane":
        return np.broadcast_to(p["normal"], points.shape)
    w = points - p["center"]
    if face.kind == "cylinder":
        w = w - np.outer(w @ p["axis"], p["axis"])
    return w / np.linalg.norm(w, axis=1)[:, None] * (1.0 if p["convex"] else -1.0)


@pytest.mark.parametrize("name", ["latching_lever", "din_rail_clip", "flange", "thin_box"])
def test_samples_lie_on_the_exact_surfaces_with_analytic_outward_normals(name, part_nominal):
    nominal = part_nominal(name)
    s = sample_surface(nominal, count=60000, rng=np.random.default_rng(1))
    assert s.points.shape == s.normals.shape == (60000, 3) and s.face.dtype == np.int32
    assert np.allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    for i, f in enumerate(nominal.faces):
        m = s.face == i
        assert m.sum() > 0, f.name
        assert surface_distance(f, s.points[m]).max() < 1e-9, f.name
        assert np.abs(s.normals[m] - analytic_normal(f, s.points[m])).max() < 1e-9, f.name
        lo, hi = f.bbox
        assert np.all(s.points[m] >= lo - 1e-6) and np.all(s.points[m] <= hi + 1e-6), f.name


def test_points_stay_inside_their_face(part_nominal, part_shape):
    nominal = part_nominal("latching_lever")
    _, truth = part_shape("latching_lever")
    s = sample_surface(nominal, spacing=0.05, rng=np.random.default_rng(2))
    top = next(i for i, f in enumerate(nominal.faces) if f.kind == "plane" and f.params["offset"] == 2.0
               and f.params["normal"][2] > 0.5)
    p = s.points[s.face == top]
    # trimmed by the tessellated boundary: at most the 0.02 mm deflection into the pin/hole discs
    for c, r in [(truth["pin_centers"][0], 1.0), (truth["pin_centers"][1], 1.0), (truth["hole_center"], 1.5)]:
        d = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
        assert d.min() > r - 0.02
        assert d.min() < r + 0.02  # and the face does reach the circle
    for i, f in enumerate(nominal.faces):
        if f.kind == "cylinder" and f.params["convex"]:
            z = s.points[s.face == i][:, 2]
            assert z.min() >= truth["thickness"] - 1e-9 and z.max() <= truth["thickness"] + truth["pin_height"] + 1e-9


def test_density_is_uniform_per_true_area(part_nominal):
    nominal = part_nominal("latching_lever")
    s = sample_surface(nominal, spacing=0.05, rng=np.random.default_rng(4))
    for i, f in enumerate(nominal.faces):
        assert (s.face == i).sum() == pytest.approx(f.area / 0.05 ** 2, abs=1.0)
    pin = next(i for i, f in enumerate(nominal.faces) if f.kind == "cylinder" and f.params["convex"])
    f = nominal.faces[pin]
    p = sample_surface(nominal, count=200000, rng=np.random.default_rng(4), faces=[pin]).points - f.params["center"]
    theta = np.arctan2(p[:, 1], p[:, 0])
    hist, _ = np.histogram(theta, bins=24, range=(-math.pi, math.pi))
    expected = len(p) / 24  # chord-free: no bunching at the facet edges
    assert np.all(np.abs(hist - expected) < 5 * math.sqrt(expected))
    hz, _ = np.histogram(p[:, 2], bins=10, range=(-1.5, 1.5))
    assert np.all(np.abs(hz - len(p) / 10) < 5 * math.sqrt(len(p) / 10))
    block = part_nominal("gauge_block")
    g = sample_surface(block, count=200000, rng=np.random.default_rng(5))
    top = next(i for i, fc in enumerate(block.faces) if fc.params["normal"][2] > 0.5)
    q = g.points[g.face == top]
    assert q[:, 0].mean() == pytest.approx(5.0, abs=0.05) and q[:, 1].mean() == pytest.approx(12.5, abs=0.1)
    assert q[:, 0].var() == pytest.approx(10 ** 2 / 12, rel=0.03)
    assert q[:, 1].var() == pytest.approx(25 ** 2 / 12, rel=0.03)


def test_counts_scale_with_spacing_and_split_by_area(part_nominal):
    nominal = part_nominal("flange")
    total_area = sum(f.area for f in nominal.faces)
    for spacing in (0.5, 1.0, 2.0):
        n = len(sample_surface(nominal, spacing=spacing, rng=np.random.default_rng(0)))
        assert n == round(total_area / spacing ** 2)
    s = sample_surface(nominal, count=12345, rng=np.random.default_rng(0))
    counts = np.bincount(s.face, minlength=len(nominal.faces))
    assert counts.sum() == 12345
    share = np.array([f.area for f in nominal.faces]) / total_area * 12345
    assert np.all(np.abs(counts - share) <= 1.0)


def test_face_subset_and_determinism(part_nominal):
    nominal = part_nominal("latching_lever")
    a = sample_surface(nominal, spacing=0.2, rng=np.random.default_rng(7), faces=[6, "Face10"])
    assert set(np.unique(a.face)) == {6, 9}
    b = sample_surface(nominal, spacing=0.2, rng=np.random.default_rng(7), faces=[6, "Face10"])
    assert np.array_equal(a.points, b.points) and np.array_equal(a.face, b.face)
    c = sample_surface(nominal, spacing=0.2, rng=np.random.default_rng(8), faces=[6, "Face10"])
    assert len(c) == len(a) and not np.allclose(c.points, a.points)
    assert np.array_equal(sample_surface(nominal, count=50, rng=3).points,
                          sample_surface(nominal, count=50, rng=3).points)
    assert len(sample_surface(nominal, count=0)) == 0


@pytest.mark.freecad
def test_curved_kinds_are_projected_exactly():
    from freecad_voxinspect.workbench.app import import_freecad
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    FreeCAD = import_freecad()
    import Part

    sphere = nominal_from_shape(Part.makeSphere(3.0, FreeCAD.Vector(1, 2, 3)), "sphere")
    s = sample_surface(sphere, count=5000, rng=np.random.default_rng(0))
    assert surface_distance(sphere.faces[0], s.points).max() < 1e-9
    assert np.abs(s.normals - analytic_normal(sphere.faces[0], s.points)).max() < 1e-9
    cone = nominal_from_shape(Part.makeCone(5.0, 2.0, 6.0), "cone")
    i = next(k for k, f in enumerate(cone.faces) if f.kind == "cone")
    c = sample_surface(cone, count=5000, rng=np.random.default_rng(0), faces=[i])
    p = cone.faces[i].params
    w = c.points - p["apex"]
    h = w @ p["axis"]
    rho = np.linalg.norm(w - np.outer(h, p["axis"]), axis=1)
    assert np.abs(rho - h * math.tan(p["half_angle"])).max() < 1e-9
    assert np.all(c.normals[:, 2] > 0)  # the cone narrows upwards: its outward normals point up and out
    assert np.all(np.einsum("ij,ij->i", c.normals[:, :2], c.points[:, :2]) > 0)


@pytest.mark.parametrize("name", ["latching_lever", "flange", "draft_box"])
def test_surfaces_give_the_exact_signed_distance(name, part_nominal):
    """``SurfaceSamples.surfaces``: the signed distance of any point to a face's exact surface (what the alignment
    measures the scan against), checked against this file's own distances: 0 on the samples, +δ / −δ off them
    along the outward normal, and |distance| of random points near the part; ``spacing`` is √(area/N)."""
    nominal = part_nominal(name)
    s = sample_surface(nominal, spacing=0.3, rng=np.random.default_rng(2))
    assert s.spacing == pytest.approx(math.sqrt(sum(f.area for f in nominal.faces) / len(s)))
    res, nrm = s.surfaces.signed_distance(s.points, s.face)
    assert np.abs(res).max() < 1e-9 and np.einsum("ij,ij->i", nrm, s.normals).min() > 1 - 1e-12
    for delta in (0.05, -0.05):
        res, _ = s.surfaces.signed_distance(s.points + delta * s.normals, s.face)
        assert np.abs(res - delta).max() < 1e-9
    rng = np.random.default_rng(3)
    x = s.points[:2000] + rng.normal(0, 0.5, (2000, 3))
    res, _ = s.surfaces.signed_distance(x, s.face[:2000])
    for i in np.unique(s.face[:2000]):
        face, mine = nominal.faces[i], s.face[:2000] == i
        if face.kind in ("plane", "cylinder", "sphere"):
            assert np.abs(np.abs(res[mine]) - surface_distance(face, x[mine])).max() < 1e-9
    coarse = s.every(4)
    assert len(coarse) == len(s.points[::4])
    assert coarse.spacing == pytest.approx(2 * s.spacing) and coarse.surfaces is s.surfaces


def test_bad_arguments_raise_input_error(part_nominal):
    nominal = part_nominal("gauge_block")
    with pytest.raises(InputError, match="spacing"):
        sample_surface(nominal, spacing=0.0)
    with pytest.raises(InputError, match="spacing"):
        sample_surface(nominal, spacing=float("nan"))
    with pytest.raises(InputError, match="either spacing or count"):
        sample_surface(nominal, spacing=0.1, count=10)
    with pytest.raises(InputError, match="count"):
        sample_surface(nominal, count=-1)
    with pytest.raises(InputError, match="Face7"):
        sample_surface(nominal, faces=["Face7"])
    with pytest.raises(InputError, match="out of range"):
        sample_surface(nominal, faces=[6])
