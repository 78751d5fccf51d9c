"""Old name of :mod:`freecad_voxinspect.workbench.app.settings` (the settings, headless), kept so scripts and
macros that import ``preferences`` keep working; the preferences page is
:mod:`freecad_voxinspect.workbench.gui.preferences`."""

from freecad_voxinspect.workbench.app.settings import (  # noqa: F401
    DEFAULT_COLORS,
    DEFAULTS,
    PARAM_PATH,
    SCAN_STORAGE,
    SCAN_STORAGE_TEXT,
    UNTOLERANCED_COLOR,
    VERDICTS,
    params,
    scan_storage,
    set_scan_storage,
    set_verdict_color,
    settings,
    store_settings,
    verdict_colors,
)
