"""Run inside the real FreeCAD GUI (``xvfb-run freecad scanplan_flow.py``) by tests/gui/test_scanplan_gui.py.

Drives the scan-planning task panel on the latching lever: activate the workbench, open the panel from its
command, plan 4 cavities, toggle an orientation and re-plan, export JSON + DME + summary, send to the local
simulator (dry run), Stop in the middle and resume, resume after an injected machine error, predict the scan,
take a screenshot of the 3D view with the passes (and one without them) and grab the panel. What it saw goes
to job["result"] (JSON, written after every step) and the images to job["artifacts"].
"""

import os
import sys
import time

from PySide import QtCore

sys.path.insert(0, os.path.dirname(__file__))  # flow.py beside this script
from flow import JOB, OUT, run, step  # noqa: E402

S = {}  # state shared by the steps


def _process(ms=50):
    from PySide import QtGui

    end = time.time() + ms / 1000.0
    while time.time() < end:
        QtGui.QApplication.processEvents()
        time.sleep(0.005)


def _table_state(panel):
    t = panel.orient_table
    rows = []
    for r in range(t.rowCount()):
        thumb = t.cellWidget(r, 1)
        pix = thumb.pixmap() if thumb is not None else None
        rows.append({"rank": int(t.item(r, 0).data(QtCore.Qt.UserRole)),
                     "checked": t.item(r, 0).checkState() == QtCore.Qt.Checked, "text": t.item(r, 0).text(),
                     "stability": t.item(r, 2).text(), "visibility": t.item(r, 3).text(),
                     "handling": t.item(r, 4).text(), "score": t.item(r, 5).text(),
                     "thumb": [pix.width(), pix.height()] if pix is not None and not pix.isNull() else None})
    return rows


@step
def workbench():
    import FreeCADGui as Gui
    from PySide import QtGui

    Gui.activateWorkbench("VoxInspectWorkbench")
    from freecad_voxinspect.workbench.gui import panels

    panels.QUIET = True
    OUT["commands"] = sorted(c for c in Gui.listCommands() if c.startswith("VoxInspect_"))
    toolbar = Gui.getMainWindow().findChild(QtGui.QToolBar, "VoxInspect")
    OUT["toolbar_actions"] = [a.text() for a in toolbar.actions()] if toolbar else []


@step
def open_panel():
    import FreeCAD as App
    import FreeCADGui as Gui
    from PySide import QtGui

    from freecad_voxinspect.workbench.gui import commands
    from freecad_voxinspect.workbench.app.parts import build_part
    from freecad_voxinspect.workbench.gui.scanplan_panel import ScanPlanPanel

    doc = App.newDocument("ScanPlanLever")
    doc.UndoMode = 1
    lever = doc.addObject("Part::Feature", "Lever")
    lever.Label = "latching_lever"
    lever.Shape = build_part("latching_lever")[0]
    doc.recompute()
    Gui.Selection.addSelection(lever)
    Gui.runCommand("VoxInspect_ScanPlan")
    QtGui.QApplication.processEvents()
    panel = commands.last_panel
    assert isinstance(panel, ScanPlanPanel), panel
    S.update(doc=doc, lever=lever, panel=panel)
    Gui.Selection.clearSelection()
    OUT["open"] = {"dialog": bool(Gui.Control.activeDialog()), "part": panel.part_obj.Label,
                   "buttons_enabled_before_plan": panel.send_button.isEnabled(), "url": panel.url.text()}


@step
def plan_four_cavities():
    from freecad_voxinspect.workbench.app import scanplan_doc

    panel, doc = S["panel"], S["doc"]
    undo0 = doc.UndoCount
    panel.cavities.setValue(4)
    t0 = time.time()
    panel.plan_button.click()
    plan = panel.plan
    seconds = round(time.time() - t0, 2)
    assert plan is not None, panel.progress.stage.text()
    group = scanplan_doc.plan_groups(doc, S["lever"])[0]
    first = [p for p in plan.layout if p.orientation == plan.order[0]]
    OUT["plan"] = {"seconds": seconds, "planning_s": plan.planning_s, "order": list(plan.order),
                   "cavities": plan.cavities, "passes": len(plan.passes),
                   "pass_objects": len(scanplan_doc.passes_of(group)), "coverage": plan.coverage,
                   "undo_added": doc.UndoCount - undo0, "progress": panel.progress.bar.value(),
                   "rows": _table_state(panel), "layout_items": panel.layout_combo.count(),
                   "layout_pixmap": [panel.layout_view.pixmap().width(), panel.layout_view.pixmap().height()],
                   "info": panel.info.text(), "min_width": panel.form.minimumSizeHint().width(),
                   "layout_cavities": len(first), "send_enabled": panel.send_button.isEnabled()}


