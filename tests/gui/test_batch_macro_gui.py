"""The cavity-comparison macro in the real FreeCAD GUI under Xvfb (workbench installed into a scratch HOME).

A small driver (written here) runs VoxInspect_CavityCompare.FCMacro as __main__ with its arguments in
VOXINSPECT_BATCH_JSON (the GUI path without dialogs): 2 cavities + a broken scan, 2 worker processes started
from inside FreeCAD. The driver records the document's result groups and the drawing; the drawing of the worst
cavity is turned into PNG (tests/artifacts/gui_batch/) and must show a red (rejected) annotation.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import xvfb_run

pytestmark = pytest.mark.gui  # needs the FreeCAD GUI (Xvfb)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
MACRO = REPO / "resources" / "macros" / "VoxInspect_CavityCompare.FCMacro"
ARTIFACTS = REPO / "tests" / "artifacts" / "gui_batch"

DRIVER = r'''
import json, os, traceback
from PySide import QtCore

OUT = {}

def main():
    import FreeCAD as App
    import FreeCADGui as Gui
    job = json.load(open(os.environ["VOXINSPECT_BATCH_JSON"]))
    try:
        ns = {"__name__": "__main__", "__file__": os.environ["VOXINSPECT_MACRO"]}
        exec(compile(open(ns["__file__"]).read(), ns["__file__"], "exec"), ns)
        result, fcstd, drawing, doc = ns["VOXINSPECT_BATCH"]
        from freecad_voxinspect.workbench.app import document
        groups = document.result_groups(doc)
        OUT.update(gui=bool(App.GuiUp), groups=[g.ResultName for g in groups], worst=result.summary.worst_cavity,
                   failed=list(result.failed), drawing=drawing, fcstd=fcstd,
                   verdicts={g.ResultName: {r.CharacteristicId: r.Verdict for r in document.results_of(g)}
                             for g in groups})
    except Exception:
        OUT["error"] = traceback.format_exc()
    finally:
        json.dump(OUT, open(job["out"] + ".result.json", "w"), indent=1, default=str)
        for name in list(App.listDocuments()):
            App.closeDocument(name)
        QtCore.QTimer.singleShot(0, Gui.getMainWindow().close)
        QtCore.QTimer.singleShot(5000, lambda: os._exit(3))

QtCore.QTimer.singleShot(0, main)
'''


def _cases():
    spec = importlib.util.spec_from_file_location("vx_batch_cases", REPO / "tests" / "test_batch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cavity_compare_macro_in_the_gui(tmp_path):
    import matplotlib.image as mpimg

    cases = _cases()
    data = cases.make_cavity_set(tmp_path / "set", cavities=["cavity_1", "cavity_4"])
    (tmp_path / "set" / "cavity_9.ply").write_text("not a cloud\n")
    home = tmp_path / "home"
    subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(home)], check=True, cwd=REPO,
                   capture_output=True)
    out = tmp_path / "out"
    job = {"cad": str(data["cad"]), "plan": str(data["plan"]), "scans": str(tmp_path / "set" / "cavity_*.ply"),
           "out": str(out), "workers": 2, "mould": "M-204", "note": "GUI run", "date": "2024-05-04T10:00:00"}
    (tmp_path / "job.json").write_text(json.dumps(job))
    (tmp_path / "driver.py").write_text(DRIVER)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "QT_QPA_PLATFORM")}
    env.update(HOME=str(home), QTWEBENGINE_DISABLE_SANDBOX="1", VOXINSPECT_BATCH_JSON=str(tmp_path / "job.json"),
               VOXINSPECT_MACRO=str(MACRO))
    proc = subprocess.run(["timeout", "240", *xvfb_run(), "freecad",
                           str(tmp_path / "driver.py")], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=260)
    result_file = Path(str(out) + ".result.json")
    assert result_file.exists(), f"rc {proc.returncode}: {proc.stdout[-2000:]} {proc.stderr[-2000:]}"
    res = json.loads(result_file.read_text())
    assert "error" not in res, res["error"]
    assert res["gui"] is True
    assert res["groups"] == ["cavity_1", "cavity_4"]  # one result group per inspected cavity
    assert res["failed"] == ["cavity_9"]
    assert res["verdicts"]["cavity_4"]["D1"] == "reject" and res["verdicts"]["cavity_1"]["D1"] == "accept"
    assert res["worst"] == "cavity_4"
    drawing = Path(res["drawing"])
    assert drawing.name == "drawing_cavity_4.pdf" and drawing.is_file()
    assert drawing.with_suffix(".svg").is_file() and Path(res["fcstd"]).is_file()
    assert {"summary.csv", "report.pdf", "report.html", "results.qif", "voxinspect.sqlite"} <= {
        p.name for p in out.iterdir()}
    if ARTIFACTS.exists():
        shutil.rmtree(ARTIFACTS)
    ARTIFACTS.mkdir(parents=True)
    subprocess.run(["pdftoppm", "-png", "-r", "60", "-singlefile", str(drawing), str(ARTIFACTS / "drawing_cavity_4")],
                   check=True, timeout=60)
    img = mpimg.imread(ARTIFACTS / "drawing_cavity_4.png")[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert int(np.sum((r > 0.5) & (r > 2 * g) & (r > 2 * b))) > 20  # the rejected pin's annotation is red
