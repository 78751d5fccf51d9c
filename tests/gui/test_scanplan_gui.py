"""The scan-planning task panel in the real FreeCAD GUI under Xvfb: the workbench installed into a scratch HOME
(``freecad_voxinspect.install --home``), scanplan_flow.py drives the panel on the latching lever and writes what
it saw to a JSON file; images (3D view with and without the passes, panel grabs) go to tests/artifacts/scanplan/."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from gui_harness import run_flow

pytestmark = pytest.mark.gui  # needs the FreeCAD GUI (Xvfb)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
ARTIFACTS = REPO / "tests" / "artifacts" / "scanplan"


@pytest.fixture(scope="module")
def gui(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scanplan_gui")
    out = run_flow("scanplan_flow.py", tmp, ARTIFACTS, 150)
    out["_tmp"] = str(tmp)
    return out


def _ok(out, step):
    assert step not in out["errors"], out["errors"][step]
    assert step in out["steps"]


def test_ran_to_the_end(gui):
    assert gui.get("done"), gui["errors"]
    assert gui["_rc"] == 0


def test_no_plotting_stack_in_the_gui_process(gui):
    # open3d's optional viewer (dash → plotly → narwhals) breaks isinstance(x, Sized) in the FreeCAD 1.x GUI
    assert gui["plotting_stack"] == []


def test_command_on_the_toolbar_opens_the_panel(gui):
    _ok(gui, "workbench")
    assert "VoxInspect_ScanPlan" in gui["commands"]
    assert "Scan plan…" in gui["toolbar_actions"]
    _ok(gui, "open_panel")
    o = gui["open"]
    assert o["dialog"] and o["part"] == "latching_lever" and o["url"] == "simulator"
    assert not o["buttons_enabled_before_plan"]


def test_plan_four_cavities(gui):
    _ok(gui, "plan_four_cavities")
    p = gui["plan"]
    assert p["cavities"] == 4 and len(p["order"]) == 3 and p["progress"] == 100
    assert p["passes"] == p["pass_objects"] > 0 and p["undo_added"] == 1
    assert p["coverage"] > 0.95 and p["layout_cavities"] == 4 and p["send_enabled"]
    rows = p["rows"]
    assert len(rows) >= 4 and [r["rank"] for r in rows] == sorted(r["rank"] for r in rows)
    assert sorted(r["rank"] for r in rows if r["checked"]) == sorted(p["order"])
    assert all(r["thumb"] and r["thumb"][0] > 40 for r in rows)  # a thumbnail per orientation
    assert all(r["stability"] and r["visibility"].endswith("%") and r["handling"] and r["score"] for r in rows)
    assert [r["text"] for r in rows if r["checked"]] == [f"{k} #{i}" for i, k in enumerate(p["order"], 1)]
    assert p["min_width"] <= 250  # fits FreeCAD's narrow combo view
    assert p["layout_items"] == 3 and p["layout_pixmap"][0] > 200
    assert "coverage" in p["info"]


def test_toggling_an_orientation_replans(gui):
    _ok(gui, "toggle_orientation")
    t = gui["toggle"]
    assert t["replan_enabled"]
    assert t["order"] == [r for r in t["before"] if r != t["dropped"]] + [t["added"]]
    assert t["group_order"] == t["order"] and t["groups"] == 1 and t["pass_objects"] == t["passes"]
    checked = sorted(r["rank"] for r in t["rows"] if r["checked"])
    assert checked == sorted(t["order"])


def test_exported_json_and_dme(gui):
    _ok(gui, "export")
    e = gui["export"]
    data = json.loads(Path(e["json"]).read_text())
    assert sorted(o["rank"] for o in data["orientations"] if o["selected"]) == sorted(e["order"])
    assert {p["orientation"] for p in data["passes"]} == set(e["order"])
    assert len(data["layout"]) == 4 * len(e["order"])
    dme = Path(e["program"]).read_text().splitlines()
    assert dme[0] == "00001 StartSession()" and dme[-1].endswith("EndSession()")
    assert sum("ScannerOn()" in line for line in dme) == len(data["passes"])
    assert "Coverage:" in Path(e["summary"]).read_text() and "wrote" in e["status"]


def test_send_to_the_simulator(gui):
    _ok(gui, "send_to_simulator")
    s = gui["send"]
    assert s["state"]["status"] == "complete" and s["state"]["completed"] == s["commands"]
    assert s["executed_equals_program"] and s["executed"] == s["commands"]
    assert s["scanned_sweeps"] == s["program_sweeps"] > 0  # the simulator saw every sweep with the laser on
    assert s["sessions_seen"] == s["order"][1:]  # the operator is asked to turn the samples between sessions
    assert "complete" in s["status"] and s["progress"] == 100


def test_stop_and_resume(gui):
    _ok(gui, "stop_and_resume")
    r = gui["resume"]
    st = r["stopped"]
    assert st["status"] == "stopped" and 75 <= st["completed"] < st["total"], st  # Stop pressed after 80 commands
    assert 0 < st["resume_at"] <= st["completed"] and r["stage"].startswith("cancelled")
    assert r["start_tag_after_stop"] == st["resume_at"] + 1 and r["button_after_stop"].startswith("Resume at tag")
    assert r["resumed"]["status"] == "complete" and r["resumed"]["start"] == st["resume_at"]
    assert r["tail_ok"] and r["head_ok"] and r["start_tag_after_resume"] == 1
    e = r["error"]
    assert e["status"] == "error" and 0 < e["resume_at"] < 60 and "resume at tag" in r["status_after_error"]
    assert r["after_error"]["status"] == "complete" and r["error_tail_ok"] and r["connections"] == 2


def test_predicted_scan(gui):
    _ok(gui, "predict")
    p = gui["predict"]
    assert p["type"] == "Points::Feature" and p["points"] > 20_000 and p["in_group"]
    assert p["coverage"] >= 0.95 and "predicted coverage" in p["label"]


def test_screenshots_show_the_passes(gui):
    _ok(gui, "screenshots")
    s = gui["screenshots"]
    assert Path(s["with"]).exists() and Path(s["without"]).exists()
    assert all(Path(p).stat().st_size > 5_000 for p in s["grabs"].values())
    # the coloured laser sheets add many saturated pixels to the (grey-on-white) part picture
    assert s["saturated_with"] > 3 * max(s["saturated_without"], 100), s


def test_undo_and_close(gui):
    _ok(gui, "undo_in_gui")
    u = gui["undo"]
    assert u["predicted_removed"] and u["groups"] == 1 and u["order"] == gui["toggle"]["before"]
    _ok(gui, "close_panel")
    assert not gui["closed"]["dialog"] and gui["closed"]["simulator_stopped"]
