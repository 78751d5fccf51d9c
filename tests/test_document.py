"""Headless write-back: result groups/objects and their properties, face verdicts and colours, one-transaction
Undo, FCStd save/load, replacement of a re-run, and clean failure."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

from freecad_voxinspect.common.errors import VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import document, preferences  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

_spec = importlib.util.spec_from_file_location("vx_cases", Path(__file__).parent / "gui" / "cases.py")
cases = importlib.util.module_from_spec(_spec)
sys.modules["vx_cases"] = cases
_spec.loader.exec_module(cases)


@pytest.fixture
def plate(doc):
    obj = doc.addObject("Part::Feature", "Plate")
    obj.Shape = cases.pin_plate()
    doc.recompute()
    return obj


def test_result_objects_and_properties(doc, plate):
    results = cases.synthetic_results(plate.Shape)
    objs = document.write_results(doc, plate, results)
    assert [o.CharacteristicId for o in objs] == ["T", "D1", "H1", "F1", "P1"]
    assert [o.Verdict for o in objs] == ["accept", "reject", "undecided", "accept", "not measured"]
    t, d1, _, f1, p1 = objs
    assert t.TypeId == "App::FeaturePython" and document.is_result(t)
    assert t.Value == pytest.approx(4.012) and t.Uncertainty == pytest.approx(0.004)
    assert t.Lower == pytest.approx(-0.04) and t.Upper == pytest.approx(0.04)
    assert (t.LowerLimit, t.UpperLimit) == (pytest.approx(3.96), pytest.approx(4.04))
    assert t.GaugeMin == pytest.approx(4.006) and t.GaugeMax == pytest.approx(4.018)
    assert t.LeastSquares == pytest.approx(4.012) and t.P1090P90 == pytest.approx(4.016)
    assert json.loads(t.Methods)["gauge"]["mean"] == pytest.approx(4.0121)
    assert d1.MinimumCircumscribed == pytest.approx(4.071) and d1.Characteristic == "diameter"
    assert f1.MinimumZone == pytest.approx(0.0062) and math.isnan(f1.Lower) and f1.LowerLimit == 0.0
    assert math.isnan(p1.Value) and "occluded" in p1.Reason and p1.PointsUsed == 0
    faces = cases.plate_faces(plate.Shape)
    assert t.Features == [(plate, (faces["top"], faces["bottom"]))]
    # 3D annotations near the faces, with id, value, limits and verdict mark
    assert t.Annotation.TypeId == "App::Annotation"
    assert t.Annotation.LabelText == ["T 4.012 [3.96, 4.04] \u2713"]
    assert d1.Annotation.LabelText == ["D1 4.071 [3.97, 4.03] \u2717"]
    assert f1.Annotation.LabelText == ["F1 0.006 [\u2264 0.02] \u2713"]
    assert p1.Annotation.LabelText[0].startswith("P1 n/m")
    pin = plate.Shape.Faces[int(faces["pin"][4:]) - 1]
    assert pin.distToShape(Part.Vertex(d1.Annotation.Position))[0] < 0.1 * plate.Shape.BoundBox.DiagonalLength


def test_group_face_verdicts_and_colors(doc, plate):
    results = cases.synthetic_results(plate.Shape)
    objs = document.write_results(doc, plate, results)
    (group,) = document.result_groups(doc, plate)
    assert group.TypeId == "App::DocumentObjectGroupPython" and group.Label == "Results cavity_1"
    assert document.results_of(group) == objs
    faces = cases.plate_faces(plate.Shape)
    for key, verdict in cases.EXPECTED_FACE_VERDICTS.items():
        assert group.FaceVerdicts[faces[key]] == verdict
    colors = preferences.verdict_colors()
    assert len(group.FaceColors) == len(plate.Shape.Faces)
    for key, verdict in cases.EXPECTED_FACE_VERDICTS.items():
        got = group.FaceColors[int(faces[key][4:]) - 1][:3]
        assert got == pytest.approx(colors[verdict], abs=1e-6), key
    assert colors["reject"][0] > 0.8 > colors["reject"][1] and colors["accept"][1] > 0.6 > colors["accept"][0]
    untoleranced = set(range(len(plate.Shape.Faces))) - {int(f[4:]) - 1 for f in faces.values()}
    assert untoleranced and all(group.FaceColors[i][:3] == pytest.approx(preferences.UNTOLERANCED_COLOR, abs=1e-6)
                                for i in untoleranced)
    assert group.Worst == "reject" and group.Summary["reject"] == "1" and group.Summary["accept"] == "2"
    assert group.AlignmentRms == pytest.approx(0.0041) and group.AlignmentMatrix.A14 == pytest.approx(0.1)
    assert document.group_results(group)["characteristics"][1]["value"] == pytest.approx(4.071)
    assert not FreeCAD.GuiUp and not document.apply_face_colors(group)


def test_single_undo_removes_everything_and_redo_restores(doc, plate):
    before = {o.Name for o in doc.Objects}
    document.write_results(doc, plate, cases.synthetic_results(plate.Shape))
    assert len(doc.Objects) == len(before) + 2 + 2 * 5  # group, annotation group, 5 results, 5 annotations
    doc.undo()
    assert {o.Name for o in doc.Objects} == before
    doc.redo()
    assert len(document.result_groups(doc)) == 1 and len(document.results_of(document.result_groups(doc)[0])) == 5


def test_rerun_replaces_group_and_cavities_get_their_own(doc, plate):
    r1 = cases.synthetic_results(plate.Shape, scan="cavity_1.ply")
    document.write_results(doc, plate, r1)
    r1["characteristics"][1]["value"], r1["characteristics"][1]["verdict"] = 4.01, "accept"
    document.write_results(doc, plate, r1)
    document.write_results(doc, plate, cases.synthetic_results(plate.Shape, scan="cavity_2.ply"))
    groups = document.result_groups(doc, plate)
    assert [g.ResultName for g in groups] == ["cavity_1", "cavity_2"]
    assert document.results_of(groups[0])[1].Verdict == "accept"
    assert len([o for o in doc.Objects if document.is_result(o)]) == 10
    doc.undo()  # only the last write goes
    assert [g.ResultName for g in document.result_groups(doc)] == ["cavity_1"]


def test_fcstd_save_and_load_keeps_results(doc, plate, tmp_path):
    document.write_results(doc, plate, cases.synthetic_results(plate.Shape))
    plate_name = plate.Name
    path = tmp_path / "results.FCStd"
    doc.saveAs(str(path))
    FreeCAD.closeDocument(doc.Name)
    loaded = FreeCAD.openDocument(str(path))
    try:
        (group,) = document.result_groups(loaded)
        objs = document.results_of(group)
        assert [o.Verdict for o in objs] == ["accept", "reject", "undecided", "accept", "not measured"]
        assert objs[1].Value == pytest.approx(4.071) and objs[1].Upper == pytest.approx(0.03)
        assert math.isnan(objs[4].Value) and objs[0].GaugeMean == pytest.approx(4.0121)
        assert group.Nominal.Name == plate_name and objs[1].Features[0][0].Name == plate_name
        faces = cases.plate_faces(group.Nominal.Shape)
        assert group.FaceVerdicts[faces["pin"]] == "reject"
        assert group.FaceColors[int(faces["pin"][4:]) - 1][:3] == pytest.approx(preferences.verdict_colors()["reject"],
                                                                                   abs=1e-6)
        assert objs[1].Annotation.LabelText[0].startswith("D1 4.071")
    finally:
        FreeCAD.closeDocument(loaded.Name)


def test_bad_results_leave_the_document_untouched(doc, plate):
    before = {o.Name for o in doc.Objects}
    with pytest.raises(VoxInspectError, match="characteristics"):
        document.write_results(doc, plate, {"part": "x"})
    bad = cases.synthetic_results(plate.Shape)
    bad["characteristics"][2]["verdict"] = "maybe"
    with pytest.raises(VoxInspectError, match="H1.*maybe"):
        document.write_results(doc, plate, bad)
    assert {o.Name for o in doc.Objects} == before
    with pytest.raises(VoxInspectError, match="shape"):
        document.write_results(doc, doc.addObject("App::DocumentObjectGroup", "G"), bad)


def test_pure_helpers():
    assert document.worst_verdict(["accept", "undecided", "not measured"]) == "undecided"
    assert document.worst_verdict(["accept", "reject"]) == "reject"
    assert document.worst_verdict(["not measured", "accept"]) == "not measured"
    assert document.worst_verdict([]) == "not measured"
    assert document.flatten_methods({"gauge": {"min": 1, "mean": 2.5}, "n": True, "least_squares": 3}) == {
        "GaugeMin": 1.0, "GaugeMean": 2.5, "LeastSquares": 3.0}
    ch = {"id": "A1", "nominal": 90.0, "lower": -0.002, "upper": 0.002, "value": 90.0012, "verdict": "accept"}
    assert document.annotation_text(ch) == "A1 90.0012 [89.998, 90.002] \u2713"
    assert document.annotation_text(dict(ch, verdict="undecided"), symbol=False).endswith(" ?")


# --------------------------------------------------------------------------------------------- legacy documents
LEGACY = Path(__file__).parent / "data" / "legacy"  # saved by 99be49b: make_legacy.py, then save_gui.py in its GUI


@pytest.mark.parametrize("name", ["legacy_results_plan.FCStd", "legacy_results_plan_gui.FCStd"])
def test_a_document_saved_by_the_old_code_opens_with_its_proxies(tmp_path, name):
    """The FCStd names its proxies ``freecad_voxinspect.freecad.document.ResultProxy`` etc. (the code before the
    shell moved): they must come back as the classes of today, with their results and plan readable."""
    from freecad_voxinspect.workbench.app import objects, plan_objects

    path = tmp_path / name
    path.write_bytes((LEGACY / name).read_bytes())  # never open (and so touch) the committed file itself
    doc = FreeCAD.openDocument(str(path))
    try:
        (group,) = objects.result_groups(doc)
        assert type(group.Proxy) is objects.ResultGroupProxy and group.ResultName == "cavity 3"
        results = objects.results_of(group)
        assert [type(o.Proxy) for o in results] == [objects.ResultProxy] * 2
        assert [(o.CharacteristicId, o.Verdict) for o in results] == [("T", "reject"), ("F", "accept")]
        assert results[0].Value == pytest.approx(2.0, abs=0.002) and results[0].LowerLimit == pytest.approx(2.01)
        assert [c["id"] for c in objects.group_results(group)["characteristics"]] == ["T", "F"]
        members = plan_objects.plan_group(doc).Group
        assert [type(o.Proxy) for o in members] == [plan_objects.PlanObjectProxy] * 3
        plan = plan_objects.read_plan(doc)
        assert [c.id for c in plan.characteristics] == ["T", "F"] and [d.label for d in plan.datums] == ["A"]
        assert plan_objects.nominal_object(doc) is group.Nominal
    finally:
        FreeCAD.closeDocument(doc.Name)
    # a fresh process imports the proxies by the old module paths only (nothing of the package loaded before)
    code = ("import json; from freecad_voxinspect.workbench.app import import_freecad; F=import_freecad(); "
            f"d=F.openDocument({str(path)!r}); "
            "print(json.dumps(sorted({f'{type(o.Proxy).__module__}.{type(o.Proxy).__name__}' "
            "for o in d.Objects if hasattr(o, 'Proxy')})))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [
        "freecad_voxinspect.workbench.app.objects.ResultGroupProxy",
        "freecad_voxinspect.workbench.app.objects.ResultProxy",
        "freecad_voxinspect.workbench.app.plan_objects.PlanObjectProxy"]


# --------------------------------------------------------------------------------------------- app / gui split
def _imports(path: Path) -> set:
    """Modules a file imports, at module level or inside functions (static: the AST)."""
    import ast

    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


QT = ("PySide", "PySide2", "PySide6", "FreeCADGui", "shiboken2", "shiboken6", "pivy")


def test_app_never_imports_gui_or_qt():
    app = REPO / "freecad_voxinspect" / "workbench" / "app"
    offenders = {}
    for path in sorted(app.glob("*.py")):
        if path.name == "drawing.py":  # TechDraw export needs the GUI: reworked separately (its own change)
            continue
        bad = sorted(m for m in _imports(path)
                     if m.startswith("freecad_voxinspect.workbench.gui") or m.split(".")[0] in QT)
        if bad:
            offenders[path.name] = bad
    assert offenders == {}


def test_no_import_cycle_in_the_workbench():
    """A cycle through function-level imports counts too (e.g. document ↔ viewproviders, commands ↔ a panel)."""
    pkg = REPO / "freecad_voxinspect"
    names = {}
    for path in list((pkg / "workbench").rglob("*.py")) + list((pkg / "freecad").glob("*.py")):
        dotted = ".".join(path.relative_to(REPO).with_suffix("").parts)
        names[dotted[:-9] if dotted.endswith(".__init__") else dotted] = path
    graph = {n: {m for m in _imports(p) if m in names and m != n} for n, p in names.items()}
    cycles = []

    def visit(node, stack):
        for nxt in graph[node]:
            if nxt in stack:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in done:
                visit(nxt, stack + [nxt])
        done.add(node)

    done: set = set()
    for start in sorted(graph):
        if start not in done:
            visit(start, [start])
    # a package's __init__ imported by its own modules (``from ...app import transaction``) is not a cycle of work
    real = [c for c in cycles if not any(b.startswith(a + ".") for a, b in zip(c, c[1:]))]
    assert real == []
    assert graph["freecad_voxinspect.workbench.gui.scanplan_panel"].isdisjoint(
        {"freecad_voxinspect.workbench.gui.commands"})


def test_view_hooks_do_nothing_headless():
    from freecad_voxinspect.workbench.app import viewhooks

    seen = []
    viewhooks.register("results", lambda *a: seen.append(a) or "decorated")
    try:
        assert viewhooks.call("results", 1, 2) is None and seen == []
    finally:
        viewhooks._HOOKS.pop("results", None)
    with pytest.raises(KeyError, match="unknown view hook"):
        viewhooks.register("nonsense", print)
