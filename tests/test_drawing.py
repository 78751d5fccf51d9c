"""The TechDraw page headless, on FreeCAD 0.20 and 1.x: the template found by its name in this FreeCAD, every
part view projected before the balloons ask TechDraw for face positions (1.x projects in a worker thread and
crashes if asked too early), one balloon per result."""

from __future__ import annotations

import json

import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()

from freecad_voxinspect.cloud.io import write_cloud  # noqa: E402
from freecad_voxinspect.common.errors import VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import api, drawing  # noqa: E402
from freecad_voxinspect.workbench.app.parts import build_part, save_step  # noqa: E402
from freecad_voxinspect.workbench.app.shapes import nominal_from_shape  # noqa: E402
from freecad_voxinspect.cloud.virtualscan import virtual_scan  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


def test_the_template_is_this_freecads_a3_landscape(tmp_path):
    path = drawing.template_path()
    assert path.is_file() and path.name in drawing.TEMPLATES
    assert 'freecad:editable="FC-Title"' in path.read_text(encoding="utf-8")
    base = tmp_path / "Mod" / "TechDraw" / "Templates"
    base.mkdir(parents=True)
    (base / "A3_Landscape_blank.svg").write_text("<svg/>")
    (base / "A3_Landscape_ISO5457_minimal.svg").write_text("<svg/>")
    assert drawing.template_path(str(tmp_path)).name == "A3_Landscape_ISO5457_minimal.svg"  # title block first
    (base / "A3_Landscape_TD.svg").write_text("<svg/>")
    assert drawing.template_path(str(tmp_path)).name == "A3_Landscape_TD.svg"
    with pytest.raises(VoxInspectError, match="no A3 landscape TechDraw template"):
        drawing.template_path(str(tmp_path / "nowhere"))


def test_page_is_built_headless_with_a_balloon_per_result(doc, tmp_path):
    shape = build_part("gauge_block")[0]
    step = save_step(shape, tmp_path / "gauge.step")
    scan = virtual_scan(nominal_from_shape(shape, "gauge"), spacing=0.25, sigma=0.004, seed=3)
    write_cloud(tmp_path / "gauge.ply", scan.points)
    top = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z - 2.0) < 1e-9)
    bottom = next(f"Face{i}" for i, f in enumerate(shape.Faces, 1) if abs(f.CenterOfMass.z) < 1e-9)
    plan = {"source": "json", "units": "mm", "datums": [], "characteristics": [
        {"id": "T", "characteristic": "distance", "features": [top, bottom], "nominal": 2.0, "lower": 0.01,
         "upper": 0.03},
        {"id": "F", "characteristic": "flatness", "features": [top], "nominal": 0.0, "lower": None, "upper": 0.02}]}
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    part = api.load_part(doc, step)
    api.inspect(doc, part, str(tmp_path / "gauge.ply"), str(tmp_path / "plan.json"), deviation=False)
    page = drawing.build_page(doc)
    assert page.Template.Template.endswith(drawing.TEMPLATES) or page.Template.Template.endswith(".svg")
    views = [v for v in page.Views if v.TypeId == "TechDraw::DrawViewPart"]
    assert len(views) == 4 and all(len(v.getVisibleEdges()) >= 4 for v in views)
    balloons = [v for v in page.Views if v.TypeId == "TechDraw::DrawViewBalloon"]
    assert sorted(b.Text.split()[0] for b in balloons) == ["F", "T"]
    assert all(b.SourceView in views for b in balloons)
    assert dict(page.Template.EditableTexts)["DrawingNumber"] == "gauge"


@pytest.mark.parametrize("name", ["din_rail_clip", "latching_lever"])
def test_balloon_anchors_are_projected_as_techdraw_draws_the_views(doc, name):
    """The balloons' origins are computed (TechDraw 1.0's cosmetic vertices corrupt the heap): the computed
    projection of the whole part spans exactly the edges TechDraw drew, in every view, at the view's scale."""
    shape = build_part(name)[0]
    obj = doc.addObject("Part::Feature", name)
    obj.Shape = shape
    page = doc.addObject("TechDraw::DrawPage", "Page")
    template = doc.addObject("TechDraw::DrawSVGTemplate", "Template")
    template.Template = str(drawing.template_path())
    page.Template = template
    points = [FreeCAD.Vector(*p) for p in shape.tessellate(0.01)[0]]
    for _, direction, xdir, _ in drawing.VIEWS:
        view = doc.addObject("TechDraw::DrawViewPart", "View")
        page.addView(view)
        view.Source = [obj]
        view.Direction, view.XDirection = drawing._vec(direction), drawing._vec(xdir)
        view.ScaleType, view.Scale = "Custom", 1.5
        doc.recompute()
        drawing.wait_for_geometry([view])
        edges = view.getVisibleEdges() + view.getHiddenEdges()
        bb = edges[0].BoundBox
        for e in edges[1:]:
            bb.add(e.BoundBox)
        centre = drawing.view_centre(shape, direction, xdir)
        xy = [drawing._project(view, p, centre) for p in points]
        xs, ys = [1.5 * p[0] for p in xy], [1.5 * p[1] for p in xy]
        got = (bb.XMin, bb.XMax, bb.YMin, bb.YMax)
        assert got == pytest.approx((min(xs), max(xs), min(ys), max(ys)), abs=0.05), (direction, got)
    drawing.wait_for_geometry(page.Views)
