"""The TechDraw page, headless on FreeCAD 0.20 and 1.x, and its PDF/SVG export in the real GUI (under Xvfb).

Headless: the template found (VoxInspect's own, FreeCAD's as a fallback), every part view projected before the
balloons are placed (1.x projects in a worker thread and crashes if asked too early), the largest ISO 5455 scale
at which the views fit their area (checked against the edges TechDraw drew), one balloon and one table row per
characteristic with the right texts, verdict colours in the table, no internal names where a designer reads.
GUI: the exported SVG parsed — a balloon text per characteristic in its verdict's colour, the title block's
texts — on the demo lever and on NIST FTC-10 inspected against its own PMI (two sheets).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import xvfb_run

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()

from freecad_voxinspect import demo  # noqa: E402
from freecad_voxinspect.cloud.io import write_cloud  # noqa: E402
from freecad_voxinspect.cloud.virtualscan import virtual_scan  # noqa: E402
from freecad_voxinspect.common.errors import VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import api, document, drawing, preferences  # noqa: E402
from freecad_voxinspect.workbench.app.parts import build_part, save_step  # noqa: E402
from freecad_voxinspect.workbench.app.shapes import load_nominal, nominal_from_shape  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CTC01 = REPO / "tests" / "data" / "nist-pmi" / "nist_ctc_01_asme1_ap242-e1.stp"
FTC10 = REPO / "tests" / "data" / "nist-pmi" / "nist_ftc_10_asme1_ap242-e2.stp"
ARTIFACTS = REPO / "tests" / "artifacts" / "drawing"
FACE = re.compile(r"\bFace\d+\b")

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


# --- inputs: the demo lever (pin 1 moulded Ø1.97) and NIST CTC-01 with its PMI, each inspected once -------------

@pytest.fixture(scope="module")
def inspected(tmp_path_factory):
    """Factory ``inspected(name) -> FCStd path`` (``lever``, ``ctc01`` or ``ftc10``: 66 characteristics), each
    built and inspected once."""
    tmp = tmp_path_factory.mktemp("drawing")
    cache: dict = {}

    def get(name: str) -> Path:
        if name in cache:
            return cache[name]
        doc = FreeCAD.newDocument(f"Drawing_{name}")
        try:
            if name == "lever":
                step = save_step(demo._lever(), tmp / "lever.step")
                (tmp / "protocol.csv").write_text(demo.PROTOCOL)
                scan = virtual_scan(nominal_from_shape(demo._lever(pin1_d=1.97), "moulded"), spacing=0.12,
                                    sigma=0.004, seed=7)
                write_cloud(tmp / "Cavity1.ply", scan.points)
                part = api.load_part(doc, step, name="Lever")
                api.inspect(doc, part, str(tmp / "Cavity1.ply"), str(tmp / "protocol.csv"), deviation=False)
            else:
                step = CTC01 if name == "ctc01" else FTC10
                scan = virtual_scan(load_nominal(step), spacing=3.5, sigma=0.004, seed=1)
                write_cloud(tmp / "cavity_2.ply", scan.points)
                part = api.load_part(doc, step, name=name.upper())
                api.inspect(doc, part, str(tmp / "cavity_2.ply"), None, deviation=False)
            path = tmp / f"{name}.FCStd"
            doc.saveAs(str(path))
        finally:
            FreeCAD.closeDocument(doc.Name)
        cache[name] = path
        return path

    return get


@pytest.fixture
def page_of(inspected):
    """Factory ``page_of(name) -> (doc, page)``: the inspected document opened, its drawing built headless."""
    opened = []

    def get(name: str, sheet=None):
        doc = FreeCAD.openDocument(str(inspected(name)))
        opened.append(doc.Name)
        return doc, drawing.build_page(doc, sheet=sheet)

    yield get
    for name in opened:
        if name in FreeCAD.listDocuments():
            drawing.wait_for_geometry(FreeCAD.getDocument(name).Objects)
            FreeCAD.closeDocument(name)


def _mm(q) -> float:
    """A length property (a Quantity on some FreeCAD versions) in mm."""
    return float(getattr(q, "Value", q))


def _views(page, type_id):
    return [v for v in page.Views if v.TypeId == type_id]


def _edge_box(view) -> tuple:
    """Page rectangle of what TechDraw drew for ``view`` (its projected edges, placed at X, Y)."""
    edges = view.getVisibleEdges() + view.getHiddenEdges()
    bb = edges[0].BoundBox
    for e in edges[1:]:
        bb.add(e.BoundBox)
    x, y = _mm(view.X), _mm(view.Y)
    return (x + bb.XMin, y - bb.YMax, x + bb.XMax, y - bb.YMin)


def _within(box, area, tol=0.2) -> bool:
    return box[0] >= area[0] - tol and box[1] >= area[1] - tol and box[2] <= area[2] + tol and box[3] <= area[3] + tol


def _same_colour(hex_colour: str, rgb) -> bool:
    """``#RRGGBB`` equals the float colour ``rgb`` to one step of 8 bits (FreeCAD truncates, Python rounds)."""
    got = [int(hex_colour.lstrip("#")[i:i + 2], 16) for i in (0, 2, 4)]
    return all(abs(g - 255.0 * float(c)) <= 1.0 for g, c in zip(got, rgb[:3]))


