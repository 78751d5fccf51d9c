# VoxInspect (GUI side): register the workbench and its preferences page; everything else is in the package.
import FreeCADGui

from freecad_voxinspect.workbench.gui import workbench as _voxinspect_workbench

FreeCADGui.addWorkbench(_voxinspect_workbench.VoxInspectWorkbench())
_voxinspect_workbench.register_gui_hooks()
