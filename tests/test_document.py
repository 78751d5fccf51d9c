"""Headless write-back: result groups/objects and their properties, face verdicts and colours, one-transaction
Undo, FCStd save/load, replacement of a re-run, and clean failure."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

from freecad_voxinspect.common.errors import VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import document, preferences  # noqa: E402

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
