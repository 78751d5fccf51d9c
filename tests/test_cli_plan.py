"""``voxinspect plan``: writes plan.json with every field of the contract, the DME program, the summary and
the predicted cloud; user errors are one line with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from freecad_voxinspect.cli import main

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def step_file(tmp_path_factory, part_shape):
    from freecad_voxinspect.workbench.app.parts import save_step

    return save_step(part_shape("din_rail_clip")[0], tmp_path_factory.mktemp("cad") / "clip.step")


def test_plan_writes_the_contract_json_and_program(step_file, tmp_path, capsys):
    out, dme, summary = tmp_path / "plan.json", tmp_path / "plan.dme", tmp_path / "plan.txt"
    rc = main(["plan", "--cad", str(step_file), "--cavities", "4", "--table", "500x360", "--out", str(out),
               "--program", str(dme), "--summary", str(summary), "--samples", "3000"])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert list(doc) == ["orientations", "layout", "passes", "coverage", "time_s"]
    for o in doc["orientations"]:
        assert set(o) == {"rank", "rotation", "stability", "visibility", "handling", "selected"}
        assert np.array(o["rotation"]).shape == (3, 3) and isinstance(o["selected"], bool)
    assert 1 <= len(doc["orientations"]) <= 7 and sum(o["selected"] for o in doc["orientations"]) == 3
    for p in doc["layout"]:
        assert set(p) == {"cavity", "orientation", "position", "footprint"}
        x0, y0, x1, y1 = p["footprint"]
        assert 0 <= x0 < x1 <= 500 and 0 <= y0 < y1 <= 360 and x0 < p["position"][0] < x1
    assert sorted({p["cavity"] for p in doc["layout"]}) == [1, 2, 3, 4]
    for p in doc["passes"]:
        assert set(p) == {"orientation", "start", "end", "direction", "gain"}
    assert doc["coverage"] > 0.95 and doc["time_s"] > 0
    lines = dme.read_text().splitlines()
    assert lines[0] == "00001 StartSession()" and lines[-1].endswith(" EndSession()")
    stdout = capsys.readouterr().out
    assert "Coverage:" in stdout and stdout == summary.read_text()


def test_plan_predicted_cloud_and_user_orientations(tmp_path, capsys):
    from freecad_voxinspect.cloud.io import read_cloud

    out, cloud = tmp_path / "plan.json", tmp_path / "predicted.ply"
    rc = main(["plan", "--cad", "builtin:gauge_block", "--cavities", "1", "--out", str(out), "--orientations",
               "1,3", "--predict", str(cloud), "--samples", "2000", "--quiet"])
    assert rc == 0 and capsys.readouterr().out == ""
    doc = json.loads(out.read_text())
    assert [o["rank"] for o in doc["orientations"] if o["selected"]] == [1, 3]
    assert {p["orientation"] for p in doc["passes"]} <= {1, 3}
    pts = read_cloud(cloud)
    assert len(pts) > 10000 and np.ptp(pts, axis=0) == pytest.approx([10.0, 25.0, 2.0], abs=0.05)


@pytest.mark.parametrize("args,message", [
    (["--cavities", "2", "--table", "500by360"], "--table"),
    (["--cavities", "0"], "cavities"),
    (["--cavities", "200"], "at most"),
    (["--cavities", "1", "--orientations", "1,x"], "--orientations"),
    (["--cavities", "1", "--orientations", "9"], "orientations"),
])
def test_user_errors_are_one_line_exit_2(tmp_path, capsys, args, message):
    rc = main(["plan", "--cad", "builtin:thin_box", "--out", str(tmp_path / "p.json"), "--quiet",
               "--samples", "1000"] + args)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1 and err.startswith("voxinspect plan: error:")
    assert not (tmp_path / "p.json").exists()


def test_missing_cad_file_names_it(tmp_path, capsys):
    rc = main(["plan", "--cad", str(tmp_path / "nope.step"), "--cavities", "1", "--out", str(tmp_path / "p.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.step" in err and "not found" in err


def test_entry_point_runs_as_a_process(tmp_path):
    out = tmp_path / "plan.json"
    proc = subprocess.run([sys.executable, "-m", "freecad_voxinspect", "plan", "--cad", "builtin:latching_lever",
                           "--cavities", "2", "--out", str(out), "--quiet", "--samples", "1500"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["coverage"] > 0.95
