"""The inspection plan as FreeCAD document objects (headless): write/read, FCStd save → reopen (also in a
fresh process, so the proxy is restored by module path), add/remove, undo, errors leave nothing half-done."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import import_freecad
from freecad_voxinspect.plan.model import Characteristic, Datum, DatumTarget, Plan

FreeCAD = import_freecad()
import Part  # noqa: E402

from freecad_voxinspect.workbench.app import plan_objects as po  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]


def sample_plan() -> Plan:
    return Plan("csv", "mm", (
        Characteristic("1", "distance", ("Face1", "Face2"), 10.0, -0.1, 0.1, datums=("A",), label="width"),
        Characteristic("2", "flatness", ("Face5",), 0.0, None, 0.05),
        Characteristic("3", "diameter", ("Face7",), 6.0, 0.004, 0.012, modifiers=("fit=G6",)),
        Characteristic("4", "position", ("Face7",), 0.0, None, 0.2, datums=("A", "B(M)"),
                       modifiers=("M", "diameter_zone")),
        Characteristic("5", "distance", ("Face3", "Face4"), 20.0, None, None, basic=True)),
        (Datum("A", ("Face5",)), Datum("B", ("Face1",), targets=(DatumTarget("B1", "point", ("Face1",),
                                                                              (0.0, 5.0, 5.0)),))),
        part="block")


@pytest.fixture
def doc_with_part():
    doc = FreeCAD.newDocument("plan_test")
    doc.UndoMode = 1
    part = doc.addObject("Part::Feature", "Block")
    part.Shape = Part.makeBox(10, 20, 30).cut(Part.makeCylinder(3, 30, FreeCAD.Vector(5, 10, 0)))
    doc.recompute()
    name = doc.Name
    yield doc, part
    if name in FreeCAD.listDocuments():
        FreeCAD.closeDocument(name)


def test_write_and_read_back(doc_with_part):
    doc, part = doc_with_part
    assert len(part.Shape.Faces) == 7
    plan = sample_plan()
    group = po.write_plan(doc, part, plan)
    assert group.TypeId == "App::DocumentObjectGroup" and group.Label == "Inspection plan"
    chars = po.characteristic_objects(doc)
    assert [o.CharacteristicId for o in chars] == ["1", "2", "3", "4", "5"]
    o = chars[0]
    assert o.TypeId == "App::FeaturePython"
    assert (o.Characteristic, o.Nominal, o.Lower, o.Upper) == ("distance", 10.0, -0.1, 0.1)
    assert o.Features == [(part, ("Face1", "Face2"))] and list(o.Datums) == ["A"]
    assert o.CharacteristicLabel == "width" and o.Basic is False
    assert chars[1].Lower != chars[1].Lower  # NaN: a geometric tolerance has no lower deviation
    assert list(chars[3].Modifiers) == ["M", "diameter_zone"] and chars[4].Basic is True
    back = po.read_plan(doc)
    assert back == Plan("fcstd", "mm", plan.characteristics, plan.datums, part="block")
    assert po.nominal_object(doc) is part


def test_survives_save_and_reopen(doc_with_part, tmp_path):
    doc, part = doc_with_part
    plan = sample_plan()
    po.write_plan(doc, part, plan)
    path = tmp_path / "plan.FCStd"
    doc.saveAs(str(path))
    expected = po.read_plan(doc)
    FreeCAD.closeDocument(doc.Name)
    reopened = FreeCAD.openDocument(str(path))
    try:
        assert po.read_plan(reopened) == expected
        objs = po.characteristic_objects(reopened)
        assert objs[0].Features[0][0].Name == "Block"
        assert type(objs[0].Proxy).__name__ == "PlanObjectProxy"
    finally:
        FreeCAD.closeDocument(reopened.Name)
    # a fresh process must restore the proxy by module path and read the same plan
    code = ("import json,sys; from freecad_voxinspect.workbench.app import import_freecad; F=import_freecad(); "
            "from freecad_voxinspect.workbench.app import plan_objects as po; "
            f"d=F.openDocument({str(path)!r}); "
            "print(json.dumps([type(o.Proxy).__name__ for o in po.characteristic_objects(d)])); "
            "print(po.read_plan(d).to_json(indent=None))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert json.loads(lines[-2]) == ["PlanObjectProxy"] * 5
    assert Plan.from_json(lines[-1]) == expected


def test_read_fcstd_plan_and_load_plan(doc_with_part, tmp_path):
    from freecad_voxinspect.plan import load_plan

    doc, part = doc_with_part
    po.write_plan(doc, part, sample_plan())
    path = tmp_path / "part.FCStd"
    doc.saveAs(str(path))
    plan = load_plan(path)
    assert plan.source == "fcstd" and [c.id for c in plan.characteristics] == ["1", "2", "3", "4", "5"]
    assert po.read_fcstd_plan(path) == plan


def test_write_replaces_and_undo_restores(doc_with_part):
    doc, part = doc_with_part
    po.write_plan(doc, part, sample_plan())
    small = Plan("csv", "mm", (Characteristic("9", "flatness", ("Face6",), 0.0, None, 0.1),), ())
    po.write_plan(doc, part, small)
    assert [o.CharacteristicId for o in po.characteristic_objects(doc)] == ["9"]
    assert len([o for o in doc.Objects if o.TypeId == "App::DocumentObjectGroup"]) == 1
    doc.undo()
    assert [o.CharacteristicId for o in po.characteristic_objects(doc)] == ["1", "2", "3", "4", "5"]


def test_add_and_remove(doc_with_part):
    doc, part = doc_with_part
    ch = Characteristic("R1", "roundness", ("Face7",), 0.0, None, 0.01)
    obj = po.add_characteristic(doc, part, ch)
    assert obj.CharacteristicId == "R1" and po.plan_group(doc) is not None
    assert po.read_plan(doc).characteristics == (ch,)
    with pytest.raises(InputError, match="already has"):
        po.add_characteristic(doc, part, ch)
    po.remove_characteristic(doc, "R1")
    assert po.read_plan(doc).characteristics == ()
    with pytest.raises(InputError, match="no characteristic 'R1'"):
        po.remove_characteristic(doc, "R1")


def test_unknown_face_changes_nothing(doc_with_part):
    doc, part = doc_with_part
    po.write_plan(doc, part, sample_plan())
    before = [o.Name for o in doc.Objects]
    bad = Plan("csv", "mm", (Characteristic("X", "flatness", ("Face12",), 0.0, None, 0.1),), ())
    with pytest.raises(InputError, match="Face1…Face7"):
        po.write_plan(doc, part, bad)
    with pytest.raises(InputError, match="Face12"):
        po.add_characteristic(doc, part, bad.characteristics[0])
    assert [o.Name for o in doc.Objects] == before
    assert len(po.read_plan(doc).characteristics) == 5


def test_document_without_plan(doc_with_part):
    doc, _ = doc_with_part
    assert po.read_plan(doc) is None
