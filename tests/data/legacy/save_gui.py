"""Run in the FreeCAD GUI of the OLD code (99be49b) to make legacy_results_plan_gui.FCStd: open the headless
legacy document (the old observer attaches the old view providers and colours) and save it, so its GuiDocument.xml
names ``freecad_voxinspect.freecad.viewproviders.*``. How it was run (old worktree in /tmp/old-vox)::

    PYTHONPATH=/tmp/old-vox python -m freecad_voxinspect.install --home HOME
    env -u PYTHONPATH HOME=HOME LEGACY_SRC=legacy_results_plan.FCStd LEGACY_DST=legacy_results_plan_gui.FCStd \
        xvfb-run -a freecad save_gui.py
"""
import os, json
import FreeCAD as App, FreeCADGui as Gui
from PySide import QtGui, QtCore
src, dst = os.environ["LEGACY_SRC"], os.environ["LEGACY_DST"]
def go():
    out = {}
    try:
        Gui.activateWorkbench("VoxInspectWorkbench")
        doc = App.openDocument(src)
        for _ in range(5):
            QtGui.QApplication.processEvents()
        from freecad_voxinspect.freecad import viewproviders
        viewproviders.attach_view_providers(doc)
        out["vp"] = sorted({f"{type(o.ViewObject.Proxy).__module__}.{type(o.ViewObject.Proxy).__name__}"
                            for o in doc.Objects if hasattr(o, "Proxy") and o.ViewObject and o.ViewObject.Proxy})
        doc.saveAs(dst)
        out["saved"] = True
    except Exception as exc:
        import traceback; out["error"] = traceback.format_exc()
    open(dst + ".json", "w").write(json.dumps(out))
    Gui.getMainWindow().close()
    App.closeDocument(doc.Name) if False else None
    QtCore.QTimer.singleShot(100, lambda: os._exit(0))
QtCore.QTimer.singleShot(500, go)
