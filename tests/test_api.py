"""The scripting API headless: api.inspect on a real virtual scan (gauge block, thickness toleranced to reject),
plan resolution and its errors, export_drawing's GUI requirement, and the scan importer (decimation, full cloud
kept in the FCStd, units check)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

from freecad_voxinspect.cloud.io import write_cloud  # noqa: E402
from freecad_voxinspect.common.errors import InputError, VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import api, document, importer  # noqa: E402
from freecad_voxinspect.workbench.app.parts import build_part, save_step  # noqa: E402
from freecad_voxinspect.workbench.app.shapes import nominal_from_shape  # noqa: E402
from freecad_voxinspect.cloud.virtualscan import virtual_scan  # noqa: E402

from conftest import NIST  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


@pytest.fixture(scope="module")
def gauge_files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gauge")
    shape = build_part("gauge_block")[0]
    step = save_step(shape, tmp / "gauge.step")
    scan = virtual_scan(nominal_from_shape(shape, "gauge"), spacing=0.2, sigma=0.004, seed=3)
    write_cloud(tmp / "gauge_cavity_3.ply", scan.points)
    top = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z - 2.0) < 1e-9)
    bottom = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z) < 1e-9)
    plan = {"source": "json", "units": "mm", "datums": [], "characteristics": [
        # a true 2.000 thickness against 2 +0.01/+0.03: must be rejected
        {"id": "T", "characteristic": "distance", "features": [top, bottom], "nominal": 2.0, "lower": 0.01,
         "upper": 0.03},
        {"id": "F", "characteristic": "flatness", "features": [top], "nominal": 0.0, "lower": None, "upper": 0.02}]}
    (tmp / "plan.json").write_text(json.dumps(plan))
    bad = dict(plan, characteristics=[dict(plan["characteristics"][0], features=["Face99"])])
    (tmp / "bad_plan.json").write_text(json.dumps(bad))
    return {"step": step, "scan": tmp / "gauge_cavity_3.ply", "plan": tmp / "plan.json",
            "bad_plan": tmp / "bad_plan.json", "n": len(scan.points), "top": top}


def test_inspect_writes_results_in_one_transaction(doc, gauge_files):
    part = api.load_part(doc, gauge_files["step"])
    assert api.source_file(part) == str(gauge_files["step"].resolve())
    n_before = len(doc.Objects)
    stages = []
    objs = api.inspect(doc, part, str(gauge_files["scan"]), str(gauge_files["plan"]),
                       progress=lambda f, s: stages.append(f))
    assert [o.CharacteristicId for o in objs] == ["T", "F"]
    t, f = objs
    assert t.Verdict == "reject" and t.Value == pytest.approx(2.0, abs=0.002) and t.Uncertainty > 0
    assert (t.LowerLimit, t.UpperLimit) == (pytest.approx(2.01), pytest.approx(2.03))
    assert f.Verdict == "accept" and f.Value < 0.02 and f.PointsUsed > 100
    assert json.loads(t.Methods) and t.Annotation.LabelText[0].startswith("T 2.00")
    (group,) = document.result_groups(doc, part)
    assert group.ResultName == "gauge_cavity_3" and group.Points == gauge_files["n"]
    assert group.FaceVerdicts[gauge_files["top"]] == "reject"  # worst of T (reject) and F (accept)
    assert group.AlignmentRms < 0.01
    (cloud,) = [o for o in doc.Objects if o.TypeId == "Points::Feature" and "Deviation" in o.Label]
    assert cloud.Points.CountPoints == gauge_files["n"] and len(cloud.Color) == gauge_files["n"]
    assert abs(cloud.DeviationMean) < 0.002 and 0.002 < cloud.DeviationRms < 0.05  # σ 4 µm + 0.15 % outliers
    assert 0.005 <= cloud.DeviationLimit <= 0.05
    assert stages and stages[-1] == 1.0 and all(a <= b + 1e-9 for a, b in zip(stages, stages[1:]))
    doc.undo()
    assert len(doc.Objects) == n_before and not document.result_groups(doc)



def test_plan_files_the_cli_reads_are_read_by_the_api_too(doc, gauge_files, tmp_path):
    """The workbench reads plans through the CLI's loader (plan.load.load_plan): a protocol saved as .txt (CSV)
    or .xlsm (Excel with macros) is a plan here too, not 'unsupported'."""
    import shutil

    from freecad_voxinspect.plan.model import Plan
    from freecad_voxinspect.plan.protocol import write_csv, write_xlsx

    part = api.load_part(doc, gauge_files["step"])
    want = [(c.id, c.characteristic, c.features) for c in Plan.read(gauge_files["plan"]).characteristics]
    plan = Plan.read(gauge_files["plan"])
    write_csv(plan, tmp_path / "p.csv")
    write_xlsx(plan, tmp_path / "p.xlsx")
    for src, dst in (("p.csv", "protocol.txt"), ("p.xlsx", "protocol.xlsm"), ("p.csv", "protocol.csv")):
        shutil.copy(tmp_path / src, tmp_path / dst)
        got = api.plan_from_file(tmp_path / dst, part)
        assert [(c.id, c.characteristic, c.features) for c in got.characteristics] == want, dst
    (tmp_path / "bad.txt").write_text((tmp_path / "p.csv").read_text().replace(gauge_files["top"], "Face99"))
    with pytest.raises(InputError, match="Face99"):
        api.plan_from_file(tmp_path / "bad.txt", part)



def test_segment_scan_and_write_segmentation_headless(doc, gauge_files):
    """What the Segment panel does, without the GUI: api.segment_scan, then segmentation_doc's one-transaction
    write with the settings kept on the group."""
    from freecad_voxinspect.workbench.app import segmentation_doc

    scan = importer.import_scan(doc, gauge_files["scan"], max_display=1000)
    settings = {"voxels": "auto", "l2": 0.01, "bins": 20}
    points, seg = api.segment_scan(scan, settings)
    assert len(points) == gauge_files["n"] and seg.clusters
    assert {c.type for c in seg.clusters} <= {"plane", "cylinder"} and any(c.type == "plane" for c in seg.clusters)
    group = segmentation_doc.write_segmentation(doc, scan, points, seg, settings=settings)
    clusters = list(group.Group)
    assert len(clusters) == len(seg.clusters) and all(o.TypeId == "Points::Feature" for o in clusters)
    assert [o.ClusterId for o in clusters] == [c.id for c in seg.clusters]
    assert group.SegmentedScan == scan and (group.SegmentVoxels, group.SegmentBins) == ("auto", 20)
    name = group.Name
    doc.undo()  # one Undo removes the segmentation, the scan stays
    assert doc.getObject(name) is None and doc.getObject(scan.Name) is not None

def test_inspect_from_an_imported_scan_object(doc, gauge_files):
    part = api.load_part(doc, gauge_files["step"])
    scan = importer.import_scan(doc, gauge_files["scan"], max_display=1000)
    objs = api.inspect(doc, part, scan, gauge_files["plan"], name="cavity 3")
    assert objs[0].Verdict == "reject" and document.result_groups(doc)[0].ResultName == "cavity 3"


def test_plan_resolution_and_errors(doc, gauge_files):
    part = api.load_part(doc, gauge_files["step"])
    plan = api.resolve_plan(doc, part, str(gauge_files["plan"]))
    assert [c.id for c in plan.characteristics] == ["T", "F"]
    assert api.resolve_plan(doc, part, plan) is plan
    with pytest.raises(InputError, match="Face99"):
        api.resolve_plan(doc, part, gauge_files["bad_plan"])
    with pytest.raises(InputError, match="not found"):
        api.resolve_plan(doc, part, gauge_files["plan"].with_name("missing.json"))
    with pytest.raises(InputError, match="unsupported plan file"):
        api.resolve_plan(doc, part, gauge_files["scan"])
    box = doc.addObject("Part::Feature", "Box")
    box.Shape = Part.makeBox(1, 2, 3)
    with pytest.raises(VoxInspectError, match="no inspection plan"):
        api.inspect(doc, box, gauge_files["scan"])
    with pytest.raises(VoxInspectError, match="part object of that document"):
        api.inspect(doc, None, gauge_files["scan"], gauge_files["plan"])
    assert not document.result_groups(doc)


def test_export_drawing_needs_the_gui(doc, tmp_path):
    with pytest.raises(VoxInspectError, match="needs the FreeCAD GUI"):
        api.export_drawing(doc, tmp_path / "d.pdf")
    assert not (tmp_path / "d.pdf").exists()


def test_importer_decimates_and_keeps_the_full_cloud(doc, tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 50, size=(5000, 3))
    write_cloud(tmp_path / "cloud.xyz", pts)
    obj = importer.import_scan(doc, tmp_path / "cloud.xyz", max_display=1200)
    assert obj.TypeId == "Points::Feature" and importer.is_scan(obj)
    assert obj.PointCount == 5000 and obj.DisplayedPoints == 1200 == obj.Points.CountPoints
    name = obj.Name
    path = tmp_path / "scan.FCStd"
    doc.saveAs(str(path))
    FreeCAD.closeDocument(doc.Name)
    loaded = FreeCAD.openDocument(str(path))
    try:
        back = importer.scan_points(loaded.getObject(name))
        assert back.shape == (5000, 3) and np.allclose(back, pts, atol=1e-6)
    finally:
        FreeCAD.closeDocument(loaded.Name)
    assert importer.display_subset(10, 100).tolist() == list(range(10))
    sub = importer.display_subset(1000, 10, seed=1)
    assert len(sub) == 10 and (np.diff(sub) > 0).all() and (sub == importer.display_subset(1000, 10, seed=1)).all()


def test_units_check():
    rng = np.random.default_rng(1)
    part_mm = rng.uniform(0, 40, size=(2000, 3))
    diag = float(np.linalg.norm(np.ptp(part_mm, axis=0)))
    assert importer.check_units(part_mm, diag).units == "mm"
    m = importer.check_units(part_mm / 1000.0, diag)
    assert (m.units, m.factor) == ("m", 1000.0) and "not mm" in m.message
    assert importer.check_units(part_mm / 25.4, diag).units == "in"
    assert importer.check_units(part_mm / 1000.0).units == "m"  # no part: a sub-millimetre cloud is metres
    assert importer.check_units(part_mm).units == "mm"
    empty = FreeCAD.newDocument("VxEmpty")
    try:
        with pytest.raises(InputError, match="no points"):
            importer.import_scan(empty, "none.xyz", points=np.zeros((0, 3)))
        assert not empty.Objects
    finally:
        FreeCAD.closeDocument(empty.Name)


def test_default_plan_is_the_documents_plan_group(doc, gauge_files):
    from freecad_voxinspect.workbench.app import plan_objects
    from freecad_voxinspect.plan.model import Plan

    part = api.load_part(doc, gauge_files["step"])
    plan_objects.write_plan(doc, part, Plan.read(gauge_files["plan"]))
    assert [c.id for c in api.resolve_plan(doc, part).characteristics] == ["T", "F"]
    other = doc.addObject("Part::Feature", "Other")
    other.Shape = Part.makeBox(1, 1, 1)
    with pytest.raises(VoxInspectError, match="no inspection plan"):
        api.resolve_plan(doc, other)  # the plan group belongs to the gauge block
    objs = api.inspect(doc, part, gauge_files["scan"])
    assert [o.Verdict for o in objs][0] == "reject"


def test_default_plan_falls_back_to_the_step_pmi(doc):
    step = NIST / "nist_ctc_01_asme1_ap242-e1.stp"
    part = api.load_part(doc, step)
    plan = api.resolve_plan(doc, part)
    from freecad_voxinspect.plan import read_ap242

    assert plan.source == "AP242" and len(plan.characteristics) >= 10
    assert [c.id for c in plan.characteristics] == [c.id for c in read_ap242(step).characteristics]
    assert all(int(f[4:]) <= len(part.Shape.Faces) for c in plan.characteristics for f in c.features)


@pytest.mark.parametrize("storage", ["link", "full"])
def test_saved_document_keeps_the_scan_as_a_link_or_a_full_copy(tmp_path, storage):
    """A saved inspection document is small with the (default) link setting and still gives every point back;
    with "full" it is self-contained; a link whose file has gone falls back to the drawn copy."""
    from freecad_voxinspect.workbench.app import preferences

    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 50, size=(200_000, 3))
    write_cloud(tmp_path / "cloud.ply", pts)
    before = preferences.scan_storage()
    preferences.set_scan_storage(storage)
    doc = FreeCAD.newDocument("VxStorage")
    try:
        obj = importer.import_scan(doc, tmp_path / "cloud.ply", max_display=20_000)
        name = obj.Name
        path = tmp_path / "scan.FCStd"
        doc.saveAs(str(path))
    finally:
        FreeCAD.closeDocument(doc.Name)
        preferences.set_scan_storage(before)
    size = path.stat().st_size
    if storage == "link":
        assert size < 1_000_000, size  # the display copy only (the full cloud is 4.8 MB of float64)
    else:
        assert size > 200_000 * 24 * 0.5, size
    importer._LINKED.clear()
    loaded = FreeCAD.openDocument(str(path))
    try:
        back = importer.scan_points(loaded.getObject(name))
        assert back.shape == (200_000, 3) and np.allclose(back, pts, atol=1e-6)
        (tmp_path / "cloud.ply").unlink()
        importer._LINKED.clear()
        gone = importer.scan_points(loaded.getObject(name))
        assert gone.shape == ((20_000, 3) if storage == "link" else (200_000, 3))
    finally:
        FreeCAD.closeDocument(loaded.Name)