def _table_cells(table) -> dict:
    """The table view's SVG (what TechDraw draws) as {(row, column): (text, cell fill)}; rows from 0 (header)."""
    root = ET.fromstring(table.Symbol)
    ns = "{http://www.w3.org/2000/svg}"
    cells: dict = {}
    for col, group in enumerate(g for g in root.iter(f"{ns}g") if re.search(r"_col[A-Z]+$", g.get("id", ""))):
        rects = [r for r in group if r.tag == f"{ns}rect"]
        texts = [t for t in group if t.tag == f"{ns}text"]
        for rect in rects:
            y, h = float(rect.get("y")), float(rect.get("height"))
            row = round(y / h)
            fill = re.search(r"fill:([^;]+);", rect.get("style", "")).group(1)
            inside = [t.text or "" for t in texts if y < float(t.get("y")) < y + h]
            cells[(row, col)] = (inside[0] if inside else "", fill)
    return cells


# --- text formats ------------------------------------------------------------------------------------------

def test_tolerance_and_deviation_texts():
    ch = {"id": "D", "characteristic": "diameter", "nominal": 20.0, "lower": -0.1, "upper": 0.05, "value": 20.0004,
          "verdict": "accept"}
    assert drawing.nominal_text(ch) == "Ø20" and drawing.tolerance_text(ch) == "+0.05/\u22120.1"
    assert drawing.deviation_text(ch) == "0.000"  # rounded to zero: no sign
    assert drawing.balloon_text(ch) == "D 20.000 0.000 Ø20 +0.05/\u22120.1 \u2713"
    sym = dict(ch, characteristic="distance", nominal=2.0, lower=-0.02, upper=0.02, value=1.9702, verdict="reject")
    assert drawing.tolerance_text(sym) == "\u00b10.02" and drawing.deviation_text(sym) == "\u22120.030"
    assert drawing.balloon_text(sym) == "D 1.970 \u22120.030 2 \u00b10.02 \u2717"
    one = dict(sym, lower=-0.2, upper=0.0)
    assert drawing.tolerance_text(one) == "0/\u22120.2"
    assert drawing.tolerance_text(dict(sym, lower=None)) == "\u2264 2.02"
    flat = {"id": "F", "characteristic": "flatness", "nominal": 0.0, "lower": None, "upper": 0.01, "value": None,
            "verdict": "not measured"}
    assert drawing.nominal_text(flat) == "\u2014" and drawing.deviation_text(flat) == "\u2014"
    assert drawing.balloon_text(flat) == "F n/m \u22640.01 \u2013"
    assert drawing.nominal_text(dict(ch, characteristic="angle", nominal=60.0)) == "60\u00b0"
    assert [drawing.scale_text(s) for s in (0.1, 0.5, 1.0, 2.0)] == ["1:10", "1:2", "1:1", "2:1"]


def test_texts_are_shortened_to_fit_their_field():
    text = "nist_ctc_01_asme1_ap242-e1 and a very long part name that no title block holds"
    short = drawing.fit_text(text, 60.0, 5.0)
    assert short.endswith("…") and drawing.text_width(short, 5.0) <= 60.0 < drawing.text_width(text, 5.0)
    assert drawing.fit_text("lever", 60.0, 5.0) == "lever"


def test_the_template_is_voxinspects_with_the_fields_written(tmp_path):
    path = drawing.template_path()
    assert path == drawing.OWN_TEMPLATE and path.is_file()
    svg = path.read_text(encoding="utf-8")
    for key in drawing.TITLE_FIELDS:
        assert f'freecad:editable="{key}"' in svg
    # FreeCAD's own A3 template as the fallback, found by its name in 0.20 or 1.x
    fallback = drawing.template_path(own=None)
    assert fallback.name in drawing.TEMPLATES and 'freecad:editable="FC-Title"' in fallback.read_text("utf-8")
    base = tmp_path / "Mod" / "TechDraw" / "Templates"
    base.mkdir(parents=True)
    (base / "A3_Landscape_blank.svg").write_text("<svg/>")
    (base / "A3_Landscape_ISO5457_minimal.svg").write_text("<svg/>")
    assert drawing.template_path(str(tmp_path), own=None).name == "A3_Landscape_ISO5457_minimal.svg"
    (base / "A3_Landscape_TD.svg").write_text("<svg/>")
    assert drawing.template_path(str(tmp_path), own=None).name == "A3_Landscape_TD.svg"
    with pytest.raises(VoxInspectError, match="no A3 landscape TechDraw template"):
        drawing.template_path(str(tmp_path / "nowhere"), own=tmp_path / "missing.svg")


