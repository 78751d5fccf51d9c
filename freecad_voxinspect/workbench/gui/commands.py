"""The workbench commands (toolbar + menu), each a short declaration: its name, menu text, icon, tool tip and what
it opens (``opens`` = "module:callable" of this package, called without arguments; a task panel it returns is
shown). The work itself is in the panels, which end by calling ``api`` / the app's make functions, so scripts and
tests call the same functions. A command whose module is ``optional`` joins the toolbar only when importable
(the scan planner needs its extra packages).
"""

from __future__ import annotations

import importlib

import FreeCAD
import FreeCADGui as Gui

from freecad_voxinspect.workbench.gui.viewproviders import icon

PACKAGE = "freecad_voxinspect.workbench.gui"

last_panel = None  # the task panel the last command opened (for macros and tests)


def _show(panel) -> object:
    global last_panel
    if Gui.Control.activeDialog():
        Gui.Control.closeDialog()
    Gui.Control.showDialog(panel)
    last_panel = panel
    return panel


def _target(spec: str):
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(f"{PACKAGE}.{module}"), name)


class _Command:
    """What every command shares: resources from the declaration, active with a document (or a selection),
    ``Activated`` calls ``opens`` and shows the task panel it returns."""

    name = menu = tooltip = icon_name = opens = ""
    needs_document = True
    needs_selection = False
    optional = False

    def GetResources(self):  # noqa: N802 (FreeCAD's names)
        return {"Pixmap": icon(self.icon_name), "MenuText": self.menu, "ToolTip": self.tooltip}

    def IsActive(self):  # noqa: N802
        if self.needs_selection:
            return bool(Gui.Selection.getSelectionEx())
        return (FreeCAD.ActiveDocument is not None) or not self.needs_document

    def Activated(self):  # noqa: N802
        panel = _target(self.opens)()
        return _show(panel) if panel is not None else None


class LoadPart(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_LoadPart", "Load part (STEP/FCStd)…", "LoadPart", False
    tooltip = "Load the part to inspect; a STEP's AP242 PMI becomes the default inspection plan"
    opens = "panels:load_part_dialog"


class ImportScan(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_ImportScan", "Import scan…", "ImportScan", False
    tooltip = "Import a laser scan (PLY, PCD, XYZ, ASC, PTS, E57) with a units check; big clouds drawn decimated"
    opens = "panels.import_scan:ImportScanPanel"


class InspectionPlan(_Command):
    name, menu, icon_name = "VoxInspect_Plan", "Inspection plan…", "Plan"
    tooltip = "The characteristics to measure: PMI from STEP, protocol CSV/XLSX, add/edit/delete"
    opens = "panels.plan:PlanPanel"


class AddCharacteristic(_Command):
    name, menu, icon_name, needs_selection = "VoxInspect_AddCharacteristic", "Add characteristic", \
        "AddCharacteristic", True
    tooltip = "Add a characteristic on the selected faces (type, nominal from the geometry, limits, datum)"
    opens = "panels.plan:add_characteristic_from_selection"


class Segment(_Command):
    name, menu, icon_name = "VoxInspect_Segment", "Segment scan…", "Segment"
    tooltip = "Voxel segmentation into planes and cylinders, with histograms and a preview of the clusters"
    opens = "panels.segment:SegmentPanel"


class Inspect(_Command):
    name, menu, icon_name = "VoxInspect_Inspect", "Inspect…", "Inspect"
    tooltip = "Align the scan, measure every characteristic, decide (ISO 14253-1) and colour the faces"
    opens = "panels.inspect:InspectPanel"


class Drawing(_Command):
    name, menu, icon_name = "VoxInspect_Drawing", "Annotated drawing…", "Drawing"
    tooltip = "TechDraw page with the part's views and every result, exported to PDF and SVG"
    opens = "panels.drawing:DrawingPanel"


class ScanPlan(_Command):
    name, menu, icon_name, optional = "VoxInspect_ScanPlan", "Scan plan…", "VoxInspect_ScanPlan", True
    tooltip = ("Plan the laser scan: stable orientations, passes, multi-cavity table layout, predicted coverage, "
               "I++ DME program and machine link")
    opens = "scanplan_panel:ScanPlanPanel"


class Preferences(_Command):
    name, menu, icon_name, needs_document = "VoxInspect_Preferences", "Preferences…", "Preferences", False
    tooltip = "Default voxel resolution, L2 ε, bins, instrument uncertainty, verdict colours"
    opens = "panels:show_preferences"


COMMANDS = (LoadPart, ImportScan, InspectionPlan, AddCharacteristic, Segment, Inspect, Drawing, ScanPlan,
            Preferences)
_registered: list = []


def _available(cls) -> bool:
    """An optional command's module imports (a missing extra package leaves it out, with a warning if broken)."""
    module_name = f"{PACKAGE}.{cls.opens.partition(':')[0]}"
    try:
        importlib.import_module(module_name)
    except ImportError as exc:
        if getattr(exc, "name", None) != module_name:
            FreeCAD.Console.PrintWarning(f"VoxInspect: {module_name} not loaded: {exc}\n")
        return False
    return True


def register() -> list:
    """Add every command to FreeCAD (idempotent); returns their names."""
    _registered.clear()
    for cls in COMMANDS:
        if cls.optional and not _available(cls):
            continue
        Gui.addCommand(cls.name, cls())
        _registered.append(cls.name)
    return list(_registered)


def toolbar() -> list:
    """Command names on the toolbar (all but the preferences)."""
    return [name for name in _registered if name != Preferences.name]


def menu() -> list:
    """Command names in the VoxInspect menu."""
    return toolbar() + ["Separator", Preferences.name]
