"""Old path of the view providers (documents saved before the move); see ``freecad_voxinspect.freecad``."""
from freecad_voxinspect.workbench.gui.viewproviders import ViewProviderResult, ViewProviderResultGroup  # noqa: F401
