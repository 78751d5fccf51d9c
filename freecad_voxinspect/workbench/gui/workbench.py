"""The VoxInspect workbench: toolbar and menu of the inspection commands, the preferences page, and a document
observer that gives results written headless their colours and view providers when a document is opened."""

from __future__ import annotations

import FreeCAD
import FreeCADGui as Gui

from freecad_voxinspect.workbench.gui.viewproviders import ICONS, icon


class VoxInspectWorkbench(Gui.Workbench):
    """Inspect moulded parts from laser scans inside the CAD document."""

    MenuText = "VoxInspect"
    ToolTip = "Inspect moulded parts from laser scans: segment, align, measure, decide, annotate"
    Icon = icon("VoxInspect")

    def Initialize(self):  # noqa: N802 (FreeCAD's names)
        from freecad_voxinspect.workbench.gui import commands

        commands.register()
        self.appendToolbar("VoxInspect", commands.toolbar())
        self.appendMenu("&VoxInspect", commands.menu())

    def Activated(self):  # noqa: N802
        pass

    def Deactivated(self):  # noqa: N802
        pass

    def GetClassName(self):  # noqa: N802
        return "Gui::PythonWorkbench"


class _RestoreObserver:
    """After a document is created or opened, attach view providers/colours to VoxInspect results in it."""

    def slotCreatedDocument(self, doc):  # noqa: N802 (FreeCAD's name)
        from PySide import QtCore

        name = doc.Name
        QtCore.QTimer.singleShot(0, lambda: _attach(name))


def _attach(name: str) -> None:
    from freecad_voxinspect.workbench.gui import viewproviders

    if name in FreeCAD.listDocuments():
        try:
            viewproviders.attach_view_providers(FreeCAD.getDocument(name))
        except Exception as exc:  # noqa: BLE001 (never break opening a document)
            FreeCAD.Console.PrintWarning(f"VoxInspect: could not restore result colours: {exc}\n")


_observer = None


def register_gui_hooks() -> None:
    """View hooks, icon path, preferences page and the restore observer (called once from InitGui.py)."""
    global _observer
    from freecad_voxinspect.workbench.gui import preferences, results_view, viewproviders

    viewproviders.register_hooks()  # what write_results / api.inspect add in the GUI (app/viewhooks.py)
    results_view.register_hooks()
    Gui.addIconPath(str(ICONS))
    Gui.addPreferencePage(preferences.PreferencesPage, "VoxInspect")
    if _observer is None:
        _observer = _RestoreObserver()
        FreeCAD.addDocumentObserver(_observer)
