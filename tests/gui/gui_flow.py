"""Run inside the real FreeCAD GUI (``xvfb-run freecad gui_flow.py``) by tests/gui/test_workbench_gui.py.

Reads the job (JSON, path in $VOXINSPECT_GUI_JOB), goes through the workbench's whole flow, and writes what it
saw to job["result"] after every step (so a crash still leaves evidence); pytest asserts on that file.
"""

import os
import sys
import time

from PySide import QtCore

sys.path.insert(0, os.path.dirname(__file__))  # flow.py and cases.py beside this script
import cases  # noqa: E402
from flow import JOB, OUT, run, step  # noqa: E402

S = {}  # state shared by the steps


def visible_width(form) -> int:
    """The width of the task view's scroll area that shows ``form`` (what the user sees of the panel)."""
    from PySide import QtGui

    w = form.parentWidget()
    while w is not None:
        if isinstance(w, QtGui.QScrollArea):
            return w.viewport().width()
        w = w.parentWidget()
    return form.width()


def pixel(img, x, y, r=3):
    """Mean RGB of a (2r+1)² patch of a QImage."""
    from PySide import QtGui

    acc, n = [0, 0, 0], 0
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            c = QtGui.QColor(img.pixel(int(x + dx), int(y + dy)))
            acc[0] += c.red()
            acc[1] += c.green()
            acc[2] += c.blue()
            n += 1
    return [v / n for v in acc]


@step
def workbench():
    import FreeCAD as App
    import FreeCADGui as Gui

    OUT["sys_path_has_repo"] = any(os.path.realpath(p) == JOB["repo"] for p in sys.path)
    OUT["workbenches"] = sorted(Gui.listWorkbenches())
    Gui.activateWorkbench("VoxInspectWorkbench")
    OUT["active_workbench"] = Gui.activeWorkbench().name() if hasattr(Gui.activeWorkbench(), "name") else \
        type(Gui.activeWorkbench()).__name__
    OUT["commands"] = sorted(c for c in Gui.listCommands() if c.startswith("VoxInspect_"))
    OUT["import_types"] = {ext: App.getImportType(ext) for ext in ("ply", "e57", "xyz", "pcd")}
    from freecad_voxinspect.workbench.gui import panels

    panels.QUIET = True
    toolbar = Gui.getMainWindow().findChild(__import__("PySide").QtGui.QToolBar, "VoxInspect")
    OUT["toolbar_actions"] = [a.text() for a in toolbar.actions()] if toolbar else []


@step
def synthetic_results():
    """The pin plate with a results dict of every verdict, written through the document write-back."""
    import FreeCAD as App
    import FreeCADGui as Gui

    from freecad_voxinspect.workbench.app import document

    doc = App.newDocument("PinPlate")
    doc.UndoMode = 1
    plate = doc.addObject("Part::Feature", "Plate")
    plate.Shape = cases.pin_plate()
    doc.recompute()
    S["doc"], S["plate"] = doc, plate
    before_colors = list(plate.ViewObject.DiffuseColor)
    objs = document.write_results(doc, plate, cases.synthetic_results(plate.Shape))
    faces = cases.plate_faces(plate.Shape)
    dc = plate.ViewObject.DiffuseColor
    OUT["plate"] = {
        "verdicts": [o.Verdict for o in objs],
        "face_colors": {k: list(dc[int(f[4:]) - 1][:3]) for k, f in faces.items()},
        "n_colors": len(dc), "n_faces": len(plate.Shape.Faces),
        "before_uniform": len(set(map(tuple, before_colors))) == 1,
        "result_icons": [o.ViewObject.Proxy.getIcon() for o in objs],
        "annotation_colors": [list(o.Annotation.ViewObject.TextColor[:3]) for o in objs],
        "annotation_texts": [o.Annotation.LabelText[0] for o in objs],
        "undo_count": doc.UndoCount,
    }


