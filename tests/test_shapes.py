"""Nominal model from FreeCAD shapes: face kinds, analytic parameters, outward normals, adjacency, loading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import import_freecad
from freecad_voxinspect.workbench.app.parts import PARTS, build_part, save_step
from freecad_voxinspect.workbench.app.shapes import load_nominal, load_shape, nominal_from_shape
from freecad_voxinspect.nominal.sampling import sample_surface

from conftest import NIST

FreeCAD = import_freecad()
import Part  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

ALL_PARTS = sorted(PARTS)


def _by_normal(nominal, normal, offset=None):
    """The plane faces whose outward normal is ``normal`` (and offset, if given)."""
    out = []
    for f in nominal.faces:
        if f.kind == "plane" and np.allclose(f.params["normal"], normal, atol=1e-9):
            if offset is None or abs(f.params["offset"] - offset) < 1e-9:
                out.append(f)
    return out


def _mesh_volume(nominal):
    v, t, _, _ = nominal.mesh()
    return float(np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6.0)


@pytest.mark.parametrize("name", ALL_PARTS)
def test_parts_are_clean_closed_solids_of_planes_and_cylinders(name, part_shape, part_nominal):
    shape, truth = part_shape(name)
    nominal = part_nominal(name)
    assert shape.ShapeType == "Solid" and shape.isValid() and shape.Shells[0].isClosed()
    assert {f.kind for f in nominal.faces} <= {"plane", "cylinder", "cone"}  # cone: the draft box's cored boss
    assert nominal.face_names == [f"Face{i + 1}" for i in range(len(shape.Faces))]
    assert [f.index for f in nominal.faces] == list(range(1, len(shape.Faces) + 1))
    kinds = {"Plane": "plane", "Cylinder": "cylinder", "Cone": "cone"}
    assert [f.kind for f in nominal.faces] == [kinds[type(f.Surface).__name__] for f in shape.Faces]
    assert sum(f.area for f in nominal.faces) == pytest.approx(shape.Area, rel=1e-9)
    assert nominal.volume == pytest.approx(shape.Volume, rel=1e-9)
    assert np.allclose(nominal.center_of_mass, [shape.CenterOfMass.x, shape.CenterOfMass.y, shape.CenterOfMass.z])
    # no two plane faces on the same plane touch each other: removeSplitter merged every coplanar split
    for f in nominal.faces:
        for g in (nominal.face(n) for n in f.neighbours):
            if f.kind == g.kind == "plane":
                same = np.allclose(f.params["normal"], g.params["normal"]) and \
                    abs(f.params["offset"] - g.params["offset"]) < 1e-9
                assert not same, (f.name, g.name)
    # the tessellation encloses the solid with outward triangles: its signed volume is the solid's
    assert _mesh_volume(nominal) == pytest.approx(shape.Volume, rel=2e-3)


@pytest.mark.parametrize("name", ALL_PARTS)
def test_normals_point_from_material_to_air(name, part_shape, part_nominal):
    shape, _ = part_shape(name)
    nominal = part_nominal(name)
    s = sample_surface(nominal, count=20 * len(nominal.faces), rng=np.random.default_rng(3))
    eps = 2e-3
    for p, n, fi in zip(s.points, s.normals, s.face):
        outside = shape.isInside(FreeCAD.Vector(*(p + eps * n)), 1e-9, True)
        inside = shape.isInside(FreeCAD.Vector(*(p - eps * n)), 1e-9, True)
        assert inside and not outside, nominal.faces[fi].name
    for f in nominal.faces:  # triangle normals agree with the analytic outward normal at their centroid
        c = f.vertices[f.triangles].mean(axis=1)
        if f.kind == "plane":
            assert np.allclose(f.triangle_normals, f.params["normal"], atol=1e-9)
        elif f.kind == "cylinder":  # (the cone is covered by the material/air samples above)
            w = c - f.params["center"]
            radial = w - np.outer(w @ f.params["axis"], f.params["axis"])
            sign = 1.0 if f.params["convex"] else -1.0
            assert np.all(np.einsum("ij,ij->i", f.triangle_normals, radial) * sign > 0), f.name


def test_gauge_block_faces(part_nominal):
    nominal = part_nominal("gauge_block")
    assert len(nominal.faces) == 6
    top = _by_normal(nominal, [0, 0, 1])
    assert len(top) == 1 and top[0].params["offset"] == pytest.approx(2.0) and top[0].area == pytest.approx(250.0)
    assert _by_normal(nominal, [0, 0, -1], 0.0)[0].area == pytest.approx(250.0)
    assert _by_normal(nominal, [1, 0, 0], 10.0)[0].area == pytest.approx(50.0)
    assert _by_normal(nominal, [0, -1, 0], 0.0)[0].area == pytest.approx(20.0)
    assert np.allclose(nominal.bbox, [[0, 0, 0], [10, 25, 2]], atol=1e-6)
    assert np.allclose(top[0].bbox, [[0, 0, 2], [10, 25, 2]], atol=1e-6)
    assert nominal.volume == pytest.approx(500.0)
    assert len(top[0].neighbours) == 4 and all(nominal.face(n).kind == "plane" for n in top[0].neighbours)


def test_latching_lever_pins_are_convex_and_the_hole_is_not(part_shape, part_nominal):
    _, truth = part_shape("latching_lever")
    nominal = part_nominal("latching_lever")
    cyl = [f for f in nominal.faces if f.kind == "cylinder"]
    pins = [f for f in cyl if f.params["convex"]]
    holes = [f for f in cyl if not f.params["convex"]]
    assert len(pins) == truth["n_pins"] == 2 and len(holes) == 1
    for f in pins:
        assert f.params["radius"] == pytest.approx(truth["pin_diameter"] / 2)
        assert abs(f.params["axis"][2]) == pytest.approx(1.0)
        assert f.area == pytest.approx(math.pi * truth["pin_diameter"] * truth["pin_height"])
        assert f.params["center"][2] == pytest.approx(truth["thickness"] + truth["pin_height"] / 2)
        assert f.bbox[:, 2] == pytest.approx([truth["thickness"], truth["thickness"] + truth["pin_height"]])
        tops = [nominal.face(n) for n in f.neighbours if nominal.face(n).params.get("offset") == pytest.approx(5.0)]
        assert len(tops) == 1 and tops[0].area == pytest.approx(math.pi)
    assert np.allclose(sorted(list(f.params["center"][:2]) for f in pins), truth["pin_centers"])
    hole = holes[0]
    assert hole.params["radius"] == pytest.approx(truth["hole_diameter"] / 2)
    assert list(hole.params["center"][:2]) == pytest.approx(truth["hole_center"])
    top = _by_normal(nominal, [0, 0, 1], truth["thickness"])[0]
    expected = truth["length"] * truth["width"] - 2 * math.pi * 1.0 ** 2 - math.pi * 1.5 ** 2
    assert top.area == pytest.approx(expected)
    names = {f.name for f in cyl}
    assert names <= set(top.neighbours)
    for f in nominal.faces:  # adjacency is symmetric
        assert all(f.name in nominal.face(n).neighbours for n in f.neighbours)


def test_din_rail_clip_slanted_faces(part_shape, part_nominal):
    _, truth = part_shape("din_rail_clip")
    nominal = part_nominal("din_rail_clip")
    s45 = _by_normal(nominal, truth["slant45_normal"])
    s30 = _by_normal(nominal, truth["slant30_normal"])
    assert len(s45) == 1 and len(s30) == 1
    assert math.degrees(math.acos(s45[0].params["normal"][2])) == pytest.approx(45.0)
    assert math.degrees(math.acos(s30[0].params["normal"][2])) == pytest.approx(30.0)
    assert s45[0].area == pytest.approx(3 * math.sqrt(2) * truth["depth"])
    assert s30[0].area == pytest.approx(6.0 * truth["depth"])  # 3 mm rise on a 30° slope: 6 mm long
    assert len(_by_normal(nominal, [0, 0, 1])) == 4  # four upward steps
    hole = [f for f in nominal.faces if f.kind == "cylinder"]
    assert len(hole) == 1 and not hole[0].params["convex"]
    assert hole[0].params["radius"] == pytest.approx(truth["hole_diameter"] / 2)


def test_flange_cylinders(part_shape, part_nominal):
    _, truth = part_shape("flange")
    nominal = part_nominal("flange")
    cyl = [f for f in nominal.faces if f.kind == "cylinder"]
    by_r = {}
    for f in cyl:
        by_r.setdefault(round(f.params["radius"], 9), []).append(f.params["convex"])
    assert by_r == {truth["outer_diameter"] / 2: [True], truth["hub_diameter"] / 2: [True],
                    truth["bore_diameter"] / 2: [False], truth["bolt_hole_diameter"] / 2: [False] * 6}
    for f in cyl:
        if f.params["radius"] == pytest.approx(5.0):
            assert math.hypot(*f.params["center"][:2]) == pytest.approx(truth["bolt_circle_diameter"] / 2)
    assert nominal.bbox[1] - nominal.bbox[0] == pytest.approx([120.0, 120.0, 25.0], abs=1e-6)


def test_thin_box_walls_are_two_outward_faces(part_shape, part_nominal):
    _, truth = part_shape("thin_box")
    nominal = part_nominal("thin_box")
    w = truth["wall"]
    assert len(_by_normal(nominal, [0, -1, 0], 0.0)) == 1  # outer wall faces -y
    inner = _by_normal(nominal, [0, 1, 0], w)  # the inner side of the same wall faces +y, 0.8 mm away
    assert len(inner) == 1
    assert inner[0].area == pytest.approx((truth["length"] - 2 * w) * (truth["height"] - w))
    assert _by_normal(nominal, [0, 0, 1], w)[0].area == pytest.approx((20 - 2 * w) * (15 - 2 * w))
    rim = _by_normal(nominal, [0, 0, 1], truth["height"])[0]
    assert rim.area == pytest.approx(20 * 15 - (20 - 2 * w) * (15 - 2 * w))
    assert len(nominal.faces) == 11


def test_other_surfaces_sphere_cone_torus_and_spline():
    V = FreeCAD.Vector
    sphere = nominal_from_shape(Part.makeSphere(3.0, V(1, 2, 3)), "sphere")
    f = sphere.faces[0]
    assert f.kind == "sphere" and f.params["convex"] and f.params["radius"] == pytest.approx(3.0)
    assert np.allclose(f.params["center"], [1, 2, 3])
    cone = nominal_from_shape(Part.makeCone(5.0, 2.0, 6.0), "cone")
    c = [f for f in cone.faces if f.kind == "cone"][0]
    assert np.allclose(c.params["apex"], [0, 0, 10]) and np.allclose(c.params["axis"], [0, 0, -1])
    assert c.params["half_angle"] == pytest.approx(math.atan(3.0 / 6.0))
    torus = nominal_from_shape(Part.makeTorus(10.0, 2.0), "torus", deflection=0.1).faces[0]
    assert torus.kind == "torus" and torus.params["major_radius"] == 10.0 and torus.params["minor_radius"] == 2.0
    curve = Part.BSplineCurve()
    curve.interpolate([V(0, 0, 0), V(4, 1, 0), V(8, 0, 0), V(4, 5, 0), V(0, 0, 0)], PeriodicFlag=False)
    solid = Part.Face(Part.Wire([Part.Edge(curve)])).extrude(V(0, 0, 2))
    spline = nominal_from_shape(solid, "spline")
    assert "other" in {f.kind for f in spline.faces}
    s = sample_surface(spline, count=120, rng=np.random.default_rng(0))
    inside = 0
    for p, n in zip(s.points, s.normals):  # "other" points stay on the facets: within the 0.02 mm deflection
        assert not solid.isInside(V(*(p + 0.03 * n)), 1e-9, True)
        inside += solid.isInside(V(*(p - 0.03 * n)), 1e-9, True)
    assert inside >= 0.95 * len(s)  # (not all: some points are within 0.03 mm of an edge)


def test_reversed_solid_still_has_outward_normals():
    nominal = nominal_from_shape(Part.makeBox(10, 25, 2).reversed(), "rev")
    assert nominal.volume == pytest.approx(500.0)
    assert len(_by_normal(nominal, [0, 0, 1], 2.0)) == 1 and len(_by_normal(nominal, [0, 0, -1], 0.0)) == 1
    assert _mesh_volume(nominal) == pytest.approx(500.0)


def test_step_and_brep_round_trip_keep_face_order(tmp_path, part_shape, part_nominal):
    shape, _ = part_shape("latching_lever")
    ref = part_nominal("latching_lever")
    step = save_step(shape, tmp_path / "lever.step")
    shape.exportBrep(str(tmp_path / "lever.brep"))
    for path in (step, tmp_path / "lever.brep"):
        nom = load_nominal(path)
        assert nom.name == "lever"
        assert [f.kind for f in nom.faces] == [f.kind for f in ref.faces]
        assert [f.area for f in nom.faces] == pytest.approx([f.area for f in ref.faces])
        assert [f.params.get("convex") for f in nom.faces] == [f.params.get("convex") for f in ref.faces]
    assert load_nominal("builtin:gauge_block").name == "gauge_block"


def test_fcstd_takes_the_largest_visible_solid(tmp_path):
    doc = FreeCAD.newDocument("voxinspect_shapes_test")
    try:
        small = doc.addObject("Part::Feature", "Small")
        small.Shape = Part.makeBox(1, 2, 3)
        big = doc.addObject("Part::Feature", "Big")
        big.Shape = Part.makeBox(5, 5, 5)
        big.Visibility = False
        other = doc.addObject("Part::Feature", "Medium")
        other.Shape = Part.makeBox(2, 2, 2)
        doc.addObject("App::DocumentObjectGroup", "Group")
        path = tmp_path / "two.FCStd"
        doc.saveAs(str(path))
    finally:
        FreeCAD.closeDocument(doc.Name)
    assert load_shape(path).Volume == pytest.approx(8.0)
    assert load_shape(path, object_name="Big").Volume == pytest.approx(125.0)
    assert "voxinspect_shapes_test" not in FreeCAD.listDocuments() and not any(
        str(path) == d.FileName for d in FreeCAD.listDocuments().values())
    with pytest.raises(InputError, match="Nope"):
        load_shape(path, object_name="Nope")
    empty = FreeCAD.newDocument("voxinspect_empty")
    try:
        empty.addObject("App::DocumentObjectGroup", "Group")
        epath = tmp_path / "empty.FCStd"
        empty.saveAs(str(epath))
    finally:
        FreeCAD.closeDocument(empty.Name)
    with pytest.raises(InputError, match="empty.FCStd.*no solid"):
        load_shape(epath)


def test_bad_cad_files_raise_input_error_naming_the_file(tmp_path, part_shape):
    with pytest.raises(InputError, match="missing.step.*not found"):
        load_shape(tmp_path / "missing.step")
    text = tmp_path / "notes.step"
    text.write_text("this is not a STEP file\n")
    with pytest.raises(InputError, match="notes.step.*not a STEP"):
        load_shape(text)
    step = save_step(part_shape("gauge_block")[0], tmp_path / "block.step")
    data = step.read_bytes()
    for cut in (0.5, 0.97):
        bad = tmp_path / f"trunc{int(cut * 100)}.step"
        bad.write_bytes(data[: int(len(data) * cut)])
        with pytest.raises(InputError, match=f"{bad.name}.*truncated"):
            load_shape(bad)
    junk = tmp_path / "junk.step"
    junk.write_bytes(b"ISO-10303-21;\nHEADER;\nthis is garbage\nEND-ISO-10303-21;\n")
    with pytest.raises(InputError, match="junk.step"):
        load_shape(junk)
    with pytest.raises(InputError, match="part.stl.*unsupported"):
        (tmp_path / "part.stl").write_text("solid x\nendsolid x\n")
        load_shape(tmp_path / "part.stl")
    fake = tmp_path / "fake.FCStd"
    fake.write_text("not a zip\n")
    with pytest.raises(InputError, match="fake.FCStd.*cannot open"):
        load_shape(fake)
    assert not any("fake" in d.FileName for d in FreeCAD.listDocuments().values())
    with pytest.raises(InputError, match="no faces"):
        nominal_from_shape(Part.Shape(), "null")
    with pytest.raises(InputError, match="unknown builtin part 'nope'"):
        build_part("nope")


def test_real_nist_step_part():
    path = NIST / "nist_ctc_01_asme1_ap242-e1.stp"
    shape = load_shape(path)
    nominal = nominal_from_shape(shape, name=path.stem)
    assert len(nominal.faces) == len(shape.Faces) == 117
    assert [f.area for f in nominal.faces] == pytest.approx([f.Area for f in shape.Faces])
    assert {f.kind for f in nominal.faces} == {"plane", "cylinder", "cone"}
    assert _mesh_volume(nominal) == pytest.approx(shape.Volume, rel=2e-3)
    s = sample_surface(nominal, count=2 * len(nominal.faces), rng=np.random.default_rng(0))
    for p, n in list(zip(s.points, s.normals))[::3]:
        assert not shape.isInside(FreeCAD.Vector(*(p + 0.01 * n)), 1e-9, True)
        assert shape.isInside(FreeCAD.Vector(*(p - 0.01 * n)), 1e-9, True)
    cones = [f for f in nominal.faces if f.kind == "cone"]
    c = sample_surface(nominal, count=2000, rng=np.random.default_rng(1),
                       faces=[nominal.faces.index(f) for f in cones])
    for i in np.unique(c.face):
        p = nominal.faces[i].params
        w = c.points[c.face == i] - p["apex"]
        h = w @ p["axis"]
        rho = np.linalg.norm(w - np.outer(h, p["axis"]), axis=1)
        assert np.abs(rho - h * math.tan(p["half_angle"])).max() < 1e-9