@step
def toggle_orientation():
    from freecad_voxinspect.workbench.app import scanplan_doc

    panel, doc = S["panel"], S["doc"]
    first = list(panel.plan.order)
    dropped = first[-1]
    added = next(r["rank"] for r in _table_state(panel) if not r["checked"])
    panel.set_checked(dropped, False)
    panel.set_checked(added, True)
    enabled = panel.replan_button.isEnabled()
    panel.replan_button.click()
    plan = panel.plan
    groups = scanplan_doc.plan_groups(doc, S["lever"])
    OUT["toggle"] = {"before": first, "dropped": dropped, "added": added, "replan_enabled": enabled,
                     "order": list(plan.order), "rows": _table_state(panel), "groups": len(groups),
                     "group_order": list(groups[0].Order), "pass_objects": len(scanplan_doc.passes_of(groups[0])),
                     "passes": len(plan.passes), "coverage": plan.coverage}


@step
def export():
    panel = S["panel"]
    d = JOB["tmp"]
    paths = {"json": panel.export_json(os.path.join(d, "lever_plan.json")),
             "program": panel.export_program(os.path.join(d, "lever_plan.dme")),
             "summary": panel.export_summary(os.path.join(d, "lever_plan.txt"))}
    OUT["export"] = {k: str(v) for k, v in paths.items()}
    OUT["export"]["status"] = panel.export_status.text()
    OUT["export"]["order"] = list(panel.plan.order)


@step
def send_to_simulator():
    panel = S["panel"]
    panel.url.setText("simulator")
    t0 = time.time()
    panel.send_button.click()
    seconds = round(time.time() - t0, 2)
    program = panel._program()
    sim = panel.simulator
    OUT["send"] = {"state": dict(panel.link_state), "status": panel.link_status.text(),
                   "executed_equals_program": sim is not None and sim.executed == list(program.commands),
                   "executed": len(sim.executed) if sim else 0, "commands": len(program.commands),
                   "scanned_sweeps": len(sim.scanned) if sim else 0,
                   "program_sweeps": sum(len(p.sweeps) for p in panel.plan.passes),
                   "sessions_seen": list(panel.sessions_seen), "order": list(panel.plan.order),
                   "progress": panel.progress.bar.value(), "seconds": seconds}


@step
def stop_and_resume():
    from freecad_voxinspect.scanplan import DmeSimulator

    panel = S["panel"]
    program = panel._program()
    out = {}
    with DmeSimulator(delay=0.004) as sim:
        panel.url.setText(sim.url)
        watch = QtCore.QTimer()  # the user presses Stop once 80 commands ran
        watch.setInterval(5)
        watch.timeout.connect(lambda: len(sim.executed) >= 80 and (watch.stop(), panel.progress.cancel.click()))
        watch.start()
        t0 = time.time()
        panel.send_button.click()
        out["seconds_to_stop"] = round(time.time() - t0, 2)
        watch.stop()
        out["stopped"] = dict(panel.link_state)
        out["stage"] = panel.progress.stage.text()
        out["start_tag_after_stop"] = panel.start_tag.value()
        out["button_after_stop"] = panel.send_button.text()
        out["executed_at_stop"] = len(sim.executed)
        panel.send_button.click()  # Resume
        out["resumed"] = dict(panel.link_state)
        resume = out["stopped"].get("resume_at", 0)
        tail = len(program.commands) - resume
        out["tail_ok"] = sim.executed[-tail:] == list(program.commands[resume:])
        out["head_ok"] = sim.executed[:out["stopped"].get("completed", 0)] == \
            list(program.commands[:out["stopped"].get("completed", 0)])
        out["start_tag_after_resume"] = panel.start_tag.value()
    with DmeSimulator(error_at=60) as sim:
        panel.url.setText(sim.url)
        panel.send_button.click()
        out["error"] = dict(panel.link_state)
        out["status_after_error"] = panel.link_status.text()
        panel.send_button.click()
        out["after_error"] = dict(panel.link_state)
        resume = out["error"].get("resume_at", 0)
        tail = len(program.commands) - resume
        out["error_tail_ok"] = sim.executed[-tail:] == list(program.commands[resume:])
        out["connections"] = sim.connections
    panel.url.setText("simulator")
    OUT["resume"] = out