@step
def results_panel():
    import FreeCADGui as Gui
    from PySide import QtGui

    Gui.runCommand("VoxInspect_Inspect")
    QtGui.QApplication.processEvents()
    from freecad_voxinspect.workbench.gui.panels.inspect import InspectPanel

    dialog = Gui.Control.activeDialog()
    panel = S["inspect_panel"] = _find_panel(InspectPanel)
    table = panel.table
    headers = [table.horizontalHeaderItem(c).text() for c in range(table.columnCount())]
    ids = [table.item(r, 0).text() for r in range(table.rowCount())]
    table.sortItems(headers.index("value"), QtCore.Qt.DescendingOrder)
    sorted_ids = [table.item(r, 0).text() for r in range(table.rowCount())]
    row = sorted_ids.index("D1")
    table.selectRow(row)
    QtGui.QApplication.processEvents()
    sel = Gui.Selection.getSelectionEx()
    OUT["panel"] = {"dialog": bool(dialog), "headers": headers, "ids": ids, "sorted_by_value": sorted_ids,
                    "selected": [s for x in sel for s in x.SubElementNames], "selected_faces": table.selected_faces}
    Gui.Selection.clearSelection()
    # Two-way: a face picked in the 3D view selects its characteristics' rows.
    Gui.Selection.clearSelection()
    faces = cases.plate_faces(S["plate"].Shape)
    Gui.Selection.addSelection(S["plate"], faces["hole"])
    QtGui.QApplication.processEvents()
    OUT["panel"]["face_to_rows"] = sorted({table.item(i.row(), 0).text() for i in table.selectedItems()})
    Gui.Selection.clearSelection()
    # At FreeCAD's default task-panel width: the verdict column and the browse buttons are inside the panel.
    table.sortItems(0, QtCore.Qt.AscendingOrder)
    QtGui.QApplication.processEvents()
    form = panel.form
    vcol = headers.index("verdict")
    buttons = [b for b in form.findChildren(QtGui.QPushButton) if b.isVisible()]
    OUT["panel"]["width"] = {
        "form": form.width(), "visible": visible_width(form), "viewport": table.viewport().width(),
        "verdict_right": table.columnViewportPosition(vcol) + table.columnWidth(vcol),
        "buttons_right": max(b.mapTo(form, QtCore.QPoint(b.width(), 0)).x() for b in buttons),
        "units": table.item(0, headers.index("value")).text()}
    Gui.getMainWindow().grab().save(os.path.join(JOB["artifacts"], "inspect_panel.png"))
    # Undo removes the results: the open panel follows (no stale table whose rows do nothing).
    doc = S["doc"]
    doc.undo()
    refreshed = panel.refresh_if_changed()
    OUT["panel"]["after_undo"] = {"refreshed": refreshed, "rows": table.rowCount(), "summary": panel.summary.text()}
    doc.redo()
    panel.refresh_if_changed()
    OUT["panel"]["after_redo"] = {"rows": table.rowCount()}
    Gui.Control.closeDialog()


def _find_panel(cls):
    from freecad_voxinspect.workbench.gui import commands

    assert isinstance(commands.last_panel, cls), commands.last_panel
    return commands.last_panel


@step
def screenshot():
    import FreeCAD as App
    import FreeCADGui as Gui
    from PySide import QtGui

    view = Gui.ActiveDocument.ActiveView
    Gui.ActiveDocument.activeView().viewIsometric()
    for note in S["doc"].Objects:
        if note.TypeId == "App::Annotation":
            note.ViewObject.Visibility = False  # pixel check on the bare faces; annotations shown in shot 2
    Gui.SendMsgToActiveView("ViewFit")
    QtGui.QApplication.processEvents()
    w, h = view.getSize()
    path = os.path.join(JOB["artifacts"], "plate_faces.png")
    view.saveImage(path, w, h, "White")
    img = QtGui.QImage(path)
    d = view.getViewDirection()  # camera → scene
    side = App.Vector(-d.x, -d.y, 0)
    side.normalize()
    probes = {}
    for key, point in (("pin", App.Vector(8, 10, 7) + side * 2.0), ("top", App.Vector(26, 3, 4)),
                       ("hole", App.Vector(22, 10, 2.0) - side * 3.0)):
        x, y = view.getPointOnScreen(point)
        probes[key] = {"xy": [x, h - y], "rgb": pixel(img, x, h - y)}  # getPointOnScreen: y up
    OUT["screenshot"] = {"path": path, "size": [w, h], "probes": probes}
    for note in S["doc"].Objects:
        if note.TypeId == "App::Annotation":
            note.ViewObject.Visibility = True
    Gui.SendMsgToActiveView("ViewFit")
    QtGui.QApplication.processEvents()
    view.saveImage(os.path.join(JOB["artifacts"], "plate_annotated.png"), 1024, 768, "White")