# --- the page, headless ------------------------------------------------------------------------------------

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
    views = _views(page, "TechDraw::DrawViewPart")
    assert len(views) == 4 and all(len(v.getVisibleEdges()) >= 4 for v in views)
    balloons = _views(page, "TechDraw::DrawViewBalloon")
    assert sorted(b.Text.split()[0] for b in balloons) == ["F", "T"]
    assert all(b.SourceView in views for b in balloons)
    texts = dict(page.Template.EditableTexts)
    assert texts["Cavity"] == "gauge" and texts["PartName"] == "gauge" and texts["Plan"] == "plan.json"
    drawing.build_page(doc)  # rebuilt: the old page, its table and its spreadsheet are gone
    assert len([o for o in doc.Objects if o.TypeId == "TechDraw::DrawPage"]) == 1
    assert len([o for o in doc.Objects if o.TypeId == "Spreadsheet::Sheet"]) == 1
    drawing.wait_for_geometry(doc.Objects)


def _sheet(page):
    return drawing.get_sheet(page.VoxInspectSheet)


def _balloon_boxes(page) -> list:
    """(text, page rectangle) of each balloon of ``page``, from its position and :func:`drawing.balloon_size`."""
    out = []
    for b in _views(page, "TechDraw::DrawViewBalloon"):
        v = b.SourceView
        cx, cy = _mm(v.X) + v.Scale * _mm(b.X), _mm(v.Y) + v.Scale * _mm(b.Y)
        w, h = drawing.balloon_size(b.Text)
        out.append((b.Text, (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)))
    return out


def _expected_balloons(results) -> dict:
    """{balloon text: verdict}: one per characteristic, one per instance of a pattern."""
    return {drawing.balloon_text(ch): ch["verdict"] for r in results for _, ch, _ in drawing.balloon_entries(r)}


@pytest.mark.parametrize("name, size, scale", [("lever", "A3", 2.0), ("ctc01", "A3", 0.1)])
def test_views_at_the_largest_standard_scale_that_fits(page_of, name, size, scale):
    doc, page = page_of(name)
    sheet = _sheet(page)
    assert page.VoxInspectSheets == 1
    if drawing.drawn_text_factor() == 1.0:  # FreeCAD 0.x; 1.x draws texts larger: its balloons may need more room
        assert sheet.name == size and page.VoxInspectScale == scale
    scale = page.VoxInspectScale
    shape = page.VoxInspectGroup.Nominal.Shape
    assert drawing.choose_scale(shape, sheet.view_area) == scale
    bigger = drawing.STANDARD_SCALES[drawing.STANDARD_SCALES.index(scale) - 1]
    c0, c1, r0, r1 = drawing._grid_size(shape)
    w, h = (sheet.view_area[2] - sheet.view_area[0]), (sheet.view_area[3] - sheet.view_area[1])
    assert bigger * (c0 + c1) > w - 3 * drawing.GAP_X or bigger * (r0 + r1) > h - 3 * drawing.GAP_Y
    assert scale * max(c0, c1, r0, r1) >= drawing.MIN_VIEW_MM  # large enough to read on this sheet
    views = {v.Name: v for v in _views(page, "TechDraw::DrawViewPart")}
    assert {v.Scale for n, v in views.items() if n != "VoxInspectIsometric"} == {scale}
    boxes = {n: _edge_box(v) for n, v in views.items()}
    for n, box in boxes.items():  # what TechDraw drew lies in the view area, in the frame, clear of the title block
        assert _within(box, sheet.view_area) and _within(box, sheet.frame), (n, box)
        assert not drawing._overlap(box, sheet.title_block) and not drawing._overlap(box, sheet.table_area), n
    names = sorted(boxes)
    for i, a in enumerate(names):  # and the views do not overlap each other
        for b in names[i + 1:]:
            assert not drawing._overlap(boxes[a], boxes[b]), (a, b)
    front, top, right = boxes["VoxInspectFront"], boxes["VoxInspectTop"], boxes["VoxInspectRight"]
    assert top[1] > front[3] and right[0] > front[2]  # third angle: top above, right view right of the front
    assert _mm(views["VoxInspectFront"].X) == pytest.approx(_mm(views["VoxInspectTop"].X))
    assert _mm(views["VoxInspectFront"].Y) == pytest.approx(_mm(views["VoxInspectRight"].Y))
    assert dict(page.Template.EditableTexts)["FC-Scale"] == drawing.scale_text(scale)
    assert Path(page.Template.Template).name == "VoxInspect_A3_Landscape.svg"


def _plan_of(n: int, view: int = 2) -> list:
    """A balloon plan of ``n`` balloons on the top view, anchors spread over the part's top face."""
    return [(view, (0.0, 0.0), f"D{i} 35.000 0.000 \u00d835 \u00b10.2 \u2713", "accept", f"D{i}") for i in range(n)]