@step
def predict():
    panel = S["panel"]
    panel.tabs.setCurrentIndex(2)
    panel.predict_button.click()
    obj = panel.predicted
    OUT["predict"] = {"label": panel.coverage.text(), "points": obj.PointCount if obj else 0,
                      "type": obj.TypeId if obj else None, "coverage": obj.PredictedCoverage if obj else 0.0,
                      "in_group": bool(obj and obj in panel.group.Group)}
    if obj is not None:
        obj.ViewObject.Visibility = False  # the screenshot shows the passes on the part


def _saturated(path):
    from PySide import QtGui

    img = QtGui.QImage(path)
    count = 0
    for y in range(0, img.height(), 2):
        for x in range(0, img.width(), 2):
            c = QtGui.QColor(img.pixel(x, y))
            r, g, b = c.red(), c.green(), c.blue()
            if max(r, g, b) - min(r, g, b) > 60:
                count += 1
    return count


@step
def screenshots():
    import FreeCADGui as Gui

    panel, art = S["panel"], JOB["artifacts"]
    view = Gui.ActiveDocument.ActiveView
    view.viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    _process(200)
    with_passes = os.path.join(art, "scanplan_3d.png")
    view.saveImage(with_passes, 1024, 768, "White")
    group = panel.group
    group.ViewObject.Visibility = False
    for sub in group.Group:
        sub.ViewObject.Visibility = False
        for obj in getattr(sub, "Group", []):
            obj.ViewObject.Visibility = False
    _process(100)
    without = os.path.join(art, "scanplan_3d_without_passes.png")
    view.saveImage(without, 1024, 768, "White")
    for sub in group.Group:
        sub.ViewObject.Visibility = sub != panel.predicted
        for obj in getattr(sub, "Group", []):
            obj.ViewObject.Visibility = True
    group.ViewObject.Visibility = True
    from PySide import QtGui

    mw = Gui.getMainWindow()
    dock = next((d for d in mw.findChildren(QtGui.QDockWidget) if d.objectName() in ("Combo View", "ComboView")), None)
    narrow = panel.form.width()
    if dock is not None and hasattr(mw, "resizeDocks"):
        mw.resizeDocks([dock], [460], QtCore.Qt.Horizontal)  # as a user widens the combo view
        _process(150)
    grabs = {}
    for index, name in ((0, "orientations"), (1, "layout"), (3, "machine")):
        panel.tabs.setCurrentIndex(index)
        _process(100)
        path = os.path.join(art, f"scanplan_panel_{name}.png")
        panel.form.grab().save(path)
        grabs[name] = path
    panel.tabs.setCurrentIndex(0)
    _process(100)
    Gui.getMainWindow().grab().save(os.path.join(art, "scanplan_window.png"))
    OUT["screenshots"] = {"panel_width": [narrow, panel.form.width()], "with": with_passes, "without": without,
                          "grabs": grabs, "saturated_with": _saturated(with_passes),
                          "saturated_without": _saturated(without)}


@step
def undo_in_gui():
    from freecad_voxinspect.workbench.app import scanplan_doc

    doc, panel = S["doc"], S["panel"]
    name = panel.predicted.Name
    doc.undo()  # the predicted scan
    after_predict = doc.getObject(name) is None
    doc.undo()  # the re-plan: back to the first plan
    groups = scanplan_doc.plan_groups(doc, S["lever"])
    OUT["undo"] = {"predicted_removed": after_predict, "groups": len(groups),
                   "order": list(groups[0].Order) if groups else None}


@step
def close_panel():
    import FreeCADGui as Gui

    panel = S["panel"]
    panel.reject()  # the panel's Close button
    OUT["closed"] = {"dialog": bool(Gui.Control.activeDialog()),
                     "simulator_stopped": panel.simulator is not None and not panel.simulator._thread.is_alive()}


run([workbench, open_panel, plan_four_cavities, toggle_orientation, export, send_to_simulator,
     stop_and_resume, predict, screenshots, undo_in_gui, close_panel])
