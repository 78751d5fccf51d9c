"""The workbench commands (toolbar + menu): each opens its task panel or dialog; the work itself is in the panels,
``api``, ``document`` and ``drawing`` so scripts and tests call the same functions.

Other modules can contribute commands: ``EXTENSIONS`` names modules exposing ``COMMAND_NAME`` and ``Command``
(e.g. the scan-planning panel); they are added to the toolbar when importable.
"""

from __future__ import annotations

import importlib

import FreeCAD
import FreeCADGui as Gui

from freecad_voxinspect.workbench.gui.viewproviders import icon

EXTENSIONS = ("freecad_voxinspect.workbench.gui.scanplan_panel",)


last_panel = None  # the task panel the last command opened (for macros and tests)


def _show(panel) -> object:
    global last_panel
    if Gui.Control.activeDialog():
        Gui.Control.closeDialog()
    Gui.Control.showDialog(panel)
    last_panel = panel
    return panel


class _Command:
    name = ""
    menu = ""
    tooltip = ""
    icon_name = ""
    needs_document = True

    def GetResources(self):  # noqa: N802 (FreeCAD's names)
        return {"Pixmap": icon(self.icon_name), "MenuText": self.menu, "ToolTip": self.tooltip}

    def IsActive(self):  # noqa: N802
        return (FreeCAD.ActiveDocument is not None) or not self.needs_document


class LoadPart(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_LoadPart", "Load part (STEP/FCStd)…", "LoadPart", False
    tooltip = "Load the part to inspect; a STEP's AP242 PMI becomes the default inspection plan"

    def Activated(self):  # noqa: N802
        from PySide import QtGui

        from freecad_voxinspect.workbench.app import api
        from freecad_voxinspect.workbench.gui import panels

        path, _ = QtGui.QFileDialog.getOpenFileName(Gui.getMainWindow(), "Part", "",
                                                    "CAD (*.step *.stp *.FCStd *.brep *.iges *.igs)")
        if path:
            try:
                api.load_part(panels.active_document(create=True), path)
                Gui.SendMsgToActiveView("ViewFit")
            except Exception as exc:  # noqa: BLE001 (shown to the user)
                panels.show_error("Load part", exc)


class ImportScan(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_ImportScan", "Import scan…", "ImportScan", False
    tooltip = "Import a laser scan (PLY, PCD, XYZ, ASC, PTS, E57) with a units check; big clouds drawn decimated"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.import_scan import ImportScanPanel

        return _show(ImportScanPanel())


class InspectionPlan(_Command):
    name, menu, icon_name = "VoxInspect_Plan", "Inspection plan…", "Plan"
    tooltip = "The characteristics to measure: PMI from STEP, protocol CSV/XLSX, add/edit/delete"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.plan import PlanPanel

        return _show(PlanPanel())


class AddCharacteristic(_Command):
    name, menu, icon_name = "VoxInspect_AddCharacteristic", "Add characteristic", "AddCharacteristic"
    tooltip = "Add a characteristic on the selected faces (type, nominal from the geometry, limits, datum)"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.plan import add_characteristic_from_selection

        panel = add_characteristic_from_selection()
        return _show(panel) if panel is not None else None

    def IsActive(self):  # noqa: N802
        return bool(Gui.Selection.getSelectionEx())


class Segment(_Command):
    name, menu, icon_name = "VoxInspect_Segment", "Segment scan…", "Segment"
    tooltip = "Voxel segmentation into planes and cylinders, with histograms and a preview of the clusters"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.segment import SegmentPanel

        return _show(SegmentPanel())


class Inspect(_Command):
    name, menu, icon_name = "VoxInspect_Inspect", "Inspect…", "Inspect"
    tooltip = "Align the scan, measure every characteristic, decide (ISO 14253-1) and colour the faces"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.inspect import InspectPanel

        return _show(InspectPanel())


class Drawing(_Command):
    name, menu, icon_name = "VoxInspect_Drawing", "Annotated drawing…", "Drawing"
    tooltip = "TechDraw page with the part's views and every result, exported to PDF and SVG"

    def Activated(self):  # noqa: N802
        from freecad_voxinspect.workbench.gui.panels.drawing import DrawingPanel

        return _show(DrawingPanel())


class Preferences(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_Preferences", "Preferences…", "Preferences", False
    tooltip = "Default voxel resolution, L2 ε, bins, instrument uncertainty, verdict colours"

    def Activated(self):  # noqa: N802
        Gui.showPreferences("VoxInspect")


COMMANDS = (LoadPart, ImportScan, InspectionPlan, AddCharacteristic, Segment, Inspect, Drawing, Preferences)
_extensions: list = []


def register() -> list:
    """Add every command to FreeCAD (idempotent); returns their names."""
    names = []
    for cls in COMMANDS:
        Gui.addCommand(cls.name, cls())
        names.append(cls.name)
    _extensions.clear()
    for module_name in EXTENSIONS:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            if getattr(exc, "name", None) != module_name:
                FreeCAD.Console.PrintWarning(f"VoxInspect: {module_name} not loaded: {exc}\n")
            continue
        Gui.addCommand(module.COMMAND_NAME, module.Command())
        _extensions.append(module.COMMAND_NAME)
    return names + _extensions


def toolbar() -> list:
    """Command names on the toolbar."""
    return ["VoxInspect_LoadPart", "VoxInspect_ImportScan", "VoxInspect_Plan", "VoxInspect_AddCharacteristic",
            "VoxInspect_Segment", "VoxInspect_Inspect", "VoxInspect_Drawing"] + _extensions


def menu() -> list:
    """Command names in the VoxInspect menu."""
    return toolbar() + ["Separator", "VoxInspect_Preferences"]