def test_the_sheet_is_chosen_from_the_part_and_its_characteristics():
    """Smallest sheet with the views ≥ MIN_VIEW_MM long, every balloon placed and the table on sheet 1: a larger
    part or more characteristics take a larger sheet; a forced size is kept; a bad size is named."""
    import Part

    small = Part.makeBox(40, 16, 5)
    sheet, scale, boxes = drawing.choose_sheet(small, _plan_of(3), rows=3)
    assert (sheet.name, scale) == ("A3", 2.0) and all(clean for _, clean in boxes)
    # a 40 mm part with 30 characteristics: A3's table holds them, its view area not their balloons at 2:1
    many, scale_many, boxes_many = drawing.choose_sheet(small, _plan_of(30), rows=30)
    assert drawing.SHEETS[many.name] > drawing.SHEETS["A3"] and all(clean for _, clean in boxes_many)
    # 50 rows do not fit A3's table (40 rows at 5.5 mm): A2 or larger
    assert drawing.get_sheet("A3").rows_per_block() - 1 < 50
    tall, _, _ = drawing.choose_sheet(small, _plan_of(3), rows=50)
    assert tall.rows_per_block() - 1 >= 50 and tall.name != "A3"
    # a 1 m part: 1:10 on A3 (80 mm) — a 3 m part needs A2 … for its views to reach MIN_VIEW_MM at 1:20
    big, big_scale, _ = drawing.choose_sheet(Part.makeBox(3000, 1000, 400), _plan_of(3), rows=3)
    assert big_scale * 3000 >= drawing.MIN_VIEW_MM and big.name in ("A2", "A1", "A0")
    forced, _, _ = drawing.choose_sheet(small, _plan_of(3), drawing.get_sheet("a1"), rows=3)
    assert forced.name == "A1"
    with pytest.raises(VoxInspectError, match="sheet 'B5': choose one of auto, A4, A3, A2, A1, A0"):
        drawing.get_sheet("B5")
    for name, (w, h) in drawing.SHEETS.items():  # every size has its template, frame and title block in place
        s = drawing.get_sheet(name)
        svg = s.template.read_text(encoding="utf-8")
        assert f'width="{w:g}mm" height="{h:g}mm"' in svg
        assert s.title_block[2] == s.frame[2] and s.title_block[3] - s.title_block[1] == 36.0
        assert _within(s.view_area, s.frame) and not drawing._overlap(s.view_area, s.title_block)


def test_a_forced_sheet_size_is_used(page_of):
    doc, page = page_of("lever", sheet="A2")
    sheet = _sheet(page)
    assert sheet.name == "A2" and Path(page.Template.Template).name == "VoxInspect_A2_Landscape.svg"
    assert page.VoxInspectScale >= (5.0 if drawing.drawn_text_factor() == 1.0 else 2.0)  # drawn larger than on A3
    for v in _views(page, "TechDraw::DrawViewPart"):
        assert _within(_edge_box(v), sheet.view_area), v.Name
    for text, box in _balloon_boxes(page):
        assert _within(box, sheet.view_area), text
    with pytest.raises(VoxInspectError, match="sheet 'A5'"):
        drawing.build_page(doc, sheet="A5")


def test_text_heights_are_at_least_iso_3098_minimum(page_of):
    """Every text of the page at least 2.5 mm high at 1:1 print: the template's, the annotations', the balloons',
    the table's (its text size in sheet units × the table's scale)."""
    doc, page = page_of("ctc01")
    heights = []
    for pg in drawing.pages_of(page):
        svg = Path(pg.Template.Template).read_text(encoding="utf-8")
        heights += [("template", float(v)) for v in re.findall(r"font-size:([0-9.]+)px", svg)]
        heights += [(n.Label, _mm(n.TextSize)) for n in _views(pg, "TechDraw::DrawViewAnnotation")]
        for t in _views(pg, "TechDraw::DrawViewSpreadsheet"):
            heights.append((t.Label, float(t.TextSize) * t.Scale * drawing.SYMBOL_MM))
            root = ET.fromstring(t.Symbol)  # what TechDraw draws: the cells' font size in sheet units
            sizes = {float(re.sub(r"[a-z]+$", "", e.get("font-size"))) for e in root.iter() if e.get("font-size")}
            heights += [(t.Label + " (drawn)", f * t.Scale * drawing.SYMBOL_MM) for f in sizes]
    heights.append(("balloon", drawing.BALLOON_FONT))
    assert len(heights) > 20
    small = [(what, h) for what, h in heights if h < drawing.MIN_TEXT - 1e-9]
    assert not small, small