@step
def drawing():
    from freecad_voxinspect.workbench.app import api

    pdf = os.path.join(JOB["artifacts"], "plate_drawing.pdf")
    svg = os.path.join(JOB["artifacts"], "plate_drawing.svg")
    page = api.export_drawing(S["doc"], pdf, svg)
    balloons = sorted((v for v in page.Views if v.TypeId == "TechDraw::DrawViewBalloon"),
                      key=lambda b: ["T ", "D1", "H1", "F1", "P1"].index(b.Text[:2]))
    OUT["drawing"] = {"pdf": pdf, "svg": svg, "pdf_size": os.path.getsize(pdf), "svg_size": os.path.getsize(svg),
                      "balloons": [b.Text for b in balloons],
                      "balloon_colors": [list(b.ViewObject.Color[:3]) for b in balloons],
                      "views": sorted(v.Label for v in page.Views if v.TypeId == "TechDraw::DrawViewPart")}
    pages = lambda: len([o for o in S["doc"].Objects if o.TypeId == "TechDraw::DrawPage"])  # noqa: E731
    api.export_drawing(S["doc"], pdf)  # rebuilding replaces the page of the same results
    OUT["drawing"]["pages_after_rebuild"] = pages()
    S["doc"].undo()
    S["doc"].undo()  # the drawing builds are their own transactions
    OUT["drawing"]["pages_after_undo"] = pages()


@step
def undo():
    from freecad_voxinspect.workbench.app import document

    doc, plate = S["doc"], S["plate"]
    n_before = len(doc.Objects)
    doc.undo()
    dc = plate.ViewObject.DiffuseColor
    OUT["undo"] = {"objects_before": n_before, "objects_after": len(doc.Objects),
                   "results_after": len([o for o in doc.Objects if document.is_result(o)]),
                   "colors_after": len(set(map(tuple, dc)))}
    doc.redo()
    OUT["undo"]["results_after_redo"] = len([o for o in doc.Objects if document.is_result(o)])
    OUT["undo"]["colors_after_redo"] = len(set(map(tuple, plate.ViewObject.DiffuseColor)))


@step
def headless_document():
    """A document written headless gets its face colours and view providers when opened in the GUI."""
    import FreeCAD as App
    from PySide import QtGui

    doc = App.openDocument(JOB["headless_fcstd"])
    QtGui.QApplication.processEvents()
    from freecad_voxinspect.workbench.app import document

    (group,) = document.result_groups(doc)
    nominal = group.Nominal
    dc = [list(c[:3]) for c in nominal.ViewObject.DiffuseColor]
    OUT["headless"] = {"colors_match": all(abs(a - b) < 1e-3 for c1, c2 in zip(dc, group.FaceColors)
                                           for a, b in zip(c1, c2[:3])) and len(dc) == len(group.FaceColors),
                       "n_colors": len(dc),
                       "proxies": [type(o.ViewObject.Proxy).__name__ for o in document.results_of(group)]}
    OUT["headless"]["group_proxy"] = type(group.ViewObject.Proxy).__name__
    App.closeDocument(doc.Name)



