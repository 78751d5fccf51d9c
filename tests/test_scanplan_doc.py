"""Headless scan plan in the document (freecad_voxinspect.workbench.app.scanplan_doc): the plan group and its passes in
one transaction (one Undo), re-planning replaces the group, passes drawn in the part's frame, the predicted
cloud as a scan with its coverage, exports, the machine link against the simulator, the panel's figures, and a
failed or cancelled plan that leaves the document untouched."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

from freecad_voxinspect.common.errors import InputError  # noqa: E402
from freecad_voxinspect.workbench.app import importer, scanplan_doc  # noqa: E402
from freecad_voxinspect.workbench.app.parts import build_part  # noqa: E402
from freecad_voxinspect.common.progress import Cancelled  # noqa: E402
from freecad_voxinspect.scanplan import DmeSimulator, LinkError, dme_program, read_program  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


def _new_doc(name: str):
    doc = FreeCAD.newDocument(name)
    doc.UndoMode = 1
    lever = doc.addObject("Part::Feature", "Lever")
    lever.Label = "latching_lever"
    lever.Shape = build_part("latching_lever")[0]
    doc.recompute()
    return doc, lever


@pytest.fixture(scope="module")
def planned():
    """A document with the lever planned for 4 cavities (the plan is shared by the tests: read only)."""
    doc, lever = _new_doc("VxScanPlanShared")
    nominal = scanplan_doc.nominal_of(lever)
    undo0 = doc.UndoCount
    plan, group = scanplan_doc.make_plan(doc, lever, 4, nominal=nominal)
    yield {"doc": doc, "lever": lever, "plan": plan, "group": group, "nominal": nominal,
           "undo_added": doc.UndoCount - undo0}
    FreeCAD.closeDocument(doc.Name)


@pytest.fixture
def doc():
    d, lever = _new_doc("VxScanPlanTest")
    yield d, lever
    if d.Name in FreeCAD.listDocuments():
        FreeCAD.closeDocument(d.Name)


def test_plan_group_with_one_object_per_pass(planned):
    plan, group = planned["plan"], planned["group"]
    assert planned["undo_added"] == 1
    assert group.VoxInspectType == "ScanPlan" and group.Part == planned["lever"]
    assert group.Cavities == 4 and list(group.Order) == list(plan.order) and len(plan.order) == 3
    assert group.PassCount == len(plan.passes) == len(scanplan_doc.passes_of(group))
    assert group.Coverage == pytest.approx(plan.coverage) and json.loads(group.PlanJson)["coverage"] > 0.95
    subs = group.Group
    assert [s.Rank for s in subs] == list(plan.order) and [s.ScanOrder for s in subs] == [1, 2, 3]
    for sub in subs:
        mine = [p for p in plan.passes if p.orientation == sub.Rank]
        assert len(sub.Group) == len(mine) > 0
        assert all(o.Orientation == sub.Rank and o.Shape.isValid() and len(o.Shape.Faces) >= 1 for o in sub.Group)


def test_passes_are_drawn_in_the_part_frame(planned):
    plan, group = planned["plan"], planned["group"]
    bb = planned["lever"].Shape.BoundBox
    reach = plan.scanner.fov_width / 2 + plan.scanner.depth_of_field / 2
    for obj, p in zip(scanplan_doc.passes_of(group), plan.passes):
        o = plan.orientation(p.orientation)
        start = np.array([obj.TcpStart.x, obj.TcpStart.y, obj.TcpStart.z])
        end = np.array([obj.TcpEnd.x, obj.TcpEnd.y, obj.TcpEnd.z])
        assert o.to_table(start[None])[0] == pytest.approx(p.start, abs=1e-6)  # the posed pass, back in the part frame
        assert o.to_table(end[None])[0] == pytest.approx(p.end, abs=1e-6)
        beam = np.array([obj.Beam.x, obj.Beam.y, obj.Beam.z])
        assert beam @ o.rotation.T == pytest.approx(p.direction, abs=1e-9)
        mid = (start + end) / 2  # the TCP path runs over the part, not somewhere on the table
        assert bb.XMin - reach <= mid[0] <= bb.XMax + reach and bb.YMin - reach <= mid[1] <= bb.YMax + reach
        assert bb.ZMin - reach <= mid[2] <= bb.ZMax + reach
        # the laser sheet lies on the scanner's side of the TCP path: above it in the pose (table z up)
        sheet_top = o.to_table(np.array([[v.X, v.Y, v.Z] for v in obj.Shape.Vertexes]))[:, 2].max()
        assert sheet_top > p.start[2] + 1.0


def test_one_undo_removes_the_plan_and_replanning_replaces_it(doc, planned):
    d, lever = doc
    before = sorted(o.Name for o in d.Objects)
    plan = planned["plan"]
    group = scanplan_doc.draw_passes(d, plan, lever)
    n_objects = len(d.Objects)
    assert n_objects == len(before) + 1 + len(plan.order) + len(plan.passes)
    assert d.UndoCount == 1 and d.UndoNames == ["VoxInspect: scan plan"]
    d.undo()
    assert sorted(o.Name for o in d.Objects) == before
    d.redo()
    assert len(d.Objects) == n_objects
    group = scanplan_doc.plan_groups(d, lever)[0]
    # re-plan with a chosen selection: the old group goes in the same transaction, one group per part
    plan2, group2 = scanplan_doc.make_plan(d, lever, 2, orientations=(1, 4), nominal=planned["nominal"])
    assert list(plan2.order) == [1, 4] and list(group2.Order) == [1, 4] and group2.Cavities == 2
    assert scanplan_doc.plan_groups(d, lever) == [group2]
    assert d.UndoCount == 2
    d.undo()  # back to the first plan
    groups = scanplan_doc.plan_groups(d, lever)
    assert len(groups) == 1 and list(groups[0].Order) == list(plan.order) and groups[0].Cavities == 4
    assert len(d.Objects) == n_objects


def test_predicted_cloud_is_a_scan_with_the_coverage(doc, planned):
    d, lever = doc
    plan = planned["plan"]
    group = scanplan_doc.draw_passes(d, plan, lever)
    undo0 = d.UndoCount
    obj, coverage = scanplan_doc.predict_to_document(d, lever, plan, group=group, nominal=planned["nominal"])
    assert coverage >= 0.95
    assert d.UndoCount == undo0 + 1
    assert obj.TypeId == "Points::Feature" and importer.is_scan(obj) and obj in group.Group
    assert obj.PredictedCoverage == pytest.approx(coverage) and list(obj.Orientations) == list(plan.order)
    pts = importer.scan_points(obj)  # what Segment / Inspect read
    assert pts.shape == (obj.PointCount, 3) and obj.PointCount > 20_000
    assert len(obj.Points.Points) == obj.DisplayedPoints == obj.PointCount
    sample = pts[np.random.default_rng(0).choice(len(pts), 30, replace=False)]
    dist = [lever.Shape.distToShape(Part.Vertex(FreeCAD.Vector(*p)))[0] for p in sample]
    assert max(dist) < 0.05  # on the lever's surface (noise σ = 4 µm)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert lo == pytest.approx([0, 0, 0], abs=0.1) and hi == pytest.approx([40, 16, 5], abs=0.1)  # the whole part
    name = obj.Name
    d.undo()
    assert d.getObject(name) is None and scanplan_doc.plan_groups(d, lever)


def test_exports(tmp_path, planned):
    plan = planned["plan"]
    out = scanplan_doc.export_plan(plan, json_path=tmp_path / "plan.json", program_path=tmp_path / "plan.dme",
                                   summary_path=tmp_path / "plan.txt")
    assert set(out) == {"json", "program", "summary"}
    data = json.loads((tmp_path / "plan.json").read_text())
    assert [o["rank"] for o in data["orientations"] if o["selected"]] == sorted(plan.order)
    assert len(data["layout"]) == 4 * len(plan.order) and data["coverage"] == pytest.approx(plan.coverage, abs=1e-6)
    assert read_program(tmp_path / "plan.dme").commands == dme_program(plan).commands
    assert "Coverage:" in (tmp_path / "plan.txt").read_text()
    with pytest.raises(InputError):
        scanplan_doc.export_plan(plan, summary_path=tmp_path / "missing" / "plan.txt")


def test_send_to_the_simulator_resumes_after_an_error(planned):
    plan = planned["plan"]
    program = dme_program(plan)
    with DmeSimulator(error_at=40) as sim:
        with pytest.raises(LinkError) as err:
            scanplan_doc.send_plan(plan, sim.url, program=program, timeout=2.0)
        assert err.value.kind == "error" and 0 < err.value.resume_at <= err.value.completed < 40
        result = scanplan_doc.send_plan(plan, sim.url, program=program, start=err.value.resume_at, timeout=2.0)
        assert result.completed == result.total == len(program.commands)
        tail = len(program.commands) - err.value.resume_at
        assert sim.executed[-tail:] == list(program.commands[err.value.resume_at:])
        assert sim.executed[-1] == "EndSession()" and sim.connections == 2



def test_the_panel_s_program_and_dry_run_machine_come_from_scanplan_doc(planned):
    """The scan-plan panel calls only the app: the program it shows and sends, and the simulator of a dry run."""
    plan = planned["plan"]
    program = scanplan_doc.program(plan)
    assert list(program.commands) == list(dme_program(plan).commands) and program.commands
    sim = scanplan_doc.start_simulator()
    try:
        result = scanplan_doc.send_plan(plan, sim.url, program=program, timeout=2.0)
        assert result.completed == result.total == len(program.commands)
        assert sim.executed == list(program.commands)
    finally:
        sim.close()
    assert scanplan_doc.LinkError is LinkError

def _image(png: bytes) -> np.ndarray:
    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(png))[..., :3]


def test_thumbnails_and_layout_figures(planned):
    plan = planned["plan"]
    first = plan.order[0]
    color = np.array(scanplan_doc.orientation_color(plan, first))
    thumb = _image(scanplan_doc.thumbnail_png(plan, first, 96, 72))
    assert thumb.shape == (72, 96, 3)
    tinted = np.abs(thumb / np.maximum(thumb.max(axis=-1, keepdims=True), 1e-6)
                    - color / color.max()).max(axis=-1) < 0.15
    assert tinted.sum() > 200  # the part, shaded in its orientation's colour
    layout = _image(scanplan_doc.layout_png(plan, first, 380, 300))
    assert layout.shape == (300, 380, 3)
    exact = np.abs(layout - (0.85 * color + 0.15)).max(axis=-1) < 0.06  # part outlines (alpha 0.85 on white-ish)
    assert exact.sum() > 20
    assert scanplan_doc.orientation_color(plan, 99) == (0.55, 0.58, 0.62)


def test_failed_or_cancelled_plan_leaves_the_document_unchanged(doc, planned):
    d, lever = doc
    before = sorted(o.Name for o in d.Objects)
    with pytest.raises(InputError, match="do not fit"):
        scanplan_doc.make_plan(d, lever, 200, nominal=planned["nominal"])
    with pytest.raises(InputError, match="cavities"):
        scanplan_doc.make_plan(d, lever, 0, nominal=planned["nominal"])

    def stop(fraction, stage):
        if fraction > 0.4:
            raise Cancelled("stopped")

    with pytest.raises(Cancelled):
        scanplan_doc.make_plan(d, lever, 4, nominal=planned["nominal"], progress=stop)
    assert sorted(o.Name for o in d.Objects) == before and d.UndoCount == 0
    box = d.addObject("App::DocumentObjectGroup", "Empty")
    with pytest.raises(InputError, match="no faces"):
        scanplan_doc.nominal_of(box)
