"""Old path of the plan proxies (documents saved before the move); see ``freecad_voxinspect.freecad``."""
from freecad_voxinspect.workbench.app.plan_objects import PlanObjectProxy  # noqa: F401
