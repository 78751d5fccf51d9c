"""Old path of the scan importer (FreeCAD's import-type registry of a user's older install).
See ``freecad_voxinspect.freecad``."""
from freecad_voxinspect.workbench.app.importer import *  # noqa: F401,F403
from freecad_voxinspect.workbench.app.importer import insert, open  # noqa: F401