@pytest.mark.parametrize("name", ["lever", "ctc01"])
def test_one_balloon_per_instance_and_one_table_row_per_characteristic(page_of, name):
    doc, page = page_of(name)
    group = page.VoxInspectGroup
    results = document.results_of(group)
    colors = preferences.verdict_colors()
    balloons = _views(page, "TechDraw::DrawViewBalloon")
    expected = _expected_balloons(results)
    n_instances = sum(max(1, len(json.loads(r.Instances or "[]"))) for r in results)
    assert len(balloons) == n_instances == len(expected)
    assert sorted(b.Text for b in balloons) == sorted(expected)
    if name == "ctc01":  # its n× callouts: each instance its own balloon, id, value and verdict
        assert n_instances > len(results)
        pattern = next(r for r in results if len(json.loads(r.Instances or "[]")) > 1)
        insts = json.loads(pattern.Instances)
        ids = sorted(b.Text.split()[0] for b in balloons if b.Text.split()[0].startswith(pattern.CharacteristicId + "."))
        assert ids == sorted(f"{pattern.CharacteristicId}.{i}" for i in range(1, len(insts) + 1))
        for i, inst in enumerate(insts, 1):
            b = next(b for b in balloons if b.Text.split()[0] == f"{pattern.CharacteristicId}.{i}")
            ch = dict(drawing._ch_of(pattern), value=inst["value"], verdict=inst["verdict"])
            assert drawing.actual_text(ch) in b.Text and b.Text.endswith(document.SYMBOLS[inst["verdict"]])
        anchors = {(round(_mm(b.OriginX), 3), round(_mm(b.OriginY), 3), b.SourceView.Name) for b in balloons
                   if b.Text.split()[0].startswith(pattern.CharacteristicId + ".")}
        assert len(anchors) == len(insts)  # each leader points at its own instance
    for r in results:  # the balloon carries actual, deviation and tolerance
        for bid, ch, _ in drawing.balloon_entries(r):
            b = next(b for b in balloons if b.Text.split()[0] == bid)
            assert drawing.actual_text(ch) in b.Text and drawing.tolerance_text(ch) in b.Text
            if not drawing._geometric(ch) and ch["value"] is not None:
                assert f" {drawing.deviation_text(ch)} " in b.Text
    table = _views(page, "TechDraw::DrawViewSpreadsheet")
    assert len(table) == 1
    cells = _table_cells(table[0])
    header = [cells[(0, c)][0] for c in range(len(drawing.TABLE_COLUMNS))]
    assert header == [h for h, _ in drawing.TABLE_COLUMNS]
    assert max(r for r, _ in cells) == len(results)  # one row per characteristic, none left out
    for row, r in enumerate(results, 1):
        ch = drawing._ch_of(r)
        got = [cells[(row, c)][0] for c in range(len(drawing.TABLE_COLUMNS))]
        assert got[0] == r.CharacteristicId and got[2:6] == [drawing.nominal_text(ch), drawing.tolerance_text(ch),
                                                             drawing.actual_text(ch), drawing.deviation_text(ch)]
        assert got[7] == r.Verdict  # the verdict in words, its cell in the verdict's colour
        assert _same_colour(cells[(row, 7)][1], drawing.tint(colors[r.Verdict])), (r.Verdict, cells[(row, 7)])
    verdicts = {r.Verdict for r in results}
    assert ("reject" in verdicts) if name == "lever" else ("undecided" in verdicts or "accept" in verdicts)
    _assert_table_in(table[0], len(results) + 1, _sheet(page).table_area)


def _assert_table_in(t, rows: int, area: tuple) -> None:
    """The table lies in ``area`` at the size it was laid out for, its text at least MIN_TEXT high."""
    k = t.Scale * drawing.SYMBOL_MM
    root = ET.fromstring(t.Symbol)
    width = sum(float(r.get("width")) for r in root.iter("{http://www.w3.org/2000/svg}rect")
                if float(r.get("y")) == 0.0) * k
    height = rows * drawing.SHEET_ROW * k
    assert width == pytest.approx(drawing.TABLE_W, abs=1.0)
    assert height == pytest.approx(rows * drawing.ROW_H, abs=0.05)
    tx, ty = _mm(t.X), _mm(t.Y)
    box = (tx - width / 2, ty - height / 2, tx + width / 2, ty + height / 2)
    assert _within(box, area, tol=0.5), box
    assert float(t.TextSize) * k >= drawing.MIN_TEXT


@pytest.fixture
def ftc10_a3(inspected):
    """NIST FTC-10 (66 characteristics) drawn on a forced A3: (document, first page)."""
    doc = FreeCAD.openDocument(str(inspected("ftc10")))
    name = doc.Name
    page = drawing.build_page(doc, sheet="A3")
    yield doc, page
    if name in FreeCAD.listDocuments():
        drawing.wait_for_geometry(FreeCAD.getDocument(name).Objects)
        FreeCAD.closeDocument(name)


