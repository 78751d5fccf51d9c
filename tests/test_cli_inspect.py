"""``voxinspect inspect`` end to end as a user runs it: STEP + protocol + scan file → results.json / CSV."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from freecad_voxinspect.cloud.io import write_cloud

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

PROTOCOL = """id,characteristic,features,nominal,lower,upper,datum
PIN,diameter,Face7,2.0,-0.02,0.02,
T,distance,Face3;Face5,2.0,-0.02,0.02,
FL,flatness,Face5,0,,0.01,
GHOST,flatness,Face42,0,,0.01,
"""


def test_inspect_cli_writes_the_contract(tmp_path, part_shape, part_scan):
    from freecad_voxinspect.workbench.app.parts import save_step

    step = save_step(part_shape("latching_lever")[0], tmp_path / "lever.step")
    scan = part_scan("latching_lever", spacing=0.1, seed=41)
    write_cloud(tmp_path / "scan.ply", scan.points)
    (tmp_path / "plan.csv").write_text(PROTOCOL)
    out, table = tmp_path / "out" / "results.json", tmp_path / "results.csv"
    proc = subprocess.run([sys.executable, "-m", "freecad_voxinspect", "inspect", "--cad", str(step),
                           "--scan", str(tmp_path / "scan.ply"), "--plan", str(tmp_path / "plan.csv"),
                           "--out", str(out), "--csv", str(table), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    from freecad_voxinspect.results import InspectionResult

    assert InspectionResult.from_json(out.read_text()).dumps() == out.read_text()  # typed results: byte for byte
    assert {"part", "scan", "points", "alignment", "clusters", "characteristics", "timings"} <= set(doc)
    assert np.asarray(doc["alignment"]["matrix"]).shape == (4, 4) and doc["alignment"]["rms"] < 0.01
    assert all("face" in c for c in doc["clusters"])
    chars = {c["id"]: c for c in doc["characteristics"]}
    for c in chars.values():
        assert {"id", "characteristic", "features", "nominal", "lower", "upper", "value", "uncertainty",
                "verdict", "reason", "methods", "points_used"} <= set(c)
    assert chars["PIN"]["verdict"] == "accept" and abs(chars["PIN"]["value"] - 2.0) < 0.003
    assert set(chars["T"]["methods"]) >= {"least_squares", "gauge", "min_max", "p10_90"}
    assert "minimum_zone" in chars["FL"]["methods"]
    assert chars["GHOST"]["verdict"] == "not measured" and "Face42" in chars["GHOST"]["reason"]
    assert "Face42" in proc.stderr  # reported, not silent
    rows = list(csv.DictReader(table.open()))
    assert [r["id"] for r in rows] == ["PIN", "T", "FL", "GHOST"] and rows[0]["verdict"] == "accept"


def test_inspect_cli_bad_scan_is_one_line(tmp_path, part_shape):
    from freecad_voxinspect.workbench.app.parts import save_step

    step = save_step(part_shape("gauge_block")[0], tmp_path / "block.step")
    (tmp_path / "empty.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                        "property float y\nproperty float z\nend_header\n")
    cmd = [sys.executable, "-m", "freecad_voxinspect", "inspect", "--cad", str(step),
           "--scan", str(tmp_path / "empty.ply"), "--out", str(tmp_path / "r.json"), "--quiet"]
    # no --plan and a STEP without PMI: said plainly, before any work
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "no semantic PMI" in proc.stderr and "Traceback" not in proc.stderr
    (tmp_path / "plan.csv").write_text("id,characteristic,features,nominal,lower,upper,datum\n"
                                       "T,distance,Face5;Face6,2.0,-0.01,0.01,\n")
    proc = subprocess.run(cmd + ["--plan", str(tmp_path / "plan.csv")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "empty.ply" in proc.stderr and "Traceback" not in proc.stderr
