"""``voxinspect pmi``: AP242 STEP → plan.json / protocol / QIF, a protocol validated against the CAD's faces,
an FCStd's plan group, and clear one-line errors (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from freecad_voxinspect.cli import main
from freecad_voxinspect.plan.ap242 import read_ap242
from freecad_voxinspect.plan.model import Plan
from freecad_voxinspect.plan.protocol import read_csv
from freecad_voxinspect.plan.qif import validate_qif

from conftest import NIST

REPO = Path(__file__).resolve().parents[1]
STEP = NIST / "nist_ctc_01_asme1_ap242-e1.stp"
NO_PMI = NIST / "nist_ftc_11_asme1_rb.stp"


def test_step_to_json_csv_qif(tmp_path, capsys):
    out, csv, qif = tmp_path / "plan.json", tmp_path / "plan.csv", tmp_path / "plan.qif"
    assert main(["pmi", str(STEP), "--out", str(out), "--csv", str(csv), "--qif", str(qif)]) == 0
    text = capsys.readouterr().out
    assert "14 characteristics (8 dimensions, 6 geometric tolerances), 3 datums; source AP242" in text
    assert "T1     position" in text and "datum A: Face98" in text
    data = json.loads(out.read_text())
    assert data["source"] == "AP242" and data["units"] == "mm"
    plan = Plan.from_json(out.read_text())
    assert plan == read_ap242(STEP)
    assert [c.id for c in read_csv(csv).characteristics] == [c.id for c in plan.characteristics]
    assert validate_qif(qif) == []  # the package's own XSD copy


def test_protocol_is_validated_against_the_cad(tmp_path, capsys):
    proto = tmp_path / "protocol.csv"
    proto.write_text("id,characteristic,features,nominal,lower,upper,datum\n"
                     "F1,flatness,Face98,0,,0.05,\nH1,diameter,Face91;Face90,35,-0.2,0,Face98\n")
    out = tmp_path / "plan.json"
    assert main(["pmi", str(STEP), "--plan", str(proto), "--out", str(out)]) == 0
    plan = Plan.read(out)
    assert plan.source == "csv" and [c.id for c in plan.characteristics] == ["F1", "H1"]
    assert "2 characteristics (1 dimensions, 1 geometric tolerances)" in capsys.readouterr().out
    proto.write_text("id,characteristic,features,nominal,lower,upper,datum\nF1,flatness,Face118,0,,0.05,\n")
    assert main(["pmi", str(STEP), "--plan", str(proto)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "row 2, column 'features'" in err and "Face1…Face117" in err


def test_no_semantic_pmi_exits_2(capsys):
    assert main(["pmi", str(NO_PMI)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"voxinspect pmi: error: no semantic PMI in {NO_PMI} (only graphical presentation / geometry)"


def test_bad_files_exit_2(tmp_path, capsys):
    fake = tmp_path / "fake.step"
    fake.write_text("hello\n")
    assert main(["pmi", str(fake)]) == 2
    assert "not a STEP file" in capsys.readouterr().err
    assert main(["pmi", str(tmp_path / "missing.stp")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["pmi", str(STEP), "--plan", str(tmp_path / "nothing.csv")]) == 2
    assert "no such plan file" in capsys.readouterr().err


@pytest.mark.freecad
def test_fcstd_plan_group(tmp_path, capsys):
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    import Part

    from freecad_voxinspect.workbench.app import plan_objects

    doc = FreeCAD.newDocument("cli_pmi")
    try:
        part = doc.addObject("Part::Feature", "Block")
        part.Shape = Part.makeBox(10, 10, 10)
        plan = read_csv_text(tmp_path, "id,characteristic,features,nominal,lower,upper,datum\n"
                                       "W,distance,Face1;Face2,10,-0.1,0.1,\nP,flatness,Face1,0,,0.02,\n")
        plan_objects.write_plan(doc, part, plan)
        fcstd = tmp_path / "block.FCStd"
        doc.saveAs(str(fcstd))
    finally:
        FreeCAD.closeDocument(doc.Name)
    out = tmp_path / "plan.json"
    assert main(["pmi", str(fcstd), "--out", str(out), "-q"]) == 0
    got = Plan.read(out)
    assert got.source == "fcstd" and got.characteristics == plan.characteristics
    assert capsys.readouterr().out == ""


def read_csv_text(tmp_path, text: str) -> Plan:
    p = tmp_path / "in.csv"
    p.write_text(text)
    return read_csv(p)


def test_console_entry_point_runs():
    out = subprocess.run([sys.executable, "-m", "freecad_voxinspect", "pmi", "--help"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--plan" in out.stdout and "--qif" in out.stdout
