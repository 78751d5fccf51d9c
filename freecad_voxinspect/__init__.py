"""voxinspect: automatic inspection of injection-moulded parts from laser scans.

One folder per stage of the pipeline, scan → segment → register → match → measure → decide → report; they form
the functional core (numpy/scipy/open3d, never FreeCAD). The FreeCAD shell lives in ``freecad_voxinspect.workbench``
(``app`` headless, ``gui`` Qt) and is the only place that imports FreeCAD or Qt. docs/architecture.md maps it.
"""

__version__ = "0.1.0"