def test_a_long_table_continues_on_a_second_sheet(ftc10_a3):
    """66 rows do not fit A3's table at a readable height: the first 40 there, the rest on sheet 2 (a second
    TechDraw page of the same size, its title block "2/2"), every row once, in order, none shrunk."""
    doc, page = ftc10_a3
    group = page.VoxInspectGroup
    results = document.results_of(group)
    assert len(results) == 66
    pages = drawing.pages_of(page)
    assert [p.VoxInspectSheetNo for p in pages] == [1, 2] and {p.VoxInspectSheets for p in pages} == {2}
    assert pages[0] == page and all(p.VoxInspectSheet == "A3" and p.VoxInspectGroup == group for p in pages)
    assert [dict(p.Template.EditableTexts)["SheetNumber"] for p in pages] == ["1/2", "2/2"]
    assert len([o for o in doc.Objects if o.TypeId == "TechDraw::DrawPage"]) == 2
    sheet = _sheet(page)
    first = _views(page, "TechDraw::DrawViewSpreadsheet")
    second = _views(pages[1], "TechDraw::DrawViewSpreadsheet")
    assert len(first) == 1 and len(second) >= 1
    assert not _views(pages[1], "TechDraw::DrawViewPart")  # sheet 2: the table only
    rows = []
    for t, area in [(first[0], sheet.table_area)] + [(t, sheet.continuation_area) for t in second]:
        cells = _table_cells(t)
        n = max(r for r, _ in cells)
        assert [cells[(0, c)][0] for c in range(len(drawing.TABLE_COLUMNS))] == [h for h, _ in drawing.TABLE_COLUMNS]
        rows += [cells[(r, 0)][0] for r in range(1, n + 1)]
        _assert_table_in(t, n + 1, area)
    assert max(r for r, _ in _table_cells(first[0])) == sheet.rows_per_block() - 1 == 40
    assert rows == [r.CharacteristicId for r in results]  # every row once, in order
    titles = [line for n in _views(page, "TechDraw::DrawViewAnnotation") for line in n.Text]
    assert any("continued on sheet 2/2" in t for t in titles)
    # one balloon per characteristic or pattern instance (FreeCAD 1.x's faces make instances of some), none
    # overlapping
    balloons = _views(page, "TechDraw::DrawViewBalloon")
    assert len(balloons) == sum(max(1, len(json.loads(r.Instances or "[]"))) for r in results) >= 66
    assert not _views(pages[1], "TechDraw::DrawViewBalloon")
    if len(balloons) == 66 and drawing.drawn_text_factor() == 1.0:  # FreeCAD 0.x: A3 holds 66 balloons apart
        assert page.VoxInspectUnplaced == 0
    if page.VoxInspectUnplaced == 0:
        _assert_balloons_clear(page)
    else:  # the scan's pattern instances (measured, each its own balloon) or 1.x's larger texts crowd a forced
        # A3: the sheet says so instead of hiding it (the automatic choice takes a larger sheet: test below)
        notes = [line for n in _views(page, "TechDraw::DrawViewAnnotation") for line in n.Text]
        assert any(line.startswith(f"{page.VoxInspectUnplaced} balloon(s) found no free place") for line in notes)
    drawing.build_page(doc, sheet="A3")  # rebuilt: the old pages, tables and spreadsheets are gone
    assert len([o for o in doc.Objects if o.TypeId == "TechDraw::DrawPage"]) == 2
    assert len([o for o in doc.Objects if o.TypeId == "Spreadsheet::Sheet"]) == 1 + len(second)


def test_the_table_fits_sheet_1_of_the_sheet_chosen_for_it(inspected):
    """Automatic: FTC-10's 66 rows and balloons take a sheet whose table holds them all (no second sheet)."""
    doc = FreeCAD.openDocument(str(inspected("ftc10")))
    try:
        group = document.result_groups(doc)[-1]
        results = document.results_of(group)
        shape = group.Nominal.Shape
        plan = drawing._plan_balloons(shape, results)
        sheet, scale, boxes = drawing.choose_sheet(shape, plan, rows=len(results))
        assert sheet.rows_per_block() - 1 >= 66 and all(clean for _, clean in boxes)
        assert drawing.table_sheets([([], "accept")] * 66, sheet) == [[[([], "accept")] * 66]]
        assert len(drawing.table_sheets([([], "accept")] * 66, drawing.get_sheet("A3"))) == 2
        # A4: the views alone on sheet 1, the table on sheet 2
        assert drawing.table_sheets([([], "accept")] * 3, drawing.get_sheet("A4")) == [[], [[([], "accept")] * 3]]
    finally:
        FreeCAD.closeDocument(doc.Name)


def _assert_balloons_clear(page) -> None:
    sheet = _sheet(page)
    views = {v.Name: v for v in _views(page, "TechDraw::DrawViewPart")}
    drawn = [_edge_box(v) for v in views.values()]
    boxes = _balloon_boxes(page)
    for b in _views(page, "TechDraw::DrawViewBalloon"):
        v = b.SourceView
        anchor = (_mm(v.X) + v.Scale * _mm(b.OriginX), _mm(v.Y) + v.Scale * _mm(b.OriginY))
        assert _within((*anchor, *anchor), _edge_box(v), tol=0.5), b.Text  # the leader starts on its view
    for i, (text, box) in enumerate(boxes):
        assert _within(box, sheet.view_area), text
        assert not any(drawing._overlap(box, d) for d in drawn), text
        assert not any(drawing._overlap(box, other) for _, other in boxes[i + 1:]), text