@step
def legacy_document():
    """Documents saved by the code before the shell moved (99be49b) open with their proxies restored by the old
    module paths: one saved headless (gets its view providers and colours on opening), one saved in the GUI (its
    view providers named ``freecad_voxinspect.freecad.viewproviders.*`` in GuiDocument.xml)."""
    import FreeCAD as App
    from PySide import QtGui

    from freecad_voxinspect.workbench.app import objects, plan_objects

    name = lambda p: f"{type(p).__module__}.{type(p).__name__}"  # noqa: E731
    OUT["legacy"] = {}
    for key in ("legacy_fcstd", "legacy_gui_fcstd"):
        doc = App.openDocument(JOB[key])
        (group,) = objects.result_groups(doc)
        mine = [group] + objects.results_of(group)
        restored = sorted({name(o.ViewObject.Proxy) for o in mine})  # before the observer's timer runs
        QtGui.QApplication.processEvents()
        OUT["legacy"][key] = {"proxies": sorted({name(o.Proxy) for o in doc.Objects if hasattr(o, "Proxy")}),
                              "view_proxies_restored": restored,
                              "view_proxies": sorted({name(o.ViewObject.Proxy) for o in mine}),
                              "verdicts": [o.Verdict for o in objects.results_of(group)],
                              "plan": [c.id for c in plan_objects.read_plan(doc).characteristics],
                              "colored": len(set(map(tuple, group.Nominal.ViewObject.DiffuseColor))) > 1}
        App.closeDocument(doc.Name)

@step
def import_scan():
    import FreeCAD as App

    from freecad_voxinspect.workbench.app import importer
    from freecad_voxinspect.workbench.gui.panels.import_scan import ImportScanPanel

    doc = App.newDocument("Lever")
    doc.UndoMode = 1
    S["lever_doc"] = doc
    panel = ImportScanPanel(JOB["scan_m"])
    check = panel.preview()
    OUT["units_m"] = {"units": check.units, "factor": check.factor, "message": check.message}
    panel = ImportScanPanel(JOB["scan"])
    panel.max_display.setValue(JOB["max_display"])
    ok = panel.accept()
    scan = panel.imported
    S["scan_obj"] = scan
    full = importer.scan_points(scan)
    OUT["scan"] = {"ok": ok, "PointCount": scan.PointCount, "DisplayedPoints": scan.DisplayedPoints,
                   "kernel_points": scan.Points.CountPoints, "full_points": len(full),
                   "type": scan.TypeId, "units_detected": panel._detected.units}


