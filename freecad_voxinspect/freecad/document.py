"""Old path of the result proxies (documents saved before the move); see ``freecad_voxinspect.freecad``."""
from freecad_voxinspect.workbench.app.objects import ResultGroupProxy, ResultProxy  # noqa: F401