@pytest.mark.parametrize("name", ["lever", "ctc01"])
def test_balloons_clear_of_views_and_of_each_other(page_of, name):
    doc, page = page_of(name)
    assert page.VoxInspectUnplaced == 0
    _assert_balloons_clear(page)


@pytest.mark.parametrize("name", ["lever", "ctc01"])
def test_no_internal_names_where_the_designer_reads(page_of, name):
    doc, page = page_of(name)
    group = page.VoxInspectGroup
    internal = {o.Name for o in doc.Objects} - {o.Label for o in doc.Objects}
    title = dict(page.Template.EditableTexts)
    texts = [title[k] for k in drawing.TITLE_FIELDS]
    texts += [b.Text for b in _views(page, "TechDraw::DrawViewBalloon")]
    texts += [line for n in _views(page, "TechDraw::DrawViewAnnotation") for line in n.Text]
    cells = _table_cells(_views(page, "TechDraw::DrawViewSpreadsheet")[0])
    feature = len(drawing.TABLE_COLUMNS) - 1
    texts += [text for (_, col), (text, _) in cells.items() if col != feature]  # face names: the last column only
    for text in texts:
        assert not FACE.search(text), text
        assert not any(re.search(rf"\b{re.escape(n)}\b", text) for n in internal), text
        assert "VoxInspect" not in text, text
    assert title["PartName"] == (group.Part or group.Nominal.Label) and title["Cavity"] == group.ResultName
    assert any(FACE.search(text) for (_, col), (text, _) in cells.items() if col == feature)  # secondary reference
    for key, (width, size) in drawing.TITLE_FIELDS.items():  # every title text fits its field
        assert drawing.text_width(title[key], size) <= width, (key, title[key])
    if name == "ctc01":
        assert title["Plan"] == f"AP242 PMI of {CTC01.name}"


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


# --- the export, in the GUI --------------------------------------------------------------------------------

GUI_SCRIPT = r"""
import glob, json, os, traceback
from PySide import QtCore
import FreeCAD as App, FreeCADGui as Gui
JOB = json.load(open(os.environ["VOXINSPECT_DRAWING_JOB"]))
def main():
    out = {}
    try:
        from freecad_voxinspect.workbench.app import api, drawing
        for case in JOB["cases"]:
            doc = App.openDocument(case["fcstd"])
            page = api.export_drawing(doc, case["pdf"], case["svg"], sheet=case.get("sheet"))
            out[case["name"]] = {"balloon_colors": {b.Text: list(b.ViewObject.Color[:3]) for b in page.Views
                                                    if b.TypeId == "TechDraw::DrawViewBalloon"},
                                 "frames": getattr(page.ViewObject, "ShowFrames", None),
                                 "sheets": len(drawing.pages_of(page)), "size": page.VoxInspectSheet}
            if case["name"] == "lever":  # an export that fails half-way leaves the old file and no temporary one
                import TechDrawGui
                broken = JOB["broken"]
                with open(broken, "w") as f:
                    f.write("the old drawing")
                saved = TechDrawGui.exportPageAsSvg
                def fail(*args):
                    raise RuntimeError("disk full")
                TechDrawGui.exportPageAsSvg = fail
                try:
                    drawing.export_page(page, broken, broken[:-4] + ".svg")
                    out["broken"] = "no error"
                except Exception as e:
                    out["broken"] = str(e)
                finally:
                    TechDrawGui.exportPageAsSvg = saved
                out["broken_left"] = sorted(os.path.basename(p) for p in glob.glob(os.path.join(os.path.dirname(broken), ".*")))
            App.closeDocument(doc.Name)
    except Exception:
        out["error"] = traceback.format_exc()
    json.dump(out, open(JOB["result"], "w"))
    for d in list(App.listDocuments().values()):
        App.closeDocument(d.Name)
    QtCore.QTimer.singleShot(0, Gui.getMainWindow().close)
    QtCore.QTimer.singleShot(8000, lambda: os._exit(3))
QtCore.QTimer.singleShot(0, main)
"""

CASES = (("lever", None), ("ftc10", "A3"))  # CTC-01 is built and checked headless above