@step
def lever_inspection():
    """The real chain (align, measure, decide) on a virtual scan of the latching lever, D1 toleranced to reject."""
    import FreeCAD as App
    import FreeCADGui as Gui

    from freecad_voxinspect.workbench.app import api, document, parts

    doc = S["lever_doc"]
    lever = doc.addObject("Part::Feature", "Lever")
    lever.Shape = parts.build_part("latching_lever")[0]
    doc.recompute()
    S["lever"] = lever
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(lever)
    Gui.runCommand("VoxInspect_Inspect")  # through the panel: scan = the imported scan object, plan = the file
    from freecad_voxinspect.workbench.gui.panels.inspect import PLAN_FILE, InspectPanel

    panel = _find_panel(InspectPanel)
    panel.plan.setCurrentIndex(panel.plan.findText(PLAN_FILE))
    panel.plan_path.setText(JOB["plan"])
    scan_choice = panel.scan_input()
    panel.cavity.setText("cavity_7")
    objs = panel.run()
    rows, progress_value = panel.table.rowCount(), panel.progress.bar.value()
    report = panel.export_report(os.path.join(JOB["artifacts"], "lever_report.pdf"))
    from freecad_voxinspect.workbench.gui import results_view

    group = document.result_groups(doc, lever)[-1]
    mode = results_view.layers(group)
    boxes = {k: b.isChecked() for k, b in panel.layer_boxes.items()}
    panel.layer_boxes["colour map"].setChecked(True)  # the toggle in the panel drives the view
    panel.layer_boxes["faces"].setChecked(False)
    toggled = results_view.layers(group)
    Gui.ActiveDocument.activeView().viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    from freecad_voxinspect.workbench.gui import surface_map

    smap = surface_map.get(group)
    view = Gui.ActiveDocument.ActiveView
    vw, vh = view.getSize()
    map_path = os.path.join(JOB["artifacts"], "lever_surface_map.png")
    view.saveImage(map_path, vw, vh, "White")
    from PySide import QtGui as _QtGui

    img = _QtGui.QImage(map_path)
    d1 = next(o for o in objs if o.CharacteristicId == "D1")
    pin = lever.Shape.Faces[int(d1.FeatureNames[0][4:]) - 1]
    px, py = view.getPointOnScreen(pin.CenterOfMass)
    finite = [float(v) for v in smap.data["dev"] if v == v] if smap is not None else []
    OUT["surface_map"] = {
        "built": smap is not None, "visible": bool(smap and smap.visible),
        "vertices": len(smap.data["verts"]) if smap else 0, "scanned": len(finite),
        "median_abs": sorted(abs(v) for v in finite)[len(finite) // 2] if finite else None,
        "bar_pixel": pixel(img, 12 + 10 + 11, 12 + 24 + 20, r=2),  # top of the gradient: +limit (magenta)
        "pick": smap.pick(int(px), int(py)) if smap else None,
        "deviation_cloud_visible": any(o.ViewObject.Visibility for o in doc.Objects
                                       if o.TypeId == "Points::Feature" and o.Label.startswith("Deviation cloud")),
    }
    Gui.ActiveDocument.ActiveView.saveImage(os.path.join(JOB["artifacts"], "lever_deviation.png"), 1024, 768, "White")
    panel.layer_boxes["colour map"].setChecked(False)
    panel.layer_boxes["faces"].setChecked(True)
    # Callouts: one box per characteristic with a leader, no two overlapping, re-placed when the view turns.
    from PySide import QtGui

    from freecad_voxinspect.workbench.gui import callouts

    panel.layer_boxes["labels"].setChecked(True)
    Gui.ActiveDocument.activeView().viewIsometric()
    Gui.SendMsgToActiveView("ViewFit")
    QtGui.QApplication.processEvents()
    view = Gui.ActiveDocument.ActiveView
    w, h = view.getSize()
    view.saveImage(os.path.join(JOB["artifacts"], "lever_callouts.png"), w, h, "White")
    boxes_iso = dict(callouts.get(group).boxes)
    anchors_iso = callouts.get(group).anchors_on_screen()
    Gui.ActiveDocument.activeView().viewFront()
    Gui.SendMsgToActiveView("ViewFit")
    QtGui.QApplication.processEvents()
    from pivy import coin

    coin.SoDB.getSensorManager().processDelayQueue(True)  # the camera sensors fire (as when the GUI is idle)
    boxes_front = dict(callouts.get(group).boxes)
    view.saveImage(os.path.join(JOB["artifacts"], "lever_callouts_front.png"), w, h, "White")
    OUT["callouts"] = {"view": [w, h], "iso": boxes_iso, "front": boxes_front, "anchors_iso": anchors_iso,
                       "labels_layer": results_view.layers(group)["labels"]}
    panel.layer_boxes["labels"].setChecked(False)
    OUT["callouts"]["hidden"] = not callouts.get(group).visible
    Gui.ActiveDocument.activeView().viewIsometric()
    Gui.Control.closeDialog()
    dc = lever.ViewObject.DiffuseColor
    OUT["lever"] = {"scan_input": getattr(scan_choice, "Label", scan_choice), "table_rows": rows,
                    "progress": progress_value,
                    "verdicts": {o.CharacteristicId: o.Verdict for o in objs},
                    "values": {o.CharacteristicId: o.Value for o in objs},
                    "face_colors": {o.CharacteristicId: [list(dc[int(f[4:]) - 1][:3]) for f in o.FeatureNames]
                                    for o in objs},
                    "results_mode": mode, "layer_boxes": boxes, "toggled": toggled,
                    "group_name": group.ResultName,
                    "report": {k: os.path.getsize(v) for k, v in (report or {}).items()}}
    Gui.ActiveDocument.activeView().viewIsometric()
    scan = S["scan_obj"]
    scan.ViewObject.Visibility = False
    Gui.SendMsgToActiveView("ViewFit")
    view = Gui.ActiveDocument.ActiveView
    w, h = view.getSize()
    view.saveImage(os.path.join(JOB["artifacts"], "lever_results.png"), w, h, "White")
    from PySide import QtGui

    img = QtGui.QImage(os.path.join(JOB["artifacts"], "lever_results.png"))
    d1 = next(o for o in objs if o.CharacteristicId == "D1")
    face = lever.Shape.Faces[int(d1.FeatureNames[0][4:]) - 1]
    dirn = view.getViewDirection()
    side = App.Vector(-dirn.x, -dirn.y, 0)
    side.normalize()
    axis_point = face.Surface.Center if hasattr(face.Surface, "Center") else face.CenterOfMass
    probe = App.Vector(axis_point.x, axis_point.y, face.CenterOfMass.z) + side * (face.Surface.Radius * 0.6)
    x, y = view.getPointOnScreen(probe)
    OUT["lever_pin_pixel"] = pixel(img, x, h - y, r=1)  # getPointOnScreen: y up
    clouds = [o for o in doc.Objects if o.TypeId == "Points::Feature" and o.Label.startswith("Deviation cloud")]
    OUT["lever"]["deviation"] = {"clouds": len(clouds), "mode": clouds[0].ViewObject.DisplayMode if clouds else "",
                                 "limit": clouds[0].DeviationLimit if clouds else 0}
    api.export_drawing(doc, os.path.join(JOB["artifacts"], "lever_drawing.pdf"))


@step
def segment_panel():
    import FreeCAD as App

    from freecad_voxinspect.workbench.gui.panels.segment import SegmentPanel

    App.setActiveDocument(S["lever_doc"].Name)
    panel = SegmentPanel()
    panel.bins.setValue(24)  # a value of the user's: the histogram shows it, Inspect segments with it
    scan_visible_before = S["scan_obj"].ViewObject.Visibility
    S["scan_obj"].ViewObject.Visibility = True
    t0 = time.time()
    seg = panel.preview()
    OUT["segment_preview_s"] = round(time.time() - t0, 2)
    OUT["segment_scan_hidden_by_preview"] = not S["scan_obj"].ViewObject.Visibility
    S["scan_obj"].ViewObject.Visibility = scan_visible_before
    OUT["segment_timings"] = seg.timings
    import FreeCADGui as Gui

    for o in S["lever_doc"].Objects:
        if o.ViewObject is not None:
            o.ViewObject.Visibility = False
    view = panel._preview.view
    view.viewIsometric()
    view.fitAll()
    view.saveImage(os.path.join(JOB["artifacts"], "segment_preview.png"), 1024, 768, "White")
    OUT["segment"] = {"clusters": len(seg.clusters), "preview_node": panel._preview.node is not None,
                      "voxel_plot": not panel.voxel_plot.pixmap().isNull(),
                      "variance_plot": not panel.variance_plot.pixmap().isNull()}
    panel.accept()
    OUT["segment"]["group_children"] = len(panel.group.Group)
    from freecad_voxinspect.workbench.gui import panels as panels_mod

    OUT["segment"]["scan_choices"] = [o.Label for o in panels_mod.scan_objects(S["lever_doc"])]
    OUT["segment"]["preview_removed"] = panel._preview.node is None
    import colorsys

    from freecad_voxinspect.workbench.gui.panels.inspect import InspectPanel
    from freecad_voxinspect.workbench.gui.panels.segment import _verdict_like, palette, rebin

    OUT["segment"]["palette_verdict_like"] = sum(_verdict_like(colorsys.rgb_to_hsv(*c)[0]) for c in palette(40))
    thr = seg.threshold
    OUT["segment"]["variance_bins_shown"] = len(rebin(thr.counts, thr.edges, 24)[0])
    OUT["segment"]["variance_bins_computed"] = len(thr.counts)
    inspect_panel = InspectPanel()
    OUT["segment"]["inspect_uses"] = inspect_panel.segment_options(S["scan_obj"])
    Gui.Control.closeDialog()


@step
def plan_panel():
    import FreeCAD as App
    import FreeCADGui as Gui
    from PySide import QtGui

    from freecad_voxinspect.workbench.gui.panels.plan import PlanPanel, selected_faces, suggest_nominal
    from freecad_voxinspect.plan.model import CHARACTERISTICS, Characteristic

    doc = S["lever_doc"]
    App.setActiveDocument(doc.Name)
    Gui.Control.closeDialog()
    panel = PlanPanel()
    Gui.Control.showDialog(panel)
    QtGui.QApplication.processEvents()
    n = panel.import_file(JOB["plan"])
    pins = cases.find_faces(S["lever"].Shape, "Cylinder", 1.0)
    nominal = suggest_nominal(S["lever"].Shape, pins[:1], "diameter")
    panel.add(Characteristic("D3", "diameter", (pins[0],), nominal, -0.01, 0.01))
    rows = panel.table.rowCount()
    panel.delete("D3")
    OUT["plan"] = {"imported": n, "rows_after_add": rows, "rows_after_delete": panel.table.rowCount(),
                   "suggested_pin": nominal,
                   "features_cell": panel.table.item(0, 2).text(), "nominal_cell": panel.table.item(0, 3).text()}
    # A row click selects the characteristic's faces in the 3D view.
    ids = [panel.table.item(r, 0).text() for r in range(panel.table.rowCount())]
    panel.table.selectRow(ids.index("H1"))
    QtGui.QApplication.processEvents()
    OUT["plan"]["row_selection"] = sorted(s_ for x in Gui.Selection.getSelectionEx() for s_ in x.SubElementNames)
    # The editor lives in the panel: faces are picked in the 3D view while it is open.
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(S["lever"], pins[1])
    part, faces = selected_faces()
    editor = panel.open_editor()
    first = (editor.kind.currentText(), editor.nominal.value(), editor.lower.text(), editor.upper.text(),
             editor.nominal.suffix())
    editor.kind.setCurrentIndex(CHARACTERISTICS.index("radius"))
    ch = editor.characteristic()
    editor.kind.setCurrentIndex(CHARACTERISTICS.index("cylindricity"))
    geo = editor.characteristic()
    Gui.Selection.clearSelection()
    Gui.Selection.addSelection(S["lever"], pins[0])  # picked while the editor is open
    picked = editor.use_selection()
    editor.kind.setCurrentIndex(CHARACTERISTICS.index("diameter"))
    saved = panel.save_editor()
    OUT["plan"]["dialog"] = {"faces": faces, "first": first, "radius": [ch.characteristic, ch.nominal, ch.lower],
                             "geometric": [geo.characteristic, geo.nominal, geo.lower, geo.upper],
                             "picked": picked, "saved": [saved.id, list(saved.features)],
                             "rows_after_save": panel.table.rowCount(), "editor_closed": panel.editor is None,
                             "modal": bool(QtGui.QApplication.activeModalWidget())}
    Gui.Selection.clearSelection()
    # Cancel undoes everything the panel did: the import, the add and delete, the saved characteristic.
    changes = panel.changes()
    panel.reject()
    from freecad_voxinspect.workbench.app import plan_objects

    after = plan_objects.read_plan(doc)
    OUT["plan"]["cancel"] = {"changes": changes,
                             "rows_after_cancel": 0 if after is None else len(after.characteristics)}
    # OK keeps: import again and accept.
    panel = PlanPanel()
    panel.import_file(JOB["plan"])
    panel.accept()
    kept = plan_objects.read_plan(doc)
    OUT["plan"]["kept_after_ok"] = 0 if kept is None else len(kept.characteristics)


@step
def commands_and_preferences():
    """Every command opens its panel; the preferences page round-trips its settings."""
    import FreeCADGui as Gui
    from PySide import QtGui

    from freecad_voxinspect.workbench.app import settings as preferences
    from freecad_voxinspect.workbench.gui import commands
    from freecad_voxinspect.workbench.gui.preferences import PreferencesPage

    App = __import__("FreeCAD")
    App.setActiveDocument(S["lever_doc"].Name)
    opened, fits = {}, {}
    for name in ("VoxInspect_ImportScan", "VoxInspect_Plan", "VoxInspect_Segment", "VoxInspect_Inspect",
                 "VoxInspect_Drawing"):
        Gui.runCommand(name)
        QtGui.QApplication.processEvents()
        dialog = Gui.Control.activeDialog()
        opened[name] = bool(dialog)
        form = getattr(commands.last_panel, "form", None)
        if form is not None:  # at FreeCAD's default panel width every button is inside the panel
            QtGui.QApplication.processEvents()
            buttons = [b for b in form.findChildren(QtGui.QPushButton) if b.isVisible()]
            fits[name] = {"form": form.width(), "visible": visible_width(form),
                          "right": max((b.mapTo(form, QtCore.QPoint(b.width(), 0)).x() for b in buttons), default=0)}
            Gui.getMainWindow().grab().save(os.path.join(JOB["artifacts"], f"panel_{name[11:].lower()}.png"))
        Gui.Control.closeDialog()
        QtGui.QApplication.processEvents()
    page = PreferencesPage()
    page.voxels.setText("32x16x8")
    page.instrument.setValue(5.0)
    page._show("reject", (0.8, 0.0, 0.2))
    page.saveSettings()
    stored = preferences.settings()
    color = preferences.verdict_colors()["reject"]
    page2 = PreferencesPage()
    OUT["commands_opened"] = opened
    OUT["panel_fits"] = fits
    OUT["preferences_icon"] = not QtGui.QIcon(os.path.join(JOB["repo"], "resources", "icons",
                                                           "preferences-voxinspect.svg")).isNull()
    OUT["preferences"] = {"voxels": stored["voxels"], "instrument_u": stored["instrument_u"], "reject": list(color),
                          "reloaded_voxels": page2.voxels.text()}
    preferences.store_settings("auto", 0.01, 20, 0.0039)
    preferences.set_verdict_color("reject", preferences.DEFAULT_COLORS["reject"])


@step
def cancel():
    """Cancel in the middle of an inspection: nothing is written, the document is unchanged."""
    from freecad_voxinspect.workbench.app import api, document
    from freecad_voxinspect.workbench.gui.panels import ProgressBox

    doc, lever = S["lever_doc"], S["lever"]
    before = sorted(o.Name for o in doc.Objects)
    undo_before = doc.UndoCount
    box = ProgressBox()
    seen = []

    def work(progress):
        def spy(fraction, stage):
            seen.append(fraction)
            if fraction > 0.2:
                box.cancel.click()  # the user presses Cancel
            progress(fraction, stage)
        return api.inspect(doc, lever, JOB["scan"], JOB["plan"], name="cancelled", progress=spy)

    out = box.run(work)
    OUT["cancel"] = {"returned": out is None, "stage": box.stage.text(), "max_fraction": max(seen),
                     "unchanged": sorted(o.Name for o in doc.Objects) == before,
                     "undo_unchanged": doc.UndoCount == undo_before,
                     "groups": [g.ResultName for g in document.result_groups(doc)]}


run([workbench, synthetic_results, results_panel, screenshot, drawing, undo, headless_document,
     legacy_document, import_scan, lever_inspection, segment_panel, plan_panel, commands_and_preferences, cancel])