@pytest.fixture(scope="module")
def exported(inspected, tmp_path_factory):
    """The drawings of the lever and FTC-10 (on a forced A3: two sheets) exported by the FreeCAD GUI
    under Xvfb: {name: (svg, pdf, record)}; rendered to PNG in tests/artifacts/drawing/ to be looked at."""
    if not shutil.which("xvfb-run") or not shutil.which("freecad"):
        pytest.skip("xvfb-run or freecad missing")
    tmp = tmp_path_factory.mktemp("drawing_gui")
    home = tmp / "home"
    subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(home)], check=True,
                   cwd=REPO, capture_output=True)
    cases = [{"name": n, "sheet": sheet, "fcstd": str(inspected(n)), "pdf": str(tmp / "out" / f"{n}.pdf"),
              "svg": str(tmp / "out" / f"{n}.svg")} for n, sheet in CASES]
    (tmp / "broken").mkdir()
    (tmp / "job.json").write_text(json.dumps({"cases": cases, "result": str(tmp / "result.json"),
                                              "broken": str(tmp / "broken" / "drawing.pdf")}))
    (tmp / "export.py").write_text(GUI_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "QT_QPA_PLATFORM")}
    env.update(HOME=str(home), QTWEBENGINE_DISABLE_SANDBOX="1", VOXINSPECT_DRAWING_JOB=str(tmp / "job.json"))
    proc = subprocess.run(["timeout", "900", *xvfb_run(), "freecad",
                           str(tmp / "export.py")], env=env, cwd=tmp, capture_output=True, text=True, timeout=960)
    assert (tmp / "result.json").exists(), f"rc {proc.returncode}: {proc.stderr[-2000:]}"
    record = json.loads((tmp / "result.json").read_text())
    assert "error" not in record, record["error"]
    record["tmp"] = str(tmp)
    if shutil.which("pdftoppm"):
        art = ARTIFACTS / ("freecad1" if FreeCAD.Version()[0] != "0" else "freecad020")
        art.mkdir(parents=True, exist_ok=True)
        for c in cases:
            subprocess.run(["pdftoppm", "-png", "-r", "110", c["pdf"], str(art / c["name"])], check=True)
    return {c["name"]: (Path(c["svg"]), Path(c["pdf"]), record[c["name"]]) for c in cases} | {"_": record}


def _svg_texts(svg: Path) -> list:
    """(text, fill) of every text element of an exported page (tspans joined)."""
    root = ET.parse(svg).getroot()
    return [("".join(t.itertext()).strip(), (t.get("fill") or "").upper())
            for t in root.iter("{http://www.w3.org/2000/svg}text")]


def _pdf_pages(pdf: Path) -> int:
    out = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True, check=True).stdout
    return int(re.search(r"^Pages:\s+(\d+)", out, re.M).group(1))


@pytest.mark.timeout(1800)  # the module's inspections and two GUI exports (FTC-10's four views: ~1.5 min)
@pytest.mark.parametrize("name", [n for n, _ in CASES])
def test_exported_svg_has_a_balloon_per_instance_in_its_verdict_colour(exported, inspected, name):
    svg, pdf, record = exported[name]
    assert pdf.stat().st_size > 10_000 and pdf.read_bytes()[:5] == b"%PDF-"
    assert record["frames"] in (False, None)  # inside FreeCAD no frames and object labels on the page
    doc = FreeCAD.openDocument(str(inspected(name)))
    try:
        group = document.result_groups(doc)[-1]
        results = document.results_of(group)
        expected = _expected_balloons(results)
        part = group.Part or group.Nominal.Label
        cavity = group.ResultName
    finally:
        FreeCAD.closeDocument(doc.Name)
    colors = preferences.verdict_colors()
    texts = _svg_texts(svg)
    found = {t: fill for t, fill in texts if t in expected}
    assert set(found) == set(expected)  # every balloon drawn, with its text
    assert len([t for t, _ in texts if t in expected]) == len(expected)  # and once
    for text, verdict in expected.items():
        assert _same_colour(found[text], drawing.ink(colors[verdict])), (text, verdict, found[text])
        assert record["balloon_colors"][text] == pytest.approx(list(drawing.ink(colors[verdict])), abs=2e-3)
    words = [t for t, _ in texts]
    assert part in words and cavity in words  # the title block's texts, as written
    assert not any(FACE.search(t) or "VoxInspect" in t for t in words)  # the table (with its faces) is drawn as paths
    sheets = 2 if name == "ftc10" else 1
    assert record["sheets"] == sheets and _pdf_pages(pdf) == sheets  # the continuation sheet: page 2 of the PDF
    second = svg.with_name(f"{svg.stem}_sheet2.svg")
    assert second.is_file() == (sheets == 2)
    if sheets == 2:
        words2 = [t for t, _ in _svg_texts(second)]
        assert "2/2" in words2 and not any(t in expected for t in words2)  # the table's sheet: no balloons
    assert not [p.name for p in pdf.parent.iterdir() if p.name.startswith(".")]  # no temporary files left


@pytest.mark.timeout(1800)
def test_a_failed_export_leaves_the_old_file_and_no_temporary_one(exported):
    record = exported["_"]
    assert "disk full" in record["broken"]
    broken = Path(record["tmp"]) / "broken"
    assert (broken / "drawing.pdf").read_text() == "the old drawing"  # not replaced by a half-written drawing
    assert not (broken / "drawing.svg").exists() and record["broken_left"] == []
